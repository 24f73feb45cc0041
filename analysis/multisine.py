"""Periodic multisines: line sets and low-crest-factor phases.

A multisine of period ``T = n/fs`` is ``x(t) = Σ_k A_k cos(2π k t/T + φ_k)`` on DFT lines ``k``
(line ``k`` is ``k/T`` Hz). Two line sets are offered over a band:

- ``all``: every line of the band, the densest FRF;
- ``random-odd``: odd lines only, one of each group of ``group`` consecutive odd lines left
  out at random. Even lines and the left-out odd lines carry no excitation, so whatever the
  output has there (above the noise) is nonlinear distortion: even lines see even-order
  distortion, the left-out odd lines odd-order distortion (Pintelon & Schoukens, ch. 4).

Two inputs (or more) can share a set on alternate lines (:func:`interleave`: the combined
test; the platform's axes in one run).

Phases start from Schroeder's ``φ_k = −π k(k−1)/K`` (low crest factor for flat spectra) and are
refined by minimising the Lp norm of the period for growing ``p`` (Guillaume et al., IEEE TIM
1991), which tends to minimising its peak.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["INTERLEAVED_MIN_LINES", "LineSet", "band_lines", "crest_factor", "interleave",
           "low_crest_phases", "multisine_lines", "synthesize"]

LineSet = Literal["all", "random-odd"]

#: lines each input of an interleaved pair needs at the least: a not-a-knot cubic spline
#: between them (:mod:`analysis.interleaved`) needs four
INTERLEAVED_MIN_LINES = 4


def band_lines(n: int, fs_hz: float, band_hz: tuple[float, float]) -> NDArray[np.int64]:
    """DFT line indices of an ``n``-sample period inside ``band_hz`` (ends included)."""
    df = fs_hz / n
    k = np.arange(n // 2 + 1)
    tol = 1e-9 * df
    return k[(k * df >= band_hz[0] - tol) & (k * df <= band_hz[1] + tol)]


def multisine_lines(n: int, fs_hz: float, band_hz: tuple[float, float], lines: LineSet,
                    *, group: int = 4, seed: int = 1) -> tuple[NDArray[np.int64],
                                                               NDArray[np.int64]]:
    """Excited and unexcited line indices of the band for a line set.

    ``random-odd`` draws the left-out line of each group from ``seed``; a fixed seed gives
    every test of a campaign the same lines, so their FRFs share one grid.
    """
    band = band_lines(n, fs_hz, band_hz)
    if lines == "all":
        return band, band[:0]
    if lines != "random-odd":
        raise ValueError(f"unknown line set {lines!r}: 'all' or 'random-odd'")
    if group < 2:
        raise ValueError(f"group must be at least 2, got {group}")
    odd = band[band % 2 == 1]
    rng = np.random.default_rng(seed)
    keep = np.ones(odd.size, dtype=bool)
    for start in range(0, odd.size, group):
        members = np.arange(start, min(start + group, odd.size))
        if members.size == group:  # a short last group keeps all its lines
            keep[rng.choice(members)] = False
    excited = odd[keep]
    return excited, np.setdiff1d(band, excited)


def interleave(lines: ArrayLike, inputs: int = 2) -> tuple[NDArray[np.int64], ...]:
    """``inputs`` inputs' lines for a line set: input ``i`` has every ``inputs``-th line from
    the set's ``i``-th; an input without an end line of the set also gets its next line of
    the same pattern beyond that end (the set's end spacing continued), so that every line of
    the set lies between two of each input's lines. Two inputs on an odd-sized set: the first
    has both ends, the second one line beyond each."""
    ks = np.sort(np.asarray(lines, dtype=int))
    if inputs < 2:
        raise ValueError(f"interleaving needs at least 2 inputs, got {inputs}")
    if ks.size < inputs * INTERLEAVED_MIN_LINES:
        raise ValueError(f"{inputs} interleaved inputs need at least "
                         f"{inputs * INTERLEAVED_MIN_LINES} lines, got {ks.size}")
    steps = np.arange(1, inputs)
    below = ks[0] - (ks[1] - ks[0]) * steps[::-1]
    above = ks[-1] + (ks[-1] - ks[-2]) * steps
    if below[0] < 1:
        below_what = "" if inputs == 2 else f" {inputs - 1} spacings"
        raise ValueError(f"no line{below_what} below the set's first, {ks[0]}: it starts too "
                         "low")
    extended = np.concatenate([below, ks, above])  # ks[j] is extended[j + inputs − 1]

    def bracketing(i: int) -> NDArray[np.int64]:
        at = np.arange(i, ks.size, inputs) + inputs - 1
        before = [extended[at[0] - inputs]] if i != 0 else []
        after = [extended[at[-1] + inputs]] if at[-1] != ks.size + inputs - 2 else []
        return np.concatenate([before, extended[at], after]).astype(int)

    return tuple(bracketing(i) for i in range(inputs))


def crest_factor(x: NDArray[np.float64]) -> float:
    """Peak over rms of ``x`` with its mean removed (1.414 for one sine)."""
    x = np.asarray(x, dtype=float) - np.mean(x)
    rms = float(np.sqrt(np.mean(x * x)))
    return float(np.max(np.abs(x)) / rms) if rms > 0 else float("inf")


def synthesize(n: int, lines: NDArray[np.int64], spectrum: NDArray[np.complex128]
               ) -> NDArray[np.float64]:
    """One period: ``Σ |S_k| cos(2π k t/T + ∠S_k)`` for complex amplitudes ``S_k`` on ``lines``."""
    full = np.zeros(n // 2 + 1, dtype=complex)
    full[lines] = spectrum * (n / 2.0)
    return np.fft.irfft(full, n)


def _lp_norm_and_gradient(phases: NDArray[np.float64], n: int, lines: NDArray[np.int64],
                          amplitude: NDArray[np.float64], p: int
                          ) -> tuple[float, NDArray[np.float64]]:
    """``log ‖x‖_p`` of the period (up to a constant) and its gradient over the phases."""
    x = synthesize(n, lines, amplitude * np.exp(1j * phases))
    peak = float(np.max(np.abs(x)))
    xs = x / peak  # scaled so that x**p cannot overflow
    total = float(np.sum(xs**p))
    value = np.log(peak) + np.log(total) / p
    # d value/dx_t = x_t^(p−1)/Σx^p and dx_t/dφ_k = −A_k sin(ω_k t + φ_k)
    g = np.fft.rfft(xs ** (p - 1) / (peak * total))[lines]
    return value, -amplitude * np.imag(np.exp(1j * phases) * np.conj(g))


def low_crest_phases(n: int, lines: NDArray[np.int64], amplitude: NDArray[np.float64],
                     *, norms: tuple[int, ...] = (4, 8, 16, 32, 64, 128, 256),
                     max_iterations: int = 200) -> NDArray[np.float64]:
    """Phases (rad) per line giving a low crest factor for the amplitudes ``amplitude``.

    Schroeder phases, then the Lp norm of the period minimised over the phases (L-BFGS with
    the exact gradient) for each even ``p`` of ``norms`` in turn, each from the last; as ``p``
    grows the Lp norm tends to the peak, so the rms being fixed by the amplitudes, the crest
    factor falls. About 1.41 for 71 flat lines and 1.48 for 27 random-odd lines.
    """
    # ≈ 0.1 s to import: only a run with a multisine designs one
    from scipy import optimize

    amplitude = np.asarray(amplitude, dtype=float)
    kk = np.arange(1, lines.size + 1)
    phases = -np.pi * kk * (kk - 1) / lines.size
    best, best_phases = crest_factor(synthesize(n, lines, amplitude * np.exp(1j * phases))), phases
    for p in norms:
        if p % 2:
            raise ValueError(f"norms must be even, got {p}")
        found = optimize.minimize(_lp_norm_and_gradient, phases, args=(n, lines, amplitude, p),
                                  jac=True, method="L-BFGS-B",
                                  options={"maxiter": max_iterations})
        phases = found.x
        cf = crest_factor(synthesize(n, lines, amplitude * np.exp(1j * phases)))
        if cf < best:
            best, best_phases = cf, phases
    return np.angle(np.exp(1j * best_phases))
