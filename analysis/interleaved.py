"""Two-input FRFs from one periodic experiment with the inputs on interleaved lines.

Two inputs ``u1``, ``u2`` and one output ``y``, all measured, obey per line
``Y = H1·U1 + H2·U2``. Input 1's multisine excites every second line of the set (``L1``),
input 2's the others (``L2``); both play the whole time, so there is no switch and no
transient after the first periods, and each line carries its actuator's whole share of the
power. On ``L1`` the output is mostly ``H1·U1``; on ``L2`` mostly ``H2·U2``, but ``U1`` there
is not zero: it is what input 1 does when the other input moves the system (the stinger's
force when the seat moves the lever). So each FRF is measured on its own lines with the other
FRF's part subtracted, that FRF taken between its own lines:

    H2(L2) = (Y − H1*·U1) / U2,   H1(L1) = (Y − H2*·U2) / U1,

``H*`` the other FRF interpolated by a not-a-knot cubic spline of ``1/H`` over frequency
(a mechanical admittance's reciprocal, an impedance, is close to a polynomial in frequency:
on the simulated rig's model, 63 pilots, lines every 0.2 Hz interpolated at the 0.1 Hz lines
between them, ``1/H`` is exact to 4·10⁻⁵ dB for H_FDFT and 8·10⁻⁴ dB for H_BDFT, ends
its ends extrapolated, where ``H`` itself is off by up to 0.3 dB). Three sweeps of the pair
of equations settle it (the loop gain is the product of both cross terms). The FRFs are given
on every line of the set: on the other input's lines each is the same interpolation
(``interpolated`` in the result). Nothing is extrapolated: the input that does not have an end
line of the set plays one line beyond it (:func:`~analysis.multisine.interleave`), as a spline
extrapolated one line amplifies the noise four times (0.87 times between lines).

Every kept period gives one estimate of both FRFs by the same arithmetic; the result is the
estimate from the periods' mean spectra, its variance the scatter of the per-period estimates
over their number, the 95 % bound that of :func:`~analysis.frf_base.scatter_radius_any_shape`
(as for the alternating design). The first periods are discarded while the response still
settles (:func:`~analysis.periodic.steady_start`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from analysis.frf_base import Channel, complex_from_dict, complex_to_dict, record_samples
from analysis.mimo import MimoFRF
from analysis.multisine import INTERLEAVED_MIN_LINES
from analysis.periodic import PeriodSpectra, steady_start

__all__ = ["InterleavedFRF", "InterleavedPeriodicAccumulator", "solve_interleaved"]

_SWEEPS = 3


def _spline_matrix(x_from: NDArray[np.float64], x_to: NDArray[np.float64]
                   ) -> NDArray[np.float64]:
    """``W`` with ``W @ v`` the not-a-knot cubic spline through ``(x_from, v)`` at ``x_to``."""
    return CubicSpline(x_from, np.eye(x_from.size), axis=0)(x_to)


def solve_interleaved(u1: NDArray[np.complex128], u2: NDArray[np.complex128],
                      y: NDArray[np.complex128], first: NDArray[np.bool_],
                      freq_hz: NDArray[np.float64]
                      ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """``(H1, H2)`` on every line from spectra of shape ``(..., lines)``; ``first`` marks
    input 1's lines (module docstring)."""
    i1, i2 = np.flatnonzero(first), np.flatnonzero(~first)
    to2 = _spline_matrix(freq_hz[i1], freq_hz[i2])
    to1 = _spline_matrix(freq_hz[i2], freq_hz[i1])
    with np.errstate(divide="ignore", invalid="ignore"):
        h1 = y[..., i1] / u1[..., i1]
        for _ in range(_SWEEPS):
            h1_on2 = 1.0 / ((1.0 / h1) @ to2.T)
            h2 = (y[..., i2] - h1_on2 * u1[..., i2]) / u2[..., i2]
            h2_on1 = 1.0 / ((1.0 / h2) @ to1.T)
            h1 = (y[..., i1] - h2_on1 * u2[..., i1]) / u1[..., i1]
        h1_on2 = 1.0 / ((1.0 / h1) @ to2.T)
    full1 = np.empty(y.shape, dtype=complex)
    full2 = np.empty(y.shape, dtype=complex)
    full1[..., i1], full1[..., i2] = h1, h1_on2
    full2[..., i2], full2[..., i1] = h2, h2_on1
    return full1, full2


@dataclass(frozen=True, eq=False)
class InterleavedFRF(MimoFRF):
    """One FRF of an interleaved two-input estimate: ``h_pairs`` holds one estimate per kept
    period, ``h_mean`` the estimate from the mean spectra (the value given), ``interpolated``
    the lines its own input did not excite. No matrix is inverted: ``condition`` is 1."""

    h_mean: NDArray[np.complex128] = field(default_factory=lambda: np.zeros(0, complex))
    interpolated: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, bool))

    estimator = "mimo-interleaved"

    @property
    def hv(self) -> NDArray[np.complex128]:
        return self.h_mean

    h1 = hv
    h2 = hv

    def to_dict(self) -> dict[str, Any]:
        """The two-input layout (periods in ``h_pairs``), plus ``h_mean`` and
        ``interpolated_hz``."""
        return super().to_dict() | {
            "h_mean": complex_to_dict(self.h_mean),
            "interpolated_hz": self.freq_hz[self.interpolated].tolist()}

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> InterleavedFRF:
        if "h_mean" not in doc or "interpolated_hz" not in doc:
            raise ValueError("interleaved FRF JSON: missing key(s) 'h_mean', 'interpolated_hz'")
        base = MimoFRF.from_dict(doc)
        h_mean = complex_from_dict(doc["h_mean"], "h_mean")
        if h_mean.shape != base.freq_hz.shape:
            raise ValueError(f"interleaved FRF JSON: 'h_mean' must have {base.freq_hz.size} "
                             "values, one per line of 'freq_hz'")
        interpolated = np.isin(np.round(base.freq_hz, 9),
                               np.round(np.asarray(doc["interpolated_hz"], float), 9))
        return cls(**{k: getattr(base, k) for k in base.__dataclass_fields__},
                   h_mean=h_mean, interpolated=interpolated)


class InterleavedPeriodicAccumulator:
    """Streaming interleaved estimator (module docstring); periods are cut at sample 0.

    Parameters
    ----------
    fs_hz, record_s : sample rate, Hz, and period, s (a whole number of samples).
    lines1, lines2 : DFT line indices of the period excited by input 1 and by input 2.
    report_lines : the lines the FRFs are given on, between each input's first and last line
        (default: all of both inputs' there).
    steady_tol : relative floor of the transient test (:func:`~analysis.periodic.steady_start`).
    """

    def __init__(self, fs_hz: float, record_s: float, lines1: ArrayLike, lines2: ArrayLike, *,
                 report_lines: ArrayLike | None = None, steady_tol: float = 0.01,
                 inputs: tuple[Channel, Channel] = (Channel("u1"), Channel("u2")),
                 output: Channel = Channel("y")) -> None:
        n = record_samples(record_s, fs_hz)
        l1, l2 = np.asarray(lines1, dtype=int), np.asarray(lines2, dtype=int)
        if min(l1.size, l2.size) < INTERLEAVED_MIN_LINES or np.intersect1d(l1, l2).size:
            raise ValueError(f"each input needs at least {INTERLEAVED_MIN_LINES} lines of its "
                             "own")
        self.lines = np.union1d(l1, l2)
        if self.lines.min() < 1 or self.lines.max() >= n // 2:
            raise ValueError(f"lines must be inside (0, n/2) for n = {n}")
        lo, hi = max(l1.min(), l2.min()), min(l1.max(), l2.max())
        self.report = (self.lines[(self.lines >= lo) & (self.lines <= hi)]
                       if report_lines is None else np.asarray(report_lines, dtype=int))
        if not np.all(np.isin(self.report, self.lines)) or self.report.min() < lo \
                or self.report.max() > hi:
            raise ValueError("the FRFs' lines must be lines of the inputs, between each "
                             "input's first and last")
        self._shown = np.isin(self.lines, self.report)
        self.fs_hz, self.record_s, self.n = float(fs_hz), float(record_s), n
        self.first = np.isin(self.lines, l1)
        self.steady_tol = steady_tol
        self.inputs, self.output = inputs, output
        self._cutter = PeriodSpectra(n, 3, self.lines)
        self._periods: list[NDArray[np.complex128]] = []  # 3 × lines each: u1, u2, y

    @property
    def freq_hz(self) -> NDArray[np.float64]:
        """The lines the FRFs are given on, Hz."""
        return self.report / self.record_s

    @property
    def n_periods(self) -> int:
        """Whole periods received (kept or not)."""
        return len(self._periods)

    def _start(self) -> int:
        return steady_start(np.array([p[2] for p in self._periods]), self.steady_tol)

    @property
    def n_averages(self) -> int:
        """Periods the estimate keeps now."""
        return self.n_periods - self._start() if self._periods else 0

    def add(self, u1: ArrayLike, u2: ArrayLike, y: ArrayLike) -> int:
        """Append aligned samples of both inputs and the output; returns periods completed."""
        done = self._cutter.add(u1, u2, y)
        self._periods.extend(done)
        return len(done)

    def result(self) -> tuple[InterleavedFRF, InterleavedFRF]:
        """``(H1, H2)`` on every line; ``ValueError`` before the first whole period."""
        if not self._periods:
            raise ValueError("no whole period received yet")
        start = self._start()
        spec = np.array(self._periods[start:])  # periods × channel × lines
        all_hz, shown = self.lines / self.record_s, self._shown
        per_period = solve_interleaved(spec[:, 0], spec[:, 1], spec[:, 2], self.first, all_hz)
        mean = spec.mean(axis=0)
        of_means = solve_interleaved(mean[0], mean[1], mean[2], self.first, all_hz)
        common = dict(freq_hz=self.freq_hz, condition=np.ones(self.report.size),
                      periods_discarded=start, fs_hz=self.fs_hz, record_s=self.record_s,
                      output=(self.output,))
        return tuple(InterleavedFRF(h_pairs=h[:, shown], h_mean=hm[shown],
                                    interpolated=interp[shown], input=channel, **common)
                     for h, hm, interp, channel in zip(per_period, of_means,
                                                       (~self.first, self.first), self.inputs))
