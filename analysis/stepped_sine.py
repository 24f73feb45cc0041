"""Stepped-sine FRF estimation with a steady-state detector (science.md §4).

At each frequency the system is excited with a sine, one period at a time, with a fixed number
of points per period (so the time step follows the frequency). After every period the single-bin
DFT of each monitored signal over that period is compared with the previous period's; the
frequency is done when the relative change is below ``rel_tol`` for every signal (and at least
``min_periods`` have run), or when ``max_periods`` is reached (then it is marked unconverged).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["SteppedSineResult", "single_bin_dft", "stepped_sine", "steady_state_change"]

#: ``respond(freq_hz, dt_s, n_samples)`` continues the excitation at ``freq_hz`` for
#: ``n_samples`` steps of ``dt_s`` and returns the monitored signals, shape (signals, n_samples).
#: Row 0 is the reference (the measured input).
Respond = Callable[[float, float, int], NDArray[np.float64]]


def single_bin_dft(period: ArrayLike) -> NDArray[np.complex128]:
    """Complex amplitude of the fundamental over exactly one period (last axis).

    For ``x[n] = A cos(2πn/N + φ)`` it returns ``A e^{jφ}``.
    """
    p = np.asarray(period, dtype=float)
    n = p.shape[-1]
    phasor = np.exp(-2j * np.pi * np.arange(n) / n)
    return (2.0 / n) * (p @ phasor)


def steady_state_change(
    current: NDArray[np.complex128], previous: NDArray[np.complex128]
) -> NDArray[np.float64]:
    """Relative change ``|A_p − A_{p−1}| / |A_p|`` per signal (inf where ``A_p`` is 0)."""
    mag = np.abs(current)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(mag > 0, np.abs(current - previous) / mag, np.inf)


@dataclass(frozen=True, eq=False)
class SteppedSineResult:
    """Steady-state complex amplitudes per frequency and their ratios to the reference."""

    freq_hz: NDArray[np.float64]
    amplitudes: NDArray[np.complex128]  # (signals, frequencies)
    periods: NDArray[np.int64]
    converged: NDArray[np.bool_]

    @property
    def ratios(self) -> NDArray[np.complex128]:
        """FRF of every monitored signal against row 0, shape (signals − 1, frequencies)."""
        return self.amplitudes[1:] / self.amplitudes[0]


def stepped_sine(
    respond: Respond,
    freq_hz: ArrayLike,
    *,
    points_per_period: int = 64,
    rel_tol: float = 1e-4,
    min_periods: int = 3,
    max_periods: int = 500,
) -> SteppedSineResult:
    """Run a stepped sine over ``freq_hz`` through ``respond`` until each step is steady.

    Parameters
    ----------
    respond : callable continuing the excitation (see :data:`Respond`).
    freq_hz : frequencies in the order they are stepped, Hz.
    points_per_period : time steps per period; ``dt = 1/(f·points_per_period)``.
    rel_tol : relative change between consecutive periods that counts as steady.
    min_periods, max_periods : bounds on the periods spent at one frequency.
    """
    freqs = np.asarray(freq_hz, dtype=float).ravel()
    if freqs.size == 0 or np.any(~np.isfinite(freqs)) or np.any(freqs <= 0):
        raise ValueError("freq_hz must be a non-empty list of positive frequencies")
    if points_per_period < 4:
        raise ValueError(f"points_per_period must be >= 4, got {points_per_period}")
    if not rel_tol > 0:
        raise ValueError(f"rel_tol must be positive, got {rel_tol}")
    if not 2 <= min_periods <= max_periods:
        raise ValueError(f"need 2 <= min_periods <= max_periods, got {min_periods}, {max_periods}")

    amplitudes: list[NDArray[np.complex128]] = []
    periods = np.zeros(freqs.size, dtype=np.int64)
    converged = np.zeros(freqs.size, dtype=bool)
    for i, f in enumerate(freqs):
        dt = 1.0 / (f * points_per_period)
        previous: NDArray[np.complex128] | None = None
        current = np.zeros(0, dtype=complex)
        for p in range(1, max_periods + 1):
            block = np.asarray(respond(float(f), dt, points_per_period), dtype=float)
            if block.ndim != 2 or block.shape[1] != points_per_period:
                raise ValueError(
                    f"respond() returned shape {block.shape}, expected (signals, "
                    f"{points_per_period})"
                )
            current = single_bin_dft(block)
            if previous is not None and p >= min_periods:
                if np.all(steady_state_change(current, previous) < rel_tol):
                    converged[i] = True
                    break
            previous = current
        periods[i] = p
        amplitudes.append(current)
    return SteppedSineResult(freqs, np.stack(amplitudes, axis=1), periods, converged)
