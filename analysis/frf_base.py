"""What every FRF estimate shares, whatever estimated it (Welch, periodic, two-input).

The signals' names and units (:class:`Channel`), the layout of complex arrays in JSON, the
confidence circles of a mean of scattered estimates, gain and phase bounds from a circle
(:class:`CircleBounds`) and the precision check that stops a run. The estimators build on
this module and never on one another.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray
from scipy import special

__all__ = [
    "Channel",
    "CircleBounds",
    "complex_from_dict",
    "complex_to_dict",
    "frf_document",
    "is_noise_floor",
    "record_samples",
    "resolved_share",
    "scatter_radius",
    "scatter_radius_any_shape",
    "within_precision",
]


@dataclass(frozen=True)
class Channel:
    """Name and engineering unit of a signal, e.g. ``Channel("stinger_torque", "N m")``."""

    name: str = "x"
    unit: str = ""

    def to_dict(self) -> dict[str, str]:
        return {"name": self.name, "unit": self.unit}


def record_samples(record_s: float, fs_hz: float) -> int:
    """Samples in a record of ``record_s`` at ``fs_hz``; ``ValueError`` unless a whole number
    (at least two)."""
    n = int(round(record_s * fs_hz))
    if n < 2 or abs(n - record_s * fs_hz) > 1e-6 * n:
        raise ValueError(f"record_s={record_s} s at fs_hz={fs_hz} Hz is not a whole number "
                         "of samples")
    return n


def complex_to_dict(z: NDArray[np.complexfloating]) -> dict[str, list[float]]:
    """``z`` as ``{"re": [...], "im": [...]}``, the layout of every complex array in a file."""
    return {"re": z.real.tolist(), "im": z.imag.tolist()}


def complex_from_dict(d: dict[str, Sequence[float]], key: str) -> NDArray[np.complex128]:
    """The array :func:`complex_to_dict` wrote (``null`` reads as ``nan``); ``key`` names it in
    the error."""
    try:
        return np.asarray(d["re"], dtype=float) + 1j * np.asarray(d["im"], dtype=float)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"FRF JSON: '{key}' must be an object with 're' and 'im' lists") from exc


def scatter_radius(variance: NDArray[np.float64], n: int,
                   confidence: float = 0.95) -> NDArray[np.float64]:
    """Radius of the confidence circle of a mean of ``n`` circular complex estimates whose
    mean has variance ``variance``: ``r² = σ²·F(2, 2n−2; confidence)`` (the variance
    estimated with 2n−2 real degrees of freedom). Infinite with fewer than two."""
    variance = np.asarray(variance, dtype=float)
    if n < 2:
        return np.full(variance.shape, np.inf)
    return np.sqrt(variance * special.fdtri(2.0, 2.0 * n - 2.0, confidence))


def scatter_radius_any_shape(estimates: NDArray[np.complex128],
                             confidence: float = 0.95) -> NDArray[np.float64]:
    """Radius of a confidence circle of the mean of ``estimates`` (n × lines) that holds
    whatever the shape of their scatter: the larger of the circular radius
    (:func:`scatter_radius`) and the one-dimensional bound along the scatter's principal
    axis, ``r² = λ_max·F(1, n−1; confidence)`` with ``λ_max`` the largest eigenvalue of the
    2 × 2 covariance of the mean of (Re, Im). A scatter elongated in one direction (a gain
    error, say) has n−1 degrees of freedom there, not 2n−2, and the circular radius alone
    then covers less than ``confidence``. Infinite with fewer than two estimates."""
    h = np.asarray(estimates, dtype=complex)
    n = h.shape[0]
    if n < 2:
        return np.full(h.shape[1:], np.inf)
    e = h - h.mean(axis=0)
    sxx = np.sum(e.real ** 2, axis=0) / (n - 1) / n
    syy = np.sum(e.imag ** 2, axis=0) / (n - 1) / n
    sxy = np.sum(e.real * e.imag, axis=0) / (n - 1) / n
    lam_max = 0.5 * (sxx + syy) + np.sqrt(0.25 * (sxx - syy) ** 2 + sxy ** 2)
    axis = np.sqrt(lam_max * special.fdtri(1.0, n - 1.0, confidence))
    return np.maximum(scatter_radius(sxx + syy, n, confidence), axis)


class CircleBounds:
    """Gain and phase bounds of any estimate with ``hv`` and a confidence circle
    ``ci95_radius()`` around it (Welch, periodic and two-input estimates alike)."""

    @property
    def gain_ci95(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Lower and upper 95 % bounds on ``|hv|`` (the lower one clipped at 0)."""
        gain = np.abs(self.hv)
        r = self.ci95_radius()
        return np.clip(gain - r, 0.0, None), gain + r

    @property
    def phase_ci95_deg(self) -> NDArray[np.float64]:
        """Half-width of the 95 % bound on the phase of ``hv``, degrees (180 if unbounded)."""
        gain = np.abs(self.hv)
        r = self.ci95_radius()
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.where(gain > 0, r / gain, np.inf)
        return np.where(rel < 1.0, np.degrees(np.arcsin(np.minimum(rel, 1.0))), 180.0)


#: An estimate is a measured FRF where its 95 % circle leaves out zero on at least this share
#: of its lines; below that it is a noise floor: ``|H|`` plus its radius bounds whatever
#: coupling there is (an axis that does not reach the lever: sway, science.md §9).
RESOLVED_SHARE_MIN = 0.5


def resolved_share(frf: CircleBounds) -> float:
    """Share of the estimate's lines whose 95 % circle leaves out zero (``|H| > r``)."""
    return float(np.mean(np.abs(frf.hv) > frf.ci95_radius()))


def is_noise_floor(frf: CircleBounds) -> bool:
    """Whether the estimate tells no FRF from zero on most lines (:data:`RESOLVED_SHARE_MIN`)."""
    return resolved_share(frf) < RESOLVED_SHARE_MIN


def within_precision(frf: CircleBounds, gain_db: float, phase_deg: float | None = None
                     ) -> bool:
    """Whether every line's 95 % gain bounds lie within ``±gain_db`` of the estimate (and its
    phase bound within ``±phase_deg``); works for any estimate with ``gain_ci95``."""
    gain = np.abs(frf.hv)
    lo, hi = frf.gain_ci95
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = bool(np.all((lo > 0) & (20 * np.log10(hi / gain) <= gain_db)
                         & (20 * np.log10(gain / lo) <= gain_db)))
    if phase_deg is not None:
        ok = ok and bool(np.all(frf.phase_ci95_deg <= phase_deg))
    return ok


def frf_document(text: str | bytes) -> dict[str, Any]:
    """The top-level object of an FRF file. Files are written as strict JSON; ``NaN`` and
    ``Infinity``, which files written before strict JSON may hold, are still read."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"FRF JSON is not valid JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise ValueError("FRF JSON: top level must be an object")
    return doc
