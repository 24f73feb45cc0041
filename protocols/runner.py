"""Executes one test as a plan over the drivers: checks, steps, tare, ramp, control, acquisition.

States: ``preparing`` → ``ramping`` (control at −12 dB rising) → ``converging`` → ``acquiring``
→ ``ramping_down`` → ``done``; or ``aborted`` with a reason, or ``failed`` when a precondition
or a command fails before any excitation. Every abort — operator, e-stop, lost node, gap in the
data, control outside its abort band, a limit, a shaker or platform fault, lost MAVLink link —
ramps the excitation down (it is off within 300 ms of rig time of the cause: abort checks run
every 0.1 s step and the ramp lasts 0.1 s), closes the recording so it stays readable, and
records the reason.

What is played and how it is corrected is the drive loop's business (random or multisine,
``protocols/drives.py``); the estimator follows it (Welch or periodic). Acquisition stops at
``averages`` or, with ``precision_db``, as soon as every line's 95 % bounds are that tight.

The runner only knows the drivers and the run's clock; whether the rig is simulated is the
clock's business (and the operator's, who may be the simulated one).
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from bench import __version__
from bench.analysis.frf import FRF, Channel, WelchAccumulator, within_precision
from bench.analysis.mimo import MimoFRF, TwoInputPeriodicAccumulator
from bench.analysis.multisine import crest_factor
from bench.analysis.periodic import PeriodicAccumulator, PeriodicFRF
from drivers.can_layer import RigLinkLost
from drivers.platform import PlatformError
from drivers.rig import RigConnection
from drivers.shaker import ShakerError
from drivers.streams import CHANNELS, Block, Gap
from protocols.actuators import Actuator, actuator_for, drive_peak_limits
from protocols.control import ControlStatus
from protocols.definition import Acquisition, TestDefinition
from protocols.drives import DriveLoop, MultisineDrive, drive_for
from protocols.operator import Operator
from protocols.recording import RunRecorder

__all__ = ["RIG_LOCK", "Abort", "RunResult", "TestRunner", "estimate_summary"]

#: One run at a time on the rig.
RIG_LOCK = threading.Lock()

_RAMP_DOWN_S = 0.1


class Abort(Exception):
    """Stops a run; the message is the reason recorded."""


@dataclass
class RunResult:
    run_id: str
    test: str
    state: str  # done / aborted / failed
    reason: str = ""
    frf: FRF | None = None
    control: list[dict] = field(default_factory=list)
    recording: Path | None = None
    frf_path: Path | None = None
    started_at: str = ""
    k_abort: int | None = None
    k_excitation_on: int | None = None
    k_excitation_off: int | None = None
    stop_reason: str = ""
    crest_factor: float | None = None  # of the (first) controlled channel while acquiring
    crest_factors: dict[str, float | None] = field(default_factory=dict)  # per channel
    frfs: dict[str, Any] = field(default_factory=dict)  # FRF name → estimate, the first first
    frf_paths: dict[str, Path] = field(default_factory=dict)

    def run_doc(self, subject: dict[str, Any]) -> dict[str, Any]:
        return {"id": self.run_id, "test": self.test, "subject": subject,
                "started_at": self.started_at, "outcome": self.state, "reason": self.reason,
                "software": __version__}


class TestRunner:
    """Runs one :class:`TestDefinition` on a :class:`RigConnection`."""

    __test__ = False

    def __init__(self, rig: RigConnection, operator: Operator, out_dir: str | Path, *,
                 seed: int = 0, on_event: Callable[[dict], None] | None = None,
                 abort_event: threading.Event | None = None) -> None:
        self.rig = rig
        self.operator = operator
        self.out_dir = Path(out_dir)
        self.seed = seed
        self.on_event = on_event or (lambda e: None)
        self.abort_event = abort_event or threading.Event()
        self.fs = rig.config.fs_hz

    # -- public ------------------------------------------------------------------------------

    def run(self, definition: TestDefinition, subject: dict[str, Any], run_id: str,
            extra_checks: Callable[[], str | None] | None = None,
            trail: Callable[[], list[dict[str, Any]]] | None = None) -> RunResult:
        """Run one test; ``trail()`` (who started, confirmed, stopped it) is written into the
        recording's metadata when it closes."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        result = RunResult(run_id, definition.name, "failed",
                           started_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        problem = definition.problem_at(self.fs)
        if problem is not None:  # refused before anything moves
            result.reason = problem
            return result
        if not RIG_LOCK.acquire(blocking=False):
            result.reason = "rig busy: another run holds it"
            return result
        rec = RunRecorder(self.out_dir / f"{run_id}.mcap", self.fs)
        result.recording = rec.path
        self._rec, self._def, self._result = rec, definition, result
        self._trail = trail
        self._extra_checks = extra_checks
        self._excitation_on = False
        self._excitation_started = False
        self._actuators: list[Actuator] = []
        self._drive_written = 0
        try:
            self._describe(rec, definition, subject)
            self._prepare(definition)
            self._excite(definition)
            result.state = "done"
        except (Abort, ShakerError, PlatformError, RigLinkLost) as exc:
            result.state = "aborted" if self._excitation_started else "failed"
            result.reason = str(exc)
            result.k_abort = self.rig.clock.k
        finally:
            try:
                self._stop_excitation()
            finally:
                self._finish(rec, result, subject)
                RIG_LOCK.release()
        return result

    # -- pieces ------------------------------------------------------------------------------

    def _state(self, state: str, detail: str = "") -> None:
        k = self.rig.clock.k
        self._rec.write("/state", k, {"k": k, "state": state, "detail": detail})
        self.on_event({"type": "state", "state": state, "detail": detail, "k": k})

    def _describe(self, rec: RunRecorder, d: TestDefinition, subject: dict) -> None:
        rec.metadata("run", {"id": self._result.run_id, "test": d.name,
                             "software": __version__, "started_at": self._result.started_at})
        rec.metadata("subject", {k: str(v) for k, v in subject.items()})
        rec.metadata("protocol", {"title": d.test.title, "definition": d.model_dump_json()})
        rec.metadata("calibration", json.loads(self.rig.config.calibration.model_dump_json()))
        rec.attach(f"{d.name}.toml", "application/toml", d.model_dump_json().encode())
        rec.attach("rig.json", "application/json", self.rig.config.model_dump_json().encode())

    def _check_preconditions(self, d: TestDefinition) -> str | None:
        s = self.rig.layer.safety
        if s is None:
            return "no SAFETY frame received"
        p = d.preconditions
        wanted = {"estop released": (p.estop_released, not s.estop),
                  "lever_locked": (p.lever_locked, s.lever_locked),
                  "shaker_attached": (p.shaker_attached, s.shaker_attached),
                  "grip_contact": (p.grip_contact, s.grip_contact)}
        for name, (want, have) in wanted.items():
            if want is not None and bool(want) != bool(have):
                return f"precondition failed: {name} should be {bool(want)}, SAFETY says {have}"
        return None

    def _perform(self, step: str, setup) -> None:
        if not self.operator.perform(step, setup):
            raise Abort(f"operator declined step: {step}")
        k = self.rig.clock.k
        self._rec.write("/operator", k, {"k": k, "step": step,
                                         "confirmed_by": self.operator.name})

    def _prepare(self, d: TestDefinition) -> None:
        self._state("preparing", d.test.title)
        clock = self.rig.clock
        uses_grip = d.setup.hand_on_grip or "grip" in d.frf.output
        if uses_grip:  # tare with the hand off the grip, then the rest of the set-up
            hands_off = d.setup.model_copy(update={"hand_on_grip": False})
            self._perform("Hands off the grip for the load-cell tare", hands_off)
            clock.wait_until(lambda: self.rig.layer.safety is not None
                             and not self.rig.layer.safety.grip_contact, 1.0)
            self._tare(2.0)
        for step in d.steps:
            self._perform(step.text, d.setup)
        ok = clock.wait_until(lambda: self._check_preconditions(d) is None, 2.0)
        if not ok:
            raise Abort(self._check_preconditions(d) or "precondition failed")
        self._drain()

    def _tare(self, seconds: float) -> None:
        raws = []
        end = self.rig.clock.k + self.rig.clock.seconds(seconds)
        while self.rig.clock.k < end:
            self.rig.health.feed()
            self.rig.clock.advance(self.rig.clock.step_n)
            for item in self.rig.streams.poll():
                if isinstance(item, Block) and item.grip_raw is not None:
                    raws.append(item.grip_raw)
                    self._rec.block(item.k0, item.data)
        if not raws:
            raise Abort("no grip load-cell data for the tare")
        self.rig.streams.set_grip_tare(np.hstack(raws).mean(axis=1))
        self._state("tared", "grip load cell tared on 2 s, hand off")

    def _drain(self) -> None:
        for item in self.rig.streams.poll():
            if isinstance(item, Block):
                self._rec.block(item.k0, item.data)

    # -- excitation --------------------------------------------------------------------------

    def _excite(self, d: TestDefinition) -> None:
        rig, clock, fs = self.rig, self.rig.clock, self.fs
        rng = np.random.default_rng(self.seed)
        acq = d.acquisition
        combined = d.second is not None
        parts: list[_Excited] = []
        for i, (exc, ctl, _, _) in enumerate(d.parts):
            peak, rms = drive_peak_limits(d, exc, rig)
            signs = ((1.0, 1.0) if i == 0 else (1.0, -1.0)) if combined else (1.0,)
            loop = drive_for(exc, ctl, acq.record_s, fs, rng, drive_peak_limit=peak,
                             drive_rms_limit=rms, signs=signs,
                             block_periods=d.second.block_periods if combined else 0,
                             settle_periods=d.second.settle_periods if combined else 1)
            parts.append(_Excited(actuator_for(exc, rig), loop, ctl.channel))
        frame_n = parts[0].loop.frame_n
        if any(p.loop.frame_n != frame_n for p in parts):
            raise Abort("the excitations' control frames differ")  # definitions prevent it
        self._ctl_meta = [{"freq_hz": np.round(p.loop.freq_hz, 6).tolist(),
                           "tolerance_db": ctl.tolerance_db, "abort_db": ctl.abort_db}
                          for p, (_, ctl, _, _) in zip(parts, d.parts)]

        # a few heartbeats first: the module accepts enable only from a live host
        rig.health.feed()
        clock.advance(clock.seconds(0.3))
        self._excitation_started = True
        # the platform first: engaging takes rig time, and an enabled shaker must be fed at once
        for part in sorted(parts, key=lambda p: p.actuator.kind == "shaker"):
            part.actuator.start()
            self._actuators.append(part.actuator)
        self._excitation_on = True
        k_start = clock.k + clock.seconds(0.05)
        self._result.k_excitation_on = k_start
        self._drive_written = k_start

        def write_ahead(k_from: int, k_to: int) -> None:
            if not self._excitation_on:
                return
            upto = k_to + clock.seconds(max(p.actuator.lead_s for p in parts))
            n = upto - self._drive_written
            if n <= 0:
                return
            for part in parts:
                played = part.actuator.play(self._drive_written, part.loop.take(n), upto)
                self._rec.write("/drive", self._drive_written, {
                    "k0": self._drive_written, "kind": part.actuator.drive_kind,
                    "values": np.round(played, 6).tolist()})
                part.drive.append(played)
            self._drive_written = upto

        phase = "ramping"
        self._state(phase)
        for part in parts:
            clock.add_hook(part.actuator.before_grant)
        try:
            with clock.pipelined():  # the rig simulates the next step while this one is handled
                self._excitation_loop(d, parts, phase, k_start, frame_n, write_ahead)
        finally:
            for part in parts:
                clock.remove_hook(part.actuator.before_grant)

    def _excitation_loop(self, d: TestDefinition, parts: list[_Excited], phase: str,
                         k_start: int, frame_n: int,
                         write_ahead: Callable[[int, int], None]) -> None:
        """Step by step until the acquisition stops. The drive is written ahead after each
        step's data are handled (not as a clock hook, which a pipelined clock runs before),
        so what is played at every sample is what a step-by-step clock would play."""
        rig, clock, fs, acq = self.rig, self.rig.clock, self.fs, d.acquisition
        acquisition: _Acquisition | None = None
        ctl_k_next = k_start
        frames_done = 0
        estimated = 0  # periods or averages in the last estimate event
        while True:
            rig.health.feed()
            write_ahead(clock.k, clock.k + clock.step_n)
            clock.advance(clock.step_n)
            for part in parts:
                part.actuator.record(self._rec, clock.k)
            self._check_aborts(d)
            blocks = []
            for item in rig.streams.poll(until_clock_k=clock.k):
                if isinstance(item, Gap):
                    raise Abort(f"data lost: {item.n} samples from k={item.k0} on "
                                f"{', '.join(item.missing)}")
                self._rec.block(item.k0, item.data)
                self._check_limits(d, item)
                blocks.append(item)
                ks = item.k0 + np.arange(item.n)
                sel = ks >= ctl_k_next
                if np.any(sel):
                    for part in parts:
                        part.control.append(item.data[part.control_channel][sel])
                    ctl_k_next = int(ks[-1]) + 1
            # control frames: drive and measured control of every part, from k_start on
            while all(p.has_frame(frames_done, frame_n) for p in parts):
                statuses = [p.frame(frames_done, frame_n) for p in parts]
                frames_done += 1
                for i, status in enumerate(statuses):
                    self._control(status, phase, i)
                bad = next((st for st in statuses if st.abort), None)
                if bad is not None and phase == "acquiring":
                    raise Abort(f"control outside its abort band: max line error "
                                f"{bad.max_error_db:.1f} dB, rms {bad.rms_error_db:+.1f} dB")
                if phase in ("ramping", "converging"):
                    if all(p.loop.at_full_level for p in parts):
                        phase = "converging" if phase == "ramping" else phase
                    if all(st.converged for st in statuses):
                        phase = "acquiring"
                        for part in parts:
                            part.loop.hold()
                        acquisition = _acquisition_for(d, fs, parts, k_start, frames_done,
                                                       frame_n)
                        self._state(phase, f"converged after {frames_done} control frames")
                    elif frames_done >= max(c.max_converge_frames for _, c, _, _ in d.parts) \
                            + d.excitation.ramp_frames:
                        worst = max(st.max_error_db for st in statuses)
                        raise Abort(f"control did not converge in {frames_done} frames "
                                    f"(max line error {worst:.1f} dB)")
            # after the frames: the block that completes the converged frame holds the first
            # acquired samples, so acquisition starts exactly at its frame boundary
            if acquisition is not None:
                for item in blocks:
                    use = item.k0 + np.arange(item.n) >= acquisition.k0
                    acquisition.feed(item.data, use)
                    for part in parts:
                        part.crest.add(item.data[part.control_channel][use])
                self.on_event({"type": "progress", "state": phase,
                               "averages": acquisition.n_averages, "of": acq.averages,
                               "coherence": acquisition.median_coherence(),
                               "rig_s_left": (acq.averages - acquisition.n_averages)
                               * acquisition.averages_s})
                if acquisition.n_received > estimated and acquisition.n_averages > 0:
                    estimated = acquisition.n_received
                    estimates = acquisition.result()
                    self.on_event({"type": "estimate", **estimate_summary(estimates[0])})
                    stop = _stop_reason(estimates, acq)
                    if stop is not None:
                        self._result.stop_reason = stop
                        break
        estimates = acquisition.result()
        self._result.frf = estimates[0]
        self._result.frfs = {name: frf for (_, _, _, name), frf in zip(d.parts, estimates)}
        self._result.crest_factors = {p.control_channel: p.crest.value for p in parts}
        self._result.crest_factor = parts[0].crest.value
        self._state("ramping_down", f"acquisition complete: {self._result.stop_reason}")

    def _control(self, status: ControlStatus, phase: str, part: int) -> None:
        doc = status.to_dict() | ({"part": part} if len(self._ctl_meta) > 1 else {})
        self._result.control.append({k: v for k, v in doc.items() if k != "error_db"})
        self._rec.write("/control", self.rig.clock.k, doc)
        self.on_event({"type": "control", "state": phase, **self._ctl_meta[part], **doc})

    def _check_aborts(self, d: TestDefinition) -> None:
        rig = self.rig
        if self.abort_event.is_set():
            raise Abort("operator abort")
        s = rig.layer.safety
        if s is not None and s.estop:
            raise Abort("e-stop pressed")
        for name, h in rig.layer.nodes().items():
            if h.state in ("lost", "missing"):
                raise Abort(f"node lost: {name}")
            if h.state == "fault":
                raise Abort(f"node fault: {name} ({h.error})")
        for actuator in self._actuators:
            reason = actuator.fault()
            if reason:
                raise Abort(reason)
        if self._extra_checks is not None:
            reason = self._extra_checks()
            if reason:
                raise Abort(reason)

    def _check_limits(self, d: TestDefinition, block: Block) -> None:
        lim = self.rig.config.limits
        theta_max = np.radians(min(lim.lever_angle_deg, d.limits.lever_angle_deg))
        checks = [("theta_cd", theta_max, "rad")]
        force = min(lim.stinger_force_n, d.limits.stinger_force_n or lim.stinger_force_n)
        checks.append(("stinger_force", force, "N"))
        if d.limits.seat_accel_m_s2:
            checks.append(("seat_accel", d.limits.seat_accel_m_s2, "m/s²"))
        for name, limit, unit in checks:
            v = block.data.get(name)
            if v is not None and v.size and np.max(np.abs(v)) > limit:
                i = int(np.argmax(np.abs(v)))
                raise Abort(f"limit exceeded: {name} = {v[i]:+.4g} {unit} at k={block.k0 + i} "
                            f"(limit ±{limit:.4g})")

    def _stop_excitation(self) -> None:
        """Ramp the excitation to zero now and switch it off (safe to call twice)."""
        if not self._excitation_started:
            return
        rig, clock = self.rig, self.rig.clock
        self._excitation_on = False
        n_ramp = clock.seconds(_RAMP_DOWN_S)
        try:  # every actuator fades out over the same ramp, then switches off
            k = clock.k
            for actuator in self._actuators:
                actuator.begin_stop(k, n_ramp, self._drive_written)
            clock.advance(n_ramp)
            self._result.k_excitation_off = clock.k
            for actuator in self._actuators:
                actuator.end_stop()
        except (ShakerError, PlatformError, RigLinkLost) as exc:
            self._state("ramp_down_error", str(exc))
        if self._result.k_excitation_off is None:
            self._result.k_excitation_off = clock.k
        self._excitation_started = False

    def _finish(self, rec: RunRecorder, result: RunResult, subject: dict) -> None:
        self._drain()
        doc = result.run_doc(subject)
        several = len(result.frfs) > 1
        for i, (name, frf) in enumerate(result.frfs.items()):
            frf_doc = frf.to_dict() | {
                "name": name, "crest_factor": result.crest_factor,
                "crest_factors": result.crest_factors, "stop_reason": result.stop_reason,
                "run": doc}
            rec.write("/frf", self.rig.clock.k, frf_doc)
            path = self.out_dir / (f"{result.run_id}.{name}.frf.json" if several
                                   else f"{result.run_id}.frf.json")
            path.write_text(json.dumps(frf_doc))
            result.frf_paths[name] = path
            if i == 0:
                result.frf_path = path
        rec.metadata("outcome", {"state": result.state, "reason": result.reason})
        if self._trail is not None:
            rec.metadata("audit", {"trail": json.dumps(self._trail())})
        self._state(result.state, result.reason)
        rec.close()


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


class _Excited:
    """One actuator of a run with its drive loop, and the drive and control it has played
    and measured from the excitation's start (cut into control frames)."""

    def __init__(self, actuator: Actuator, loop: DriveLoop, control_channel: str) -> None:
        self.actuator, self.loop, self.control_channel = actuator, loop, control_channel
        self.drive: list[NDArray[np.float64]] = []
        self.control: list[NDArray[np.float64]] = []
        self.crest = _CrestMeter(loop.frame_n)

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


class _Acquisition:
    """The run's FRF estimator from the first acquired sample ``k0`` on: Welch for random
    excitation, periodic for a multisine, two-input periodic for the combined test."""

    def __init__(self, acc: WelchAccumulator | PeriodicAccumulator
                 | TwoInputPeriodicAccumulator, inputs: tuple[str, ...], output: str,
                 k0: int, averages_s: float) -> None:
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

    def median_coherence(self) -> float | None:
        """Median coherence of the first FRF (estimated again only when an average is added)."""
        n = self.acc.n_averages
        if n == 0:
            return None
        if self._coherence[0] != n:
            self._coherence = (n, float(np.median(self.result()[0].coherence)))
        return self._coherence[1]


def _acquisition_for(d: TestDefinition, fs_hz: float, parts: list[_Excited], k_start: int,
                     first_frame: int, frame_n: int) -> _Acquisition:
    acq = d.acquisition
    k0 = k_start + first_frame * frame_n
    loop = parts[0].loop
    if d.second is not None:
        acc = TwoInputPeriodicAccumulator(
            fs_hz, acq.record_s, loop.excited, block_periods=d.second.block_periods,
            settle_periods=d.second.settle_periods, first_period=first_frame,
            inputs=(_channel(d.frf.input), _channel(d.second.frf.input)),
            output=_channel(d.frf.output))
        return _Acquisition(acc, (d.frf.input, d.second.frf.input), d.frf.output, k0,
                            2 * d.second.block_periods * acq.record_s)
    channels = {"input": _channel(d.frf.input), "output": _channel(d.frf.output)}
    if isinstance(loop, MultisineDrive):
        acc = PeriodicAccumulator(fs_hz, acq.record_s, loop.excited, loop.unexcited, **channels)
    else:
        acc = WelchAccumulator(fs_hz, acq.record_s, acq.overlap, acq.window,
                               band_hz=d.excitation.band_hz, **channels)
    return _Acquisition(acc, (d.frf.input,), d.frf.output, k0, acq.record_s)


def _stop_reason(estimates: list[FRF | PeriodicFRF | MimoFRF], acq: Acquisition) -> str | None:
    """Why the acquisition stops after these estimates (None: it goes on)."""
    n = estimates[0].n_averages
    if n >= acq.averages:
        return f"averages: {n} of {acq.averages}"
    if acq.precision_db is not None and n >= acq.min_averages and all(
            within_precision(frf, acq.precision_db, acq.precision_deg) for frf in estimates):
        phase = "" if acq.precision_deg is None else f" and ±{acq.precision_deg:g}°"
        return (f"precision: every line within ±{acq.precision_db:g} dB{phase} (95 %) "
                f"after {n} averages")
    return None


class _CrestMeter:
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



