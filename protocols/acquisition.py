"""What a run measures while it excites: the drive and control of each actuator cut into
control frames, the FRF estimator fed from the first acquired sample, the crest factor, and
when to stop (``averages`` reached, or every line within ``precision_db``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from analysis.frf import FRF, WelchAccumulator, backward_difference_response
from analysis.frf_base import Channel, within_precision
from analysis.interleaved import InterleavedPeriodicAccumulator
from analysis.mimo import MimoFRF, TwoInputPeriodicAccumulator
from analysis.miso import MisoWelchAccumulator
from analysis.multisine import crest_factor
from analysis.periodic import PeriodicAccumulator, PeriodicFRF
from drivers.clock import RigClock
from drivers.streams import CHANNELS, IMU_ANGULAR_ACCEL_CHANNELS
from protocols.actuators import Actuator
from protocols.control import ControlStatus
from protocols.definition import Acquisition, TestDefinition
from protocols.drives import DriveLoop, MultisineDrive
from protocols.recording import RunRecorder

__all__ = ["AcquiredFRFs", "CrestMeter", "ExcitedPart", "RunExcitation", "acquisition_for", "estimate_summary",
           "stop_reason"]


def estimate_summary(frf: FRF) -> dict[str, Any]:
    """The running FRF for live plots: lines, gain and its 95 % bounds, phase (deg) and its
    half-width, coherence, averages."""
    lo, hi = frf.gain_ci95
    return {"n_averages": frf.n_averages, "freq_hz": frf.freq_hz.tolist(),
            "gain": np.abs(frf.hv).tolist(), "gain_lo": lo.tolist(), "gain_hi": hi.tolist(),
            "phase_deg": np.degrees(np.unwrap(np.angle(frf.hv))).tolist(),
            "phase_ci95_deg": np.nan_to_num(frf.phase_ci95_deg, nan=180.0).tolist(),
            "coherence": frf.coherence.tolist(), "input": frf.input.name,
            "output": frf.output[0].name, "unit": f"{frf.output[0].unit}/({frf.input.unit})"}


class ExcitedPart:
    """One actuator of a run with its drive loop, and the drive and control it has played
    and measured from the excitation's start (cut into control frames)."""

    def __init__(self, actuator: Actuator, loop: DriveLoop, control_channel: str,
                 drive_index: int = 0) -> None:
        self.actuator, self.loop, self.control_channel = actuator, loop, control_channel
        self.drive_index = drive_index  #: which of the actuator's drives it plays (its axis)
        self.drive: list[NDArray[np.float64]] = []
        self.control: list[NDArray[np.float64]] = []
        self.crest = CrestMeter(loop.frame_n)

    def has_frame(self, index: int, frame_n: int) -> bool:
        need = (index + 1) * frame_n
        return (sum(v.size for v in self.control) >= need
                and sum(v.size for v in self.drive) >= need)

    def frame(self, index: int, frame_n: int) -> ControlStatus:
        self.drive[:] = [np.concatenate(self.drive)]
        self.control[:] = [np.concatenate(self.control)]
        lo, hi = index * frame_n, (index + 1) * frame_n
        return self.loop.frame_done(self.drive[0][lo:hi], self.control[0][lo:hi])


def _channel(name: str) -> Channel:
    return Channel(name, CHANNELS[name][0])


@dataclass
class RunExcitation:
    """The run's excitation: its parts, and how far the drive has been written."""

    parts: list[ExcitedPart]
    frame_n: int
    control_meta: list[dict]
    actuators: list[Actuator] = field(default_factory=list)  #: those switched on
    on: bool = False
    k_start: int = 0
    drive_written: int = 0

    @property
    def distinct_actuators(self) -> list[Actuator]:
        """Each actuator once (the platform's axes share one), in the parts' order."""
        out: list[Actuator] = []
        for part in self.parts:
            if not any(part.actuator is a for a in out):
                out.append(part.actuator)
        return out

    def write_ahead(self, clock: RigClock, recorder: RunRecorder, k_to: int) -> None:
        """Write every part's drive up to ``k_to`` plus the actuators' lead, and record it."""
        if not self.on:
            return
        upto = k_to + clock.seconds(max(p.actuator.lead_s for p in self.parts))
        n = upto - self.drive_written
        if n <= 0:
            return
        for actuator in self.distinct_actuators:
            members = [p for p in self.parts if p.actuator is actuator]
            drives = [p.loop.take(n) for p in members]
            played = actuator.play(self.drive_written, drives[0] if len(members) == 1
                                   else np.stack(drives, axis=1), upto)
            for part, values in zip(members, played.T if len(members) > 1 else (played,)):
                recorder.write("/drive", self.drive_written, {
                    "k0": self.drive_written,
                    "kind": actuator.drive_kinds[part.drive_index],
                    "values": np.round(values, 6)})
                part.drive.append(np.ascontiguousarray(values))
        self.drive_written = upto


class AcquiredFRFs:
    """The run's FRF estimator from the first acquired sample ``k0`` on: Welch for random
    excitation (multi-input for several axes), periodic for a multisine, two-input periodic
    (interleaved or alternating) for the combined test, interleaved for several axes."""

    def __init__(self, acc: WelchAccumulator | PeriodicAccumulator
                 | TwoInputPeriodicAccumulator | InterleavedPeriodicAccumulator,
                 inputs: tuple[str, ...], output: str, k0: int, averages_s: float) -> None:
        self.acc, self.inputs, self.output, self.k0 = acc, inputs, output, k0
        self.averages_s = averages_s  # rig time per average
        self._coherence: tuple[int, float | None] = (0, None)  # (at n_averages, value)

    def feed(self, data: dict[str, NDArray[np.float64]], use: NDArray[np.bool_]) -> None:
        if np.any(use):
            self.acc.add(*(data[name][use] for name in self.inputs), data[self.output][use])

    @property
    def n_averages(self) -> int:
        return self.acc.n_averages

    @property
    def n_received(self) -> int:
        """Periods (or Welch segments) received: a new estimate is due when it grows."""
        return getattr(self.acc, "n_periods", self.acc.n_averages)

    def result(self) -> list[FRF | PeriodicFRF | MimoFRF]:
        out = self.acc.result()
        return list(out) if isinstance(out, tuple) else [out]

    def inputs_problem(self, max_coherence: float) -> str | None:
        """Why the inputs cannot be separated (several axes driven at random whose inputs
        move together past ``max_coherence``), or None."""
        correlated = getattr(self.acc, "correlated", None)
        return correlated(max_coherence) if correlated is not None else None

    def median_coherence(self) -> float | None:
        """Median coherence of the first FRF (estimated again only when an average is added)."""
        n = self.acc.n_averages
        if n == 0:
            return None
        if self._coherence[0] != n:
            self._coherence = (n, float(np.median(self.result()[0].coherence)))
        return self._coherence[1]


def _input_response(channel: str, fs_hz: float):
    """What an FRF input channel measures of the quantity it stands for, where that is not
    1: an angular acceleration is the rate's backward difference (drivers.streams)."""
    if channel in IMU_ANGULAR_ACCEL_CHANNELS:
        return lambda freq_hz: backward_difference_response(freq_hz, fs_hz)
    return None


def acquisition_for(d: TestDefinition, fs_hz: float, parts: list[ExcitedPart], k_start: int,
                     first_frame: int, frame_n: int) -> AcquiredFRFs:
    acq = d.acquisition
    k0 = k_start + first_frame * frame_n
    loop = parts[0].loop
    if d.design == "interleaved":
        inputs = tuple(part.frf.input for part in d.parts)
        acc = InterleavedPeriodicAccumulator(
            fs_hz, acq.record_s, *(part.loop.excited for part in parts),
            report_lines=loop.set_lines, inputs=tuple(_channel(name) for name in inputs),
            output=_channel(d.frf.output),
            input_responses=[_input_response(name, fs_hz) for name in inputs],
            # the combined test's shaker and seat act on the lever together: each FRF is the
            # other input held at zero; the platform's axes move only on their own lines
            subtract=d.second is not None)
        return AcquiredFRFs(acc, inputs, d.frf.output, k0, acq.record_s)
    if len(d.parts) > 1 and d.design is None:  # several axes, random: independent drives
        inputs = tuple(part.frf.input for part in d.parts)
        acc = MisoWelchAccumulator(
            fs_hz, acq.record_s, acq.overlap, acq.window, band_hz=d.excitation.band_hz,
            inputs=tuple(_channel(name) for name in inputs), output=_channel(d.frf.output),
            input_responses=[_input_response(name, fs_hz) for name in inputs])
        return AcquiredFRFs(acc, inputs, d.frf.output, k0, acq.record_s)
    if d.second is not None:
        acc = TwoInputPeriodicAccumulator(
            fs_hz, acq.record_s, loop.excited, block_periods=d.second.block_periods,
            settle_periods=d.second.settle_periods, first_period=first_frame,
            inputs=(_channel(d.frf.input), _channel(d.second.frf.input)),
            output=_channel(d.frf.output))
        return AcquiredFRFs(acc, (d.frf.input, d.second.frf.input), d.frf.output, k0,
                            2 * d.second.block_periods * acq.record_s)
    channels = {"input": _channel(d.frf.input), "output": _channel(d.frf.output),
                "input_response": _input_response(d.frf.input, fs_hz)}
    if isinstance(loop, MultisineDrive):
        acc = PeriodicAccumulator(fs_hz, acq.record_s, loop.excited, loop.unexcited, **channels)
    else:
        acc = WelchAccumulator(fs_hz, acq.record_s, acq.overlap, acq.window,
                               band_hz=d.excitation.band_hz, **channels)
    return AcquiredFRFs(acc, (d.frf.input,), d.frf.output, k0, acq.record_s)


def stop_reason(estimates: list[FRF | PeriodicFRF | MimoFRF], acq: Acquisition) -> str | None:
    """Why the acquisition stops after these estimates (None: it goes on)."""
    n = estimates[0].n_averages
    if n >= acq.averages:
        return f"averages: {n} of {acq.averages}"
    # a single-input periodic estimate's transient periods (not the two-input tests' settling
    # periods, which their design counts)
    discarded = estimates[0].periods_discarded if type(estimates[0]) is PeriodicFRF else 0
    if discarded and n + discarded >= acq.averages + acq.max_discarded_periods:
        return (f"periods: {n} kept of {acq.averages}, {discarded} discarded as transients "
                f"(at most {acq.max_discarded_periods} more than the averages)")
    if acq.precision_db is not None and n >= acq.min_averages and all(
            within_precision(frf, acq.precision_db, acq.precision_deg) for frf in estimates):
        phase = "" if acq.precision_deg is None else f" and ±{acq.precision_deg:g}°"
        return (f"precision: every line within ±{acq.precision_db:g} dB{phase} (95 %) "
                f"after {n} averages")
    return None


class CrestMeter:
    """Crest factor of the controlled channel, per whole frame, averaged over frames."""

    def __init__(self, frame_n: int) -> None:
        self.frame_n = frame_n
        self._pending: list[NDArray] = []
        self._values: list[float] = []

    def add(self, samples: NDArray[np.float64]) -> None:
        self._pending.append(samples)
        data = np.concatenate(self._pending)
        whole = data.size // self.frame_n
        for i in range(whole):
            self._values.append(crest_factor(data[i * self.frame_n:(i + 1) * self.frame_n]))
        self._pending = [data[whole * self.frame_n:]]

    @property
    def value(self) -> float | None:
        return float(np.mean(self._values)) if self._values else None



