"""Whole-body vibration exposure of a seated person (ISO 2631-1:1997, health).

Vertical acceleration is weighted by W_k; fore-aft and lateral by W_d, and with them the
exposure is of the vector sum ``a_v = √((1.4·a_wx)² + (1.4·a_wy)² + a_wz²)`` sample by sample
(its VDV then bounds each axis's own from above).

The frequency weighting W_k is the product of the standard's four filters (Annex A), with
``s = j2πf``:

- band limiting, high pass ``H_h = s² / (s² + ω₁ s/Q₁ + ω₁²)`` and low pass
  ``H_l = ω₂² / (s² + ω₂ s/Q₂ + ω₂²)``, f₁ = 0.4 Hz, f₂ = 100 Hz, Q₁ = Q₂ = 1/√2;
- acceleration–velocity transition ``H_t = (1 + s/ω₃) / (1 + s/(Q₄ω₄) + s²/ω₄²)``,
  f₃ = f₄ = 12.5 Hz, Q₄ = 0.63;
- upward step ``H_s = (1 + s/(Q₅ω₅) + s²/ω₅²) / (1 + s/(Q₆ω₆) + s²/ω₆²) · (ω₅/ω₆)²``,
  f₅ = 2.37 Hz, Q₅ = 0.91, f₆ = 3.35 Hz, Q₆ = 0.91.

Production weights in the time domain, causally, as an instrument does: the four filters
discretised by the bilinear transform at the sampling rate (:func:`wk_sos`) and run with
``scipy.signal.sosfilt`` — over a record (:func:`exposure`) or block by block as a run is
recorded (:class:`ExposureMeter`). At 512 samples/s the discrete filter is within 0.05 % of
the analog W_k up to 8 Hz and 0.5 % up to 20 Hz.

From the weighted acceleration ``a_w(t)`` over a run of ``T`` seconds: the rms ``a_w``, the
run's contribution to the daily exposure ``A(8) = a_w √(T / 8 h)`` (contributions add in
squares over a day) and the vibration dose value ``VDV = (∫ a_w⁴ dt)^¼`` (adding in fourth
powers). Directive 2002/44/EC, whole body: action values A(8) 0.5 m/s², VDV 9.1 m/s^1.75;
limit values 1.15 m/s² and 21 m/s^1.75.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

__all__ = ["A8_ACTION_M_S2", "A8_LIMIT_M_S2", "AXIS_FACTORS", "EIGHT_HOURS_S", "VDV_ACTION",
           "VDV_LIMIT", "Exposure", "ExposureMeter", "daily_a8", "daily_vdv", "exposure",
           "wd_gain_rms", "wd_sos", "wd_weighting", "wk_gain_rms", "wk_sos", "wk_weighting"]

EIGHT_HOURS_S = 8 * 3600.0
A8_ACTION_M_S2, A8_LIMIT_M_S2 = 0.5, 1.15  #: 2002/44/EC whole body, m/s²
VDV_ACTION, VDV_LIMIT = 9.1, 21.0  #: 2002/44/EC whole body, m/s^1.75

_F1, _F2, _Q12 = 0.4, 100.0, 1 / math.sqrt(2)
_F3, _F4, _Q4 = 12.5, 12.5, 0.63
_F5, _Q5, _F6, _Q6 = 2.37, 0.91, 3.35, 0.91
_F3D, _F4D = 2.0, 2.0  # W_d's acceleration–velocity transition (Q₄ as W_k's)
#: ISO 2631-1's multiplying factors for health, seated: x, y, z
AXIS_FACTORS = (1.4, 1.4, 1.0)


def wk_weighting(freq_hz: ArrayLike) -> NDArray[np.complex128]:
    """The complex W_k weighting at ``freq_hz`` (Hz); 0 at 0 Hz."""
    s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
    b, a = _wk_analog()
    return np.polyval(b, s) / np.polyval(a, s)


def wd_weighting(freq_hz: ArrayLike) -> NDArray[np.complex128]:
    """The complex W_d weighting (horizontal axes) at ``freq_hz`` (Hz); 0 at 0 Hz."""
    s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
    b, a = _wd_analog()
    return np.polyval(b, s) / np.polyval(a, s)


def _product(stages) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    b, a = np.ones(1), np.ones(1)
    for num, den in stages:
        b, a = np.polymul(b, num), np.polymul(a, den)
    return b, a


def _band_limiting() -> tuple:
    w1, w2 = 2 * np.pi * _F1, 2 * np.pi * _F2
    return (([1.0, 0.0, 0.0], [1.0, w1 / _Q12, w1**2]),                          # H_h
            ([w2**2], [1.0, w2 / _Q12, w2**2]))                                   # H_l


def _wk_analog() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Numerator and denominator of W_k(s), polynomials in s (highest power first)."""
    w3, w4, w5, w6 = (2 * np.pi * f for f in (_F3, _F4, _F5, _F6))
    return _product((*_band_limiting(),
                     ([1 / w3, 1.0], [1 / w4**2, 1 / (_Q4 * w4), 1.0]),           # H_t
                     (np.array([1 / w5**2, 1 / (_Q5 * w5), 1.0]) * (w5 / w6) ** 2,
                      [1 / w6**2, 1 / (_Q6 * w6), 1.0])))                         # H_s


def _wd_analog() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Numerator and denominator of W_d(s): band limiting and the transition, no step."""
    w3, w4 = 2 * np.pi * _F3D, 2 * np.pi * _F4D
    return _product((*_band_limiting(),
                     ([1 / w3, 1.0], [1 / w4**2, 1 / (_Q4 * w4), 1.0])))          # H_t


def wk_sos(fs_hz: float) -> NDArray[np.float64]:
    """W_k as second-order sections at ``fs_hz`` (bilinear transform of the analog filters),
    for ``scipy.signal.sosfilt``."""
    if fs_hz < 4 * _F2:
        raise ValueError(f"W_k needs a sampling rate of {4 * _F2:g} Hz or more, not {fs_hz:g}")
    return _wk_sos(float(fs_hz)).copy()  # sosfilt wants a writeable array


def wd_sos(fs_hz: float) -> NDArray[np.float64]:
    """W_d as second-order sections at ``fs_hz``, as :func:`wk_sos`."""
    if fs_hz < 4 * _F2:
        raise ValueError(f"W_d needs a sampling rate of {4 * _F2:g} Hz or more, not {fs_hz:g}")
    return _sos(_wd_analog, float(fs_hz)).copy()


@lru_cache(maxsize=8)
def _wk_sos(fs_hz: float) -> NDArray[np.float64]:
    return _sos(_wk_analog, fs_hz)


@lru_cache(maxsize=8)
def _sos(analog, fs_hz: float) -> NDArray[np.float64]:
    z, p, k = signal.tf2zpk(*analog())
    return signal.zpk2sos(*signal.bilinear_zpk(z, p, k, fs_hz))


def wk_gain_rms(band_hz: tuple[float, float], n: int = 400) -> float:
    """The rms of |W_k| over a band: the weighted rms per unrms of a flat acceleration
    spectrum there (to predict a test's exposure from its level)."""
    f = np.linspace(band_hz[0], band_hz[1], n)
    return float(np.sqrt(np.mean(np.abs(wk_weighting(f)) ** 2)))


def wd_gain_rms(band_hz: tuple[float, float], n: int = 400,
                per_hz=None) -> float:
    """The rms of |W_d| over a band, as :func:`wk_gain_rms`; ``per_hz(f)``: a further gain
    per frequency of the acceleration the band's level stands for (a rotation's seat
    acceleration per unit angular acceleration)."""
    f = np.linspace(band_hz[0], band_hz[1], n)
    g = np.abs(wd_weighting(f)) * (1.0 if per_hz is None else np.abs(per_hz(f)))
    return float(np.sqrt(np.mean(g**2)))


@dataclass(frozen=True)
class Exposure:
    duration_s: float
    #: rms of the weighted acceleration over the run: W_k vertical, or the vector sum
    #: a_v where the horizontal axes were measured
    wk_rms_m_s2: float
    a8_m_s2: float  #: the run's contribution to A(8)
    vdv_m_s175: float  #: the run's VDV


def _figures(duration_s: float, sum_sq: float, sum_4: float, fs_hz: float) -> Exposure:
    rms = math.sqrt(sum_sq / fs_hz / duration_s) if duration_s > 0 else 0.0
    return Exposure(duration_s, rms, math.sqrt(sum_sq / fs_hz / EIGHT_HOURS_S),
                    (sum_4 / fs_hz) ** 0.25)


def exposure(accel_m_s2: ArrayLike, fs_hz: float) -> Exposure:
    """The exposure of a record of vertical seat acceleration sampled at ``fs_hz``, weighted
    by W_k from rest (:func:`wk_sos`); the record's mean, a sensor offset, is taken out
    first and carries no weight."""
    a = np.asarray(accel_m_s2, dtype=float)
    if a.ndim != 1 or a.size < 2:
        raise ValueError("exposure needs a one-dimensional record of two samples or more")
    if not np.all(np.isfinite(a)):
        raise ValueError("the acceleration record holds non-finite samples")
    aw = signal.sosfilt(wk_sos(fs_hz), a - a.mean())
    return _figures(a.size / fs_hz, float(np.sum(aw**2)), float(np.sum(aw**4)), fs_hz)


class ExposureMeter:
    """The exposure of a run as it is recorded: blocks of seat acceleration, in time order,
    W_k-weighted by one ``sosfilt`` carried across blocks (blocks are gathered to
    ``batch_n`` samples per call: a run's blocks are short). A missing sample (NaN, or
    samples a block skips) counts as a still seat. With ``axes = 3`` a block is (3, n):
    fore-aft, lateral (W_d) and vertical (W_k), weighed as their vector sum a_v."""

    def __init__(self, fs_hz: float, batch_n: int = 4096, axes: int = 1) -> None:
        if axes not in (1, 3):
            raise ValueError(f"a seat is measured along 1 (vertical) or 3 axes, not {axes}")
        self.fs_hz = fs_hz
        self.batch_n = batch_n
        self.axes = axes
        self._sos = wk_sos(fs_hz)
        self._zi = np.zeros((self._sos.shape[0], 2))
        if axes == 3:
            self._sos_d = wd_sos(fs_hz)
            self._zi_d = np.zeros((self._sos_d.shape[0], 2, 2))  # (sections, x and y, 2)
        self._k_next: int | None = None
        self._pending: list[NDArray[np.float64]] = []
        self._pending_n = 0
        self._n = 0
        self._sum_sq = 0.0
        self._sum_4 = 0.0

    def add(self, k0: int, accel_m_s2: ArrayLike) -> None:
        """Samples ``k0 …`` of seat acceleration (m/s²); samples before the last block's end
        are ignored."""
        a = np.nan_to_num(np.asarray(accel_m_s2, dtype=float), nan=0.0, posinf=0.0,
                          neginf=0.0)
        a = a if self.axes == 3 else a[None, :]
        if a.shape[0] != self.axes:
            raise ValueError(f"a block of this meter has {self.axes} row(s), not {a.shape[0]}")
        if self._k_next is not None:
            if k0 < self._k_next:
                a, k0 = a[:, self._k_next - k0:], self._k_next
            elif k0 > self._k_next:
                a = np.concatenate([np.zeros((self.axes, k0 - self._k_next)), a], axis=1)
                k0 = self._k_next
        if a.shape[1] == 0:
            return
        self._k_next = k0 + a.shape[1]
        self._pending.append(a)
        self._pending_n += a.shape[1]
        if self._pending_n >= self.batch_n:
            self._weigh()

    def _weigh(self) -> None:
        if not self._pending:
            return
        a = np.concatenate(self._pending, axis=1)
        self._pending, self._pending_n = [], 0
        aw, self._zi = signal.sosfilt(self._sos, a[-1], zi=self._zi)
        if self.axes == 3:
            awd, self._zi_d = signal.sosfilt(self._sos_d, a[:2], axis=-1, zi=self._zi_d)
            fx, fy, fz = AXIS_FACTORS
            aw = np.sqrt((fx * awd[0]) ** 2 + (fy * awd[1]) ** 2 + (fz * aw) ** 2)
        self._n += a.shape[1]
        self._sum_sq += float(np.dot(aw, aw))
        self._sum_4 += float(np.sum(aw**4))

    def exposure(self) -> Exposure:
        """The figures of everything added so far."""
        self._weigh()
        return self.weighed()

    def weighed(self) -> Exposure:
        """The figures of what has been weighed so far: all but the last ``batch_n`` samples
        at most (cheap enough to ask every clock step)."""
        return _figures(self._n / self.fs_hz, self._sum_sq, self._sum_4, self.fs_hz)


def daily_a8(contributions_m_s2: ArrayLike) -> float:
    """A(8) of a day from its runs' contributions (they add in squares)."""
    return float(np.sqrt(np.sum(np.asarray(contributions_m_s2, dtype=float) ** 2)))


def daily_vdv(vdvs: ArrayLike) -> float:
    """VDV of a day from its runs' VDVs (they add in fourth powers)."""
    return float(np.sum(np.asarray(vdvs, dtype=float) ** 4) ** 0.25)
