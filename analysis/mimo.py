"""Two-input FRFs from periodic excitation in alternating experiments (orthogonal multisines).

Two inputs ``u1``, ``u2`` (both measured) and one output ``y`` obey, per line,
``Y = H1·U1 + H2·U2``. Both inputs carry multisines on the same lines; the experiments
alternate in blocks of ``block_periods`` periods, the second input's multisine negated in every
second block (a 2 × 2 Hadamard design), so each line's input matrix over one pair of blocks,

    U = [[U1(+), U1(−)],
         [U2(+), U2(−)]],

is well conditioned and ``[H1, H2] = [Y(+), Y(−)] · U⁻¹`` (Dobrowiecki, Schoukens & Guillaume,
IEEE TIM 55(3), 2006). The first ``settle_periods`` periods of every block follow a switch and
hold its transient: they are discarded; the others are averaged into the block's spectra. Every complete (+, −) pair of
blocks gives one estimate of ``(H1, H2)``; their mean is the result, its variance the sample
variance over pairs divided by their number. The 95 % circle is the larger of
``r² = σ² · F(2, 2P−2; 0.95)`` (as for the periodic estimator, right for a circular scatter)
and ``r² = λ_max · F(1, P−1; 0.95)`` along the principal axis of the pairs' scatter: the
feedthrough's scatter over pairs is elongated (a gain-like error), and the circle alone then
held the exact H_BDFT on 83–87 % of lines instead of 95 %. The 2-norm condition number of
``U`` is reported per line (the largest over pairs); lines above ``max_condition`` are flagged.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from analysis import strict_json
from analysis.frf_base import (
    Channel,
    CircleBounds,
    complex_from_dict,
    complex_to_dict,
    record_samples,
    scatter_radius_any_shape,
)
from analysis.periodic import PeriodSpectra

__all__ = ["MimoFRF", "TWO_INPUT_ESTIMATORS", "TwoInputPeriodicAccumulator", "solve_pairs"]

#: the estimators of a combined test: both FRFs from one run, one estimate per average each
#: (alternating experiments, and interleaved lines: :mod:`analysis.interleaved`)
TWO_INPUT_ESTIMATORS = ("mimo-periodic", "mimo-interleaved")


def solve_pairs(u1: NDArray[np.complex128], u2: NDArray[np.complex128],
                y: NDArray[np.complex128]) -> tuple[NDArray, NDArray, NDArray]:
    """``(H1, H2, cond)`` per pair and line from block spectra of shape pairs × 2 × lines
    (axis 1: experiment + then −)."""
    u = np.stack([u1, u2], axis=1)  # pairs × input × experiment × lines
    u = np.moveaxis(u, -1, 1)  # pairs × lines × input × experiment
    yy = np.moveaxis(y, -1, 1)[:, :, None, :]  # pairs × lines × 1 × experiment
    h = yy @ np.linalg.inv(u)  # pairs × lines × 1 × input
    cond = np.linalg.cond(u)
    return h[:, :, 0, 0], h[:, :, 0, 1], cond


@dataclass(frozen=True, eq=False)
class MimoFRF(CircleBounds):
    """One of the two FRFs of a two-input estimate; the reading interface of
    :class:`~analysis.frf.FRF`. ``h_pairs`` holds one estimate per (+, −) block pair."""

    freq_hz: NDArray[np.float64]
    h_pairs: NDArray[np.complex128]  # pairs × lines
    condition: NDArray[np.float64]  # per line, the largest over pairs
    periods_discarded: int
    fs_hz: float
    record_s: float
    max_condition: float = 10.0
    input: Channel = field(default_factory=lambda: Channel("u"))
    output: tuple[Channel, ...] = field(default_factory=lambda: (Channel("y"),))

    estimator = "mimo-periodic"
    n_outputs = 1
    overlap = 0.0
    window = "rectangular"

    @property
    def n_averages(self) -> int:
        """Block pairs averaged."""
        return int(self.h_pairs.shape[0])

    @property
    def n_effective(self) -> float:
        return float(self.n_averages)

    @property
    def hv(self) -> NDArray[np.complex128]:
        return self.h_pairs.mean(axis=0)

    h1 = hv
    h2 = hv

    @property
    def variance(self) -> NDArray[np.float64]:
        p = self.n_averages
        if p < 2:
            return np.full(self.freq_hz.shape, np.inf)
        spread = self.h_pairs - self.h_pairs.mean(axis=0)
        return np.sum(np.abs(spread) ** 2, axis=0) / (p - 1) / p

    @property
    def coherence(self) -> NDArray[np.float64]:
        """``|H̄|² / mean|H_p|²`` over pairs: 1 without scatter, lower with noise."""
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.abs(self.hv) ** 2 / np.mean(np.abs(self.h_pairs) ** 2, axis=0)
        return np.clip(np.nan_to_num(g), 0.0, 1.0)

    @property
    def ill_conditioned(self) -> NDArray[np.bool_]:
        return self.condition > self.max_condition

    def ci95_radius(self) -> NDArray[np.float64]:
        return scatter_radius_any_shape(self.h_pairs)

    def to_dict(self) -> dict[str, Any]:
        """The FRF JSON layout, plus ``h_pairs`` (from which it is rebuilt), ``condition``
        and ``ill_conditioned_hz``."""
        lo, hi = self.gain_ci95
        return {
            "estimator": self.estimator, "freq_hz": self.freq_hz.tolist(),
            "hv": complex_to_dict(self.hv), "h1": complex_to_dict(self.hv),
            "h2": complex_to_dict(self.hv), "coherence": self.coherence.tolist(),
            "gain_ci95": {"lo": lo.tolist(), "hi": hi.tolist()},
            "phase_ci95_deg": self.phase_ci95_deg.tolist(),
            "n_averages": self.n_averages, "n_effective": self.n_effective,
            "periods_discarded": self.periods_discarded, "fs_hz": self.fs_hz,
            "record_s": self.record_s, "overlap": 0.0, "window": self.window,
            "input": self.input.to_dict(), "output": self.output[0].to_dict(),
            "h_pairs": [complex_to_dict(h) for h in self.h_pairs],
            "condition": self.condition.tolist(), "max_condition": self.max_condition,
            "ill_conditioned_hz": self.freq_hz[self.ill_conditioned].tolist(),
            "distortion_db": None,
        }

    def to_json(self) -> str:
        return strict_json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> MimoFRF:
        missing = [k for k in ("freq_hz", "h_pairs", "condition", "fs_hz", "record_s")
                   if k not in doc]
        if missing:
            raise ValueError(f"two-input FRF JSON: missing key(s) {', '.join(missing)}")
        freq = np.asarray(doc["freq_hz"], dtype=float)
        pairs = np.array([complex_from_dict(h, "h_pairs") for h in doc["h_pairs"]])
        cond = np.asarray(doc["condition"], dtype=float)
        if pairs.ndim != 2 or pairs.shape[1] != freq.size or cond.shape != freq.shape:
            raise ValueError(f"two-input FRF JSON: 'h_pairs' and 'condition' must have "
                             f"{freq.size} values per entry, one per line of 'freq_hz'")
        return cls(freq_hz=freq, h_pairs=pairs, condition=cond,
                   periods_discarded=int(doc.get("periods_discarded", 0)),
                   fs_hz=float(doc["fs_hz"]), record_s=float(doc["record_s"]),
                   max_condition=float(doc.get("max_condition", 10.0)),
                   input=Channel(**doc.get("input", {"name": "u"})),
                   output=(Channel(**doc.get("output", {"name": "y"})),))


class TwoInputPeriodicAccumulator:
    """Streaming two-input estimator (module docstring); periods are cut at sample 0.

    Parameters
    ----------
    fs_hz, record_s : sample rate and period, s.
    lines : DFT line indices of the period excited in both inputs.
    block_periods : periods per experiment block.
    settle_periods : periods discarded at the start of every block (the switch's transient).
    first_period : index, in the run's block pattern, of the first period fed; blocks with a
        period before it are incomplete and not used. Block ``b`` is experiment ``b % 2``.
    """

    def __init__(self, fs_hz: float, record_s: float, lines: ArrayLike, *, block_periods: int,
                 settle_periods: int = 1, first_period: int = 0, max_condition: float = 10.0,
                 inputs: tuple[Channel, Channel] = (Channel("u1"), Channel("u2")),
                 output: Channel = Channel("y")) -> None:
        n = record_samples(record_s, fs_hz)
        if not 1 <= settle_periods < block_periods:
            raise ValueError(f"settle_periods must be in [1, block_periods), got "
                             f"{settle_periods} of {block_periods}")
        self.fs_hz, self.record_s, self.n = float(fs_hz), float(record_s), n
        self.lines = np.asarray(lines, dtype=int)
        self.block_periods = block_periods
        self.settle_periods = settle_periods
        self.first_period = first_period
        self.max_condition = max_condition
        self.inputs, self.output = inputs, output
        self._cutter = PeriodSpectra(n, 3, self.lines)
        self._periods: dict[int, NDArray[np.complex128]] = {}  # period index → 3 × lines
        self._next = first_period

    @property
    def freq_hz(self) -> NDArray[np.float64]:
        return self.lines / self.record_s

    @property
    def n_periods(self) -> int:
        return self._next - self.first_period

    def _pairs(self) -> list[int]:
        """First blocks (experiment +) of the complete (+, −) pairs received."""
        e = self.block_periods
        first_block = -(-self.first_period // e)  # the first block that starts at or after
        first_block += first_block % 2  # pairs start with experiment +
        complete = self._next // e  # blocks whose every period has arrived
        return list(range(first_block, complete - 1, 2))

    @property
    def n_averages(self) -> int:
        return len(self._pairs())

    def add(self, u1: ArrayLike, u2: ArrayLike, y: ArrayLike) -> int:
        """Append aligned samples of both inputs and the output; returns periods completed."""
        done = self._cutter.add(u1, u2, y)
        for spec in done:
            if self._next % self.block_periods >= self.settle_periods:  # else settling
                self._periods[self._next] = spec
            self._next += 1
        return len(done)

    def _block(self, b: int) -> NDArray[np.complex128]:
        e = self.block_periods
        return np.mean([self._periods[q] for q in range(b * e + self.settle_periods,
                                                         (b + 1) * e)], axis=0)

    def result(self) -> tuple[MimoFRF, MimoFRF]:
        """``(H1, H2)``; ``ValueError`` before the first complete pair of blocks."""
        firsts = self._pairs()
        if not firsts:
            raise ValueError("no complete pair of experiment blocks yet")
        blocks = np.array([[self._block(b), self._block(b + 1)] for b in firsts])
        # blocks: pairs × experiment × channel × lines
        h1, h2, cond = solve_pairs(blocks[:, :, 0], blocks[:, :, 1], blocks[:, :, 2])
        used = len(firsts) * 2 * (self.block_periods - self.settle_periods)
        common = dict(freq_hz=self.freq_hz, condition=cond.max(axis=0),
                      periods_discarded=self.n_periods - used, fs_hz=self.fs_hz,
                      record_s=self.record_s, max_condition=self.max_condition,
                      output=(self.output,))
        return (MimoFRF(h_pairs=h1, input=self.inputs[0], **common),
                MimoFRF(h_pairs=h2, input=self.inputs[1], **common))
