"""Whole-body vibration exposure of a seated person, vertical axis (ISO 2631-1:1997).

The frequency weighting W_k is the product of the standard's four filters (Annex A), with
``s = j2πf``:

- band limiting, high pass ``H_h = s² / (s² + ω₁ s/Q₁ + ω₁²)`` and low pass
  ``H_l = ω₂² / (s² + ω₂ s/Q₂ + ω₂²)``, f₁ = 0.4 Hz, f₂ = 100 Hz, Q₁ = Q₂ = 1/√2;
- acceleration–velocity transition ``H_t = (1 + s/ω₃) / (1 + s/(Q₄ω₄) + s²/ω₄²)``,
  f₃ = f₄ = 12.5 Hz, Q₄ = 0.63;
- upward step ``H_s = (1 + s/(Q₅ω₅) + s²/ω₅²) / (1 + s/(Q₆ω₆) + s²/ω₆²) · (ω₅/ω₆)²``,
  f₅ = 2.37 Hz, Q₅ = 0.91, f₆ = 3.35 Hz, Q₆ = 0.91.

From the weighted acceleration ``a_w(t)`` over a run of ``T`` seconds: the rms ``a_w``, the
run's contribution to the daily exposure ``A(8) = a_w √(T / 8 h)`` (contributions add in
squares over a day) and the vibration dose value ``VDV = (∫ a_w⁴ dt)^¼`` (adding in fourth
powers). Directive 2002/44/EC, whole body: action values A(8) 0.5 m/s², VDV 9.1 m/s^1.75;
limit values 1.15 m/s² and 21 m/s^1.75.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["A8_ACTION_M_S2", "A8_LIMIT_M_S2", "EIGHT_HOURS_S", "VDV_ACTION", "VDV_LIMIT",
           "Exposure", "daily_a8", "daily_vdv", "exposure", "wk_gain_rms", "wk_weighting"]

EIGHT_HOURS_S = 8 * 3600.0
A8_ACTION_M_S2, A8_LIMIT_M_S2 = 0.5, 1.15  #: 2002/44/EC whole body, m/s²
VDV_ACTION, VDV_LIMIT = 9.1, 21.0  #: 2002/44/EC whole body, m/s^1.75

_F1, _F2, _Q12 = 0.4, 100.0, 1 / math.sqrt(2)
_F3, _F4, _Q4 = 12.5, 12.5, 0.63
_F5, _Q5, _F6, _Q6 = 2.37, 0.91, 3.35, 0.91


def wk_weighting(freq_hz: ArrayLike) -> NDArray[np.complex128]:
    """The complex W_k weighting at ``freq_hz`` (Hz); 0 at 0 Hz."""
    s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
    w1, w2, w3, w4, w5, w6 = (2 * np.pi * f for f in (_F1, _F2, _F3, _F4, _F5, _F6))
    h_h = s**2 / (s**2 + w1 * s / _Q12 + w1**2)
    h_l = w2**2 / (s**2 + w2 * s / _Q12 + w2**2)
    h_t = (1 + s / w3) / (1 + s / (_Q4 * w4) + s**2 / w4**2)
    h_s = (1 + s / (_Q5 * w5) + s**2 / w5**2) / (1 + s / (_Q6 * w6) + s**2 / w6**2) \
        * (w5 / w6) ** 2
    return h_h * h_l * h_t * h_s


def wk_gain_rms(band_hz: tuple[float, float], n: int = 400) -> float:
    """The rms of |W_k| over a band: the weighted rms per unrms of a flat acceleration
    spectrum there (to predict a test's exposure from its level)."""
    f = np.linspace(band_hz[0], band_hz[1], n)
    return float(np.sqrt(np.mean(np.abs(wk_weighting(f)) ** 2)))


@dataclass(frozen=True)
class Exposure:
    duration_s: float
    wk_rms_m_s2: float  #: rms of the W_k-weighted acceleration over the run
    a8_m_s2: float  #: the run's contribution to A(8)
    vdv_m_s175: float  #: the run's VDV


def exposure(accel_m_s2: ArrayLike, fs_hz: float) -> Exposure:
    """The exposure of a record of vertical seat acceleration sampled at ``fs_hz``: weighted
    in the frequency domain (the record's mean, a sensor offset, carries no weight)."""
    a = np.asarray(accel_m_s2, dtype=float)
    if a.ndim != 1 or a.size < 2:
        raise ValueError("exposure needs a one-dimensional record of two samples or more")
    if not np.all(np.isfinite(a)):
        raise ValueError("the acceleration record holds non-finite samples")
    n = a.size
    spectrum = np.fft.rfft(a - a.mean()) * wk_weighting(np.fft.rfftfreq(n, 1.0 / fs_hz))
    aw = np.fft.irfft(spectrum, n)
    duration = n / fs_hz
    rms = float(np.sqrt(np.mean(aw**2)))
    return Exposure(duration, rms, rms * math.sqrt(duration / EIGHT_HOURS_S),
                    float(np.sum(aw**4) / fs_hz) ** 0.25)


def daily_a8(contributions_m_s2: ArrayLike) -> float:
    """A(8) of a day from its runs' contributions (they add in squares)."""
    return float(np.sqrt(np.sum(np.asarray(contributions_m_s2, dtype=float) ** 2)))


def daily_vdv(vdvs: ArrayLike) -> float:
    """VDV of a day from its runs' VDVs (they add in fourth powers)."""
    return float(np.sum(np.asarray(vdvs, dtype=float) ** 4) ** 0.25)
