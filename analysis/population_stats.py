"""Summaries of FRFs across subjects and sessions (science.md §8).

- per line, percentile bands of the gain (dB) and of the phase, each subject's phase unwrapped
  along frequency and then moved by whole turns to lie within ±180° of the median phase;
- the min–max envelope, and how much of a population it covers: the range of ``n`` samples
  covers a fraction ``β`` of a continuous population with confidence
  ``1 − n β^(n−1) + (n−1) β^n`` (Wilks 1941), 95 % for β = 90 % only from n = 46;
- the Bland–Altman repeatability coefficient ``2.77 s_w`` (``1.96·√2``), ``s_w`` the pooled
  within-subject standard deviation over repeated sessions, with its χ² confidence interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

__all__ = ["PERCENTILES", "Repeatability", "gain_phase_percentiles", "min_n_for_min_max",
           "min_max_confidence", "phase_about_median_deg", "repeatability"]

#: The percentiles every band reports.
PERCENTILES = (5, 25, 50, 75, 95)


def min_max_confidence(n: int, coverage: float = 0.90) -> float:
    """Confidence that the min–max of ``n`` samples covers ``coverage`` of the population."""
    b = coverage
    return 1.0 - n * b ** (n - 1) + (n - 1) * b**n if n >= 2 else 0.0


def min_n_for_min_max(coverage: float = 0.90, confidence: float = 0.95) -> int:
    """The smallest ``n`` whose min–max covers ``coverage`` with ``confidence`` (46)."""
    n = 2
    while min_max_confidence(n, coverage) < confidence:
        n += 1
    return n


def phase_about_median_deg(h: ArrayLike) -> NDArray[np.float64]:
    """Phase in degrees of ``h`` (subjects × lines), unwrapped along frequency per subject,
    then each value moved by whole turns to within ±180° of the median over subjects; the
    whole set by whole turns so that the median's first line lies in [−90°, 270°) (phases
    near ±180° read as +180°, whichever side of it the data fall on)."""
    ph = np.unwrap(np.angle(np.asarray(h, dtype=complex)), axis=-1)
    med = np.median(ph, axis=0)
    ph = ph - 2 * np.pi * np.round((ph - med) / (2 * np.pi))
    deg = np.degrees(ph)
    first = np.median(deg[:, 0])
    return deg - 360.0 * np.floor((first + 90.0) / 360.0)


def gain_phase_percentiles(h: ArrayLike, q: tuple[float, ...] = PERCENTILES
                           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per line percentiles of the gain (dB) and phase (deg) of ``h`` (subjects × lines):
    two arrays of len(q) × lines."""
    h = np.asarray(h, dtype=complex)
    gain_db = 20 * np.log10(np.abs(h))
    return (np.percentile(gain_db, q, axis=0),
            np.percentile(phase_about_median_deg(h), q, axis=0))


@dataclass(frozen=True)
class Repeatability:
    s_w: float  #: pooled within-subject standard deviation
    coefficient: float  #: 2.77 s_w: two sessions of one subject differ by less in 95 %
    ci95: tuple[float, float]  #: of the coefficient
    dof: int
    n_subjects: int


def repeatability(x: ArrayLike) -> Repeatability:
    """Bland–Altman repeatability of ``x`` (subjects × sessions, at least two sessions).

    ``s_w² = Σ_i Σ_j (x_ij − x̄_i)² / (n (k−1))``, χ² with ``n (k−1)`` degrees of freedom.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] < 2 or x.shape[0] < 1:
        raise ValueError("repeatability needs subjects × sessions with two sessions or more")
    n, k = x.shape
    dof = n * (k - 1)
    s_w = math.sqrt(float(np.sum((x - x.mean(axis=1, keepdims=True)) ** 2)) / dof)
    c = 1.96 * math.sqrt(2.0)
    lo = c * s_w * math.sqrt(dof / stats.chi2.ppf(0.975, dof))
    hi = c * s_w * math.sqrt(dof / stats.chi2.ppf(0.025, dof))
    return Repeatability(s_w, c * s_w, (lo, hi), dof, n)
