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
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from analysis.frf_base import Channel, complex_from_dict, complex_to_dict, record_samples
from analysis.mimo import MimoFRF
from analysis.multisine import INTERLEAVED_MIN_LINES
from analysis.periodic import PeriodSpectra, steady_start

__all__ = ["InterleavedFRF", "InterleavedPeriodicAccumulator", "solve_interleaved",
           "solve_interleaved_inputs"]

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
    h1, h2 = solve_interleaved_inputs(np.stack([u1, u2], axis=-2), y,
                                      np.where(first, 0, 1), freq_hz)
    return h1, h2


def solve_interleaved_inputs(u: NDArray[np.complex128], y: NDArray[np.complex128],
                             owner: NDArray[np.int64], freq_hz: NDArray[np.float64], *,
                             subtract: bool = True) -> tuple[NDArray[np.complex128], ...]:
    """One FRF per input on every line, from input spectra ``u`` of shape
    ``(..., inputs, lines)`` and output spectra ``y`` of shape ``(..., lines)``; ``owner``
    says which input excites each line.

    ``subtract``: each FRF on its own lines with the others' parts subtracted through their
    own estimates, swept three times (module docstring), in the order 2, …, N, 1 (two inputs:
    the sweeps of the combined test). Without it, each FRF is ``Y/U_i`` on its own lines:
    what a run exciting input ``i`` alone measures, whatever the other inputs read there
    (:mod:`protocols` uses it for the platform's axes, which move only on their own lines).
    """
    n_inputs = u.shape[-2]
    own = [np.flatnonzero(owner == i) for i in range(n_inputs)]
    others = [np.flatnonzero(owner != i) for i in range(n_inputs)]
    to_all = [_spline_matrix(freq_hz[own[j]], freq_hz) for j in range(n_inputs)]

    def on(j: int, where: NDArray[np.int64], h_j: NDArray[np.complex128]
           ) -> NDArray[np.complex128]:
        return 1.0 / ((1.0 / h_j) @ to_all[j][where].T)

    h: list[NDArray[np.complex128] | None] = [None] * n_inputs
    with np.errstate(divide="ignore", invalid="ignore"):
        for i in (range(n_inputs) if not subtract else (0,)):
            h[i] = y[..., own[i]] / u[..., i, own[i]]
        for _ in range(_SWEEPS if subtract else 0):
            for i in (*range(1, n_inputs), 0):
                rest = y[..., own[i]]
                for j in range(n_inputs):
                    if j != i and h[j] is not None:
                        rest = rest - on(j, own[i], h[j]) * u[..., j, own[i]]
                h[i] = rest / u[..., i, own[i]]
        out = []
        for i in range(n_inputs):
            full = np.empty(y.shape, dtype=complex)
            full[..., own[i]], full[..., others[i]] = h[i], on(i, others[i], h[i])
            out.append(full)
    return tuple(out)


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
    *lines : DFT line indices of the period excited by each input (two or more), disjoint.
    report_lines : the lines the FRFs are given on, between each input's first and last line
        (default: all of the inputs' there).
    steady_tol : relative floor of the transient test (:func:`~analysis.periodic.steady_start`).
    inputs, output : the channels, one input per line set.
    input_responses : per input, its channel's known response (as
        :class:`~analysis.periodic.PeriodicAccumulator`'s ``input_response``) or None,
        divided out of its spectrum.
    subtract : as :func:`solve_interleaved_inputs`'s.
    """

    def __init__(self, fs_hz: float, record_s: float, *lines: ArrayLike,
                 report_lines: ArrayLike | None = None, steady_tol: float = 0.01,
                 inputs: tuple[Channel, ...] | None = None, output: Channel = Channel("y"),
                 input_responses: Sequence[Callable[[NDArray[np.float64]],
                                                    NDArray[np.complex128]] | None] = (),
                 subtract: bool = True) -> None:
        n = record_samples(record_s, fs_hz)
        own = [np.asarray(ls, dtype=int) for ls in lines]
        if len(own) < 2:
            raise ValueError("an interleaved estimate needs two inputs or more")
        if min(ls.size for ls in own) < INTERLEAVED_MIN_LINES or \
                sum(ls.size for ls in own) != np.unique(np.concatenate(own)).size:
            raise ValueError(f"each input needs at least {INTERLEAVED_MIN_LINES} lines of its "
                             "own")
        self.lines = np.unique(np.concatenate(own))
        if self.lines.min() < 1 or self.lines.max() >= n // 2:
            raise ValueError(f"lines must be inside (0, n/2) for n = {n}")
        lo, hi = max(ls.min() for ls in own), min(ls.max() for ls in own)
        self.report = (self.lines[(self.lines >= lo) & (self.lines <= hi)]
                       if report_lines is None else np.asarray(report_lines, dtype=int))
        if not np.all(np.isin(self.report, self.lines)) or self.report.min() < lo \
                or self.report.max() > hi:
            raise ValueError("the FRFs' lines must be lines of the inputs, between each "
                             "input's first and last")
        self._shown = np.isin(self.lines, self.report)
        self.fs_hz, self.record_s, self.n = float(fs_hz), float(record_s), n
        self.owner = np.zeros(self.lines.size, dtype=int)
        for i, ls in enumerate(own):
            self.owner[np.isin(self.lines, ls)] = i
        self.first = self.owner == 0
        self.steady_tol, self.subtract = steady_tol, subtract
        self.inputs = inputs or tuple(Channel(f"u{i + 1}") for i in range(len(own)))
        if len(self.inputs) != len(own):
            raise ValueError(f"{len(own)} line sets for {len(self.inputs)} input channels")
        self.output = output
        responses = list(input_responses) + [None] * (len(own) - len(input_responses))
        all_hz = self.lines / record_s
        self._input_inverse = np.array([np.ones(self.lines.size) if r is None
                                        else 1.0 / np.asarray(r(all_hz)) for r in responses])
        self._cutter = PeriodSpectra(n, len(own) + 1, self.lines)
        self._periods: list[NDArray[np.complex128]] = []  # (inputs + 1) × lines each, y last

    @property
    def freq_hz(self) -> NDArray[np.float64]:
        """The lines the FRFs are given on, Hz."""
        return self.report / self.record_s

    @property
    def n_periods(self) -> int:
        """Whole periods received (kept or not)."""
        return len(self._periods)

    def _start(self) -> int:
        return steady_start(np.array([p[-1] for p in self._periods]), self.steady_tol)

    @property
    def n_averages(self) -> int:
        """Periods the estimate keeps now."""
        return self.n_periods - self._start() if self._periods else 0

    def add(self, *signals: ArrayLike) -> int:
        """Append aligned samples of every input, then the output; returns periods
        completed."""
        if len(signals) != len(self.inputs) + 1:
            raise ValueError(f"add() takes {len(self.inputs)} inputs and the output, got "
                             f"{len(signals)} signals")
        done = self._cutter.add(*signals)
        self._periods.extend(done)
        return len(done)

    def result(self) -> tuple[InterleavedFRF, ...]:
        """One FRF per input on every line; ``ValueError`` before the first whole period."""
        if not self._periods:
            raise ValueError("no whole period received yet")
        start = self._start()
        spec = np.array(self._periods[start:])  # periods × channel × lines
        u, y = spec[:, :-1] * self._input_inverse, spec[:, -1]
        all_hz, shown = self.lines / self.record_s, self._shown
        per_period = solve_interleaved_inputs(u, y, self.owner, all_hz, subtract=self.subtract)
        of_means = solve_interleaved_inputs(u.mean(axis=0), y.mean(axis=0), self.owner, all_hz,
                                            subtract=self.subtract)
        common = dict(freq_hz=self.freq_hz, condition=np.ones(self.report.size),
                      periods_discarded=start, fs_hz=self.fs_hz, record_s=self.record_s,
                      output=(self.output,))
        return tuple(InterleavedFRF(h_pairs=h[:, shown], h_mean=hm[shown],
                                    interpolated=(self.owner != i)[shown], input=channel,
                                    **common)
                     for i, (h, hm, channel) in enumerate(zip(per_period, of_means,
                                                              self.inputs)))
