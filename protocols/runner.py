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
from scipy.linalg import expm

from bench import __version__
from bench.analysis.frf import FRF, Channel, WelchAccumulator, within_precision
from bench.analysis.multisine import crest_factor
from bench.analysis.periodic import PeriodicAccumulator, PeriodicFRF
from drivers.platform import HeaveProfile, PlatformError, check_envelope
from drivers.rig import RigConnection
from drivers.shaker import ShakerError
from drivers.streams import CHANNELS, Block, Gap
from protocols.control import ControlStatus
from protocols.definition import Acquisition, TestDefinition
from protocols.drives import DriveLoop, MultisineDrive, drive_for
from protocols.operator import Operator
from protocols.recording import RunRecorder

__all__ = ["RIG_LOCK", "Abort", "RunResult", "TestRunner", "estimate_summary"]

#: One run at a time on the rig.
RIG_LOCK = threading.Lock()

_DRIVE_LEAD_S = 0.5  # drive written this far ahead of the play position
_SETPOINT_LEAD_S = 0.3
_RAMP_DOWN_S = 0.1
_WASHOUT_HZ = 0.05  # heave command washout: keeps the platform centred below the band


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
    crest_factor: float | None = None  # of the controlled channel while acquiring

    def run_doc(self, subject: dict[str, Any]) -> dict[str, Any]:
        return {"id": self.run_id, "test": self.test, "subject": subject,
                "started_at": self.started_at, "outcome": self.state, "reason": self.reason,
                "software": __version__}


class _Washout:
    """Heave command → consistent (z, z', z'') through ``1/(s² + 2ζω s + ω²)`` (exactly
    discretised per sample), so low-frequency drift of the integrated command is washed out."""

    def __init__(self, fs_hz: float) -> None:
        w, zeta = 2 * np.pi * _WASHOUT_HZ, 0.7
        self.a = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
        self.dt = 1.0 / fs_hz
        big = np.zeros((3, 3))
        big[:2, :2], big[1, 2] = self.a, 1.0
        e = expm(big * self.dt)
        self.phi, self.gam = e[:2, :2], e[:2, 2]
        self.x = np.zeros(2)

    def run(self, accel: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        z, v = np.empty(accel.size), np.empty(accel.size)
        x = self.x
        for i, a in enumerate(accel):
            z[i], v[i] = x
            x = self.phi @ x + self.gam * a
        self.x = x
        a_cmd = accel + self.a[1, 0] * z + self.a[1, 1] * v
        return z, v, a_cmd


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
        self._drive = (0, [])
        self._drive_written = 0
        try:
            self._describe(rec, definition, subject)
            self._prepare(definition)
            self._excite(definition)
            result.state = "done"
        except (Abort, ShakerError, PlatformError) as exc:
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
        limits = rig.config.limits
        is_shaker = d.excitation.kind == "shaker"
        drive_peak = (min(limits.drive_v, d.limits.drive_v or limits.drive_v) if is_shaker
                      else limits.heave_accel_m_s2)
        loop = drive_for(d, fs, rng, drive_peak_limit=drive_peak,
                         drive_rms_limit=(min(limits.drive_rms_v, drive_peak
                                              / d.excitation.crest_factor) if is_shaker
                                          else drive_peak / d.excitation.crest_factor))
        frame_n = loop.frame_n
        self._ctl_freq_hz = np.round(loop.freq_hz, 6).tolist()
        self._ctl_bands_db = {"tolerance_db": d.control.tolerance_db,
                              "abort_db": d.control.abort_db}

        # a few heartbeats first: the module accepts enable only from a live host
        rig.health.feed()
        clock.advance(clock.seconds(0.3))
        if is_shaker:
            rig.shaker.enable()
        else:
            rig.platform.engage(clock)
        self._excitation_started = True
        self._excitation_on = True
        k_start = clock.k + clock.seconds(0.05)
        self._result.k_excitation_on = k_start
        drive: list[NDArray] = []
        self._drive_written = k_start
        self._fading = None
        washout = _Washout(fs) if not is_shaker else None
        self._drive = (k_start, drive)

        def write_ahead(k_from: int, k_to: int) -> None:
            if not self._excitation_on:
                return
            lead = clock.seconds(_DRIVE_LEAD_S if is_shaker else _SETPOINT_LEAD_S)
            upto = k_to + lead
            n = upto - self._drive_written
            if n <= 0:
                return
            samples = loop.take(n)
            if is_shaker:
                rig.shaker.write(self._drive_written, samples)
            else:
                z, v, a = washout.run(samples)
                p = HeaveProfile(self._drive_written, z, v, a)
                check_envelope(p, limits)
                samples = a
                rig.platform.send_setpoints(p, self._drive_written, upto)
            self._rec.write("/drive", self._drive_written, {
                "k0": self._drive_written, "kind": "volts" if is_shaker else "heave_accel",
                "values": np.round(samples, 6).tolist()})
            drive.append(samples)
            self._drive_written = upto

        clock.add_hook(write_ahead)
        self._hook = write_ahead
        acq = d.acquisition
        frf_acc = _estimator_for(d, fs, loop)
        control_ch = d.control.channel
        ctl_values: list[NDArray] = []
        ctl_k_next = k_start
        frames_done = 0
        phase = "ramping"
        self._state(phase)
        acquiring_from: int | None = None
        crest = _CrestMeter(frame_n)
        estimated = 0  # periods or averages in the last estimate event
        while True:
            rig.health.feed()
            clock.advance(clock.step_n)
            if not is_shaker:
                z, vz, az = rig.platform.heave
                self._rec.write("/platform", clock.k, {
                    "k": clock.k, "state": rig.platform.state, "heave_m": _num(z),
                    "heave_vel_m_s": _num(vz), "accel_m_s2": _num(az)})
            self._check_aborts(d)
            for item in rig.streams.poll():
                if isinstance(item, Gap):
                    raise Abort(f"data lost: {item.n} samples from k={item.k0} on "
                                f"{', '.join(item.missing)}")
                self._rec.block(item.k0, item.data)
                self._check_limits(d, item)
                ks = item.k0 + np.arange(item.n)
                sel = ks >= ctl_k_next
                if np.any(sel):
                    ctl_values.append(item.data[control_ch][sel])
                    ctl_k_next = int(ks[-1]) + 1
                if acquiring_from is not None:
                    use = ks >= acquiring_from
                    if np.any(use):
                        frf_acc.add(item.data[d.frf.input][use], item.data[d.frf.output][use])
                        crest.add(item.data[control_ch][use])
            # control frames: drive and measured control, both from k_start on
            have = sum(v.size for v in ctl_values)
            while have >= (frames_done + 1) * frame_n and \
                    sum(x.size for x in drive) >= (frames_done + 1) * frame_n:
                all_ctl = np.concatenate(ctl_values)
                all_drive = np.concatenate(drive)
                ctl_values, drive[:] = [all_ctl], [all_drive]
                lo, hi = frames_done * frame_n, (frames_done + 1) * frame_n
                status = loop.frame_done(all_drive[lo:hi], all_ctl[lo:hi])
                frames_done += 1
                self._control(status, phase)
                if status.abort and phase == "acquiring":
                    raise Abort(f"control outside its abort band: max line error "
                                f"{status.max_error_db:.1f} dB, rms {status.rms_error_db:+.1f} dB")
                if phase in ("ramping", "converging"):
                    if loop.at_full_level:
                        phase = "converging" if phase == "ramping" else phase
                    if status.converged:
                        phase = "acquiring"
                        loop.hold()
                        acquiring_from = k_start + frames_done * frame_n
                        self._state(phase, f"converged after {frames_done} control frames")
                    elif frames_done >= d.control.max_converge_frames + d.excitation.ramp_frames:
                        raise Abort(f"control did not converge in {frames_done} frames "
                                    f"(max line error {status.max_error_db:.1f} dB)")
            if acquiring_from is not None:
                self.on_event({"type": "progress", "state": phase,
                               "averages": frf_acc.n_averages, "of": acq.averages,
                               "coherence": self._coherence(frf_acc),
                               "rig_s_left": (acq.averages - frf_acc.n_averages) * acq.record_s})
                received = getattr(frf_acc, "n_periods", frf_acc.n_averages)
                if received > estimated:
                    estimated = received
                    estimate = frf_acc.result()
                    self.on_event({"type": "estimate", **estimate_summary(estimate)})
                    stop = _stop_reason(estimate, acq)
                    if stop is not None:
                        self._result.stop_reason = stop
                        break
        self._result.frf = frf_acc.result()
        self._result.crest_factor = crest.value
        self._state("ramping_down", f"acquisition complete: {self._result.stop_reason}")

    def _coherence(self, acc: WelchAccumulator) -> float | None:
        if acc.n_averages == 0:
            return None
        return float(np.median(acc.result().coherence))

    def _control(self, status: ControlStatus, phase: str) -> None:
        doc = status.to_dict()
        self._result.control.append({k: v for k, v in doc.items() if k != "error_db"})
        self._rec.write("/control", self.rig.clock.k, doc)
        self.on_event({"type": "control", "state": phase, "freq_hz": self._ctl_freq_hz,
                       **self._ctl_bands_db, **doc})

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
        if d.excitation.kind == "shaker":
            st = rig.shaker.status()
            if st is not None and st.state == "fault":
                raise Abort(f"shaker module fault: {', '.join(st.interlocks) or 'amplifier'}")
        else:
            p = rig.platform
            if p.link_lost():
                raise Abort("MAVLink link to the platform lost")
            if p.state in ("fault", "parking", "parked"):
                raise Abort(f"platform {p.state}: {p.events[-1] if p.events else ''}")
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
        hook = getattr(self, "_hook", None)
        if hook is not None:
            clock.remove_hook(hook)
        n_ramp = clock.seconds(_RAMP_DOWN_S)
        try:
            if self._def.excitation.kind == "shaker":
                # rewrite the queued future: the drive fades to zero over the ramp, then zeros
                k = clock.k
                k0, parts = self._drive
                written = np.concatenate(parts) if parts else np.zeros(0)
                queued = written[max(k - k0, 0): max(k - k0, 0) + n_ramp]
                ramp = np.zeros(n_ramp)
                ramp[: queued.size] = queued * np.linspace(1.0, 0.0, n_ramp)[: queued.size]
                tail = max(self._drive_written - k - n_ramp, 0) + 3
                rig.shaker.write(k, np.concatenate([ramp, np.zeros(tail)]))
                clock.advance(n_ramp)
                rig.shaker.disable()
            else:
                k = clock.k
                p = HeaveProfile(k, np.zeros(n_ramp + 64), np.zeros(n_ramp + 64),
                                 np.zeros(n_ramp + 64))
                rig.platform.send_setpoints(p, k, k + n_ramp + 64)
                clock.advance(n_ramp)
                if rig.platform.state in ("engaged", "engaging"):
                    rig.platform.park(clock)
        except (ShakerError, PlatformError) as exc:
            self._state("ramp_down_error", str(exc))
        self._result.k_excitation_off = clock.k
        self._excitation_started = False

    def _finish(self, rec: RunRecorder, result: RunResult, subject: dict) -> None:
        self._drain()
        doc = result.run_doc(subject)
        if result.frf is not None:
            frf_doc = result.frf.to_dict() | {
                "crest_factor": result.crest_factor, "stop_reason": result.stop_reason,
                "run": doc}
            rec.write("/frf", self.rig.clock.k, frf_doc)
            result.frf_path = self.out_dir / f"{result.run_id}.frf.json"
            result.frf_path.write_text(json.dumps(frf_doc))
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


def _estimator_for(d: TestDefinition, fs_hz: float, loop: DriveLoop
                   ) -> WelchAccumulator | PeriodicAccumulator:
    """Welch for random excitation, the periodic estimator on the multisine's lines."""
    channels = {"input": Channel(d.frf.input, CHANNELS[d.frf.input][0]),
                "output": Channel(d.frf.output, CHANNELS[d.frf.output][0])}
    acq = d.acquisition
    if isinstance(loop, MultisineDrive):
        return PeriodicAccumulator(fs_hz, acq.record_s, loop.excited, loop.unexcited,
                                   **channels)
    return WelchAccumulator(fs_hz, acq.record_s, acq.overlap, acq.window,
                            band_hz=d.excitation.band_hz, **channels)


def _stop_reason(frf: FRF | PeriodicFRF, acq: Acquisition) -> str | None:
    """Why the acquisition stops after this estimate (None: it goes on)."""
    if frf.n_averages >= acq.averages:
        return f"averages: {frf.n_averages} of {acq.averages}"
    if acq.precision_db is not None and frf.n_averages >= acq.min_averages and \
            within_precision(frf, acq.precision_db, acq.precision_deg):
        phase = "" if acq.precision_deg is None else f" and ±{acq.precision_deg:g}°"
        return (f"precision: every line within ±{acq.precision_db:g} dB{phase} (95 %) "
                f"after {frf.n_averages} averages")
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


def _num(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)
