"""The simulated rig: physics, CAN nodes, shaker module and platform on one sample clock.

:class:`SimRig` is transport-agnostic. Host frames go in through :meth:`SimRig.handle_frames`,
MAVLink messages through :meth:`SimRig.handle_mavlink`; :meth:`SimRig.advance` simulates the
next samples and returns every CAN frame the rig's nodes put on the bus in that span, in
sample order (MAVLink goes out through the platform's encoder). The runner
(:mod:`sim_hw.pacing`) moves frames between this object and a real python-can bus or a
socketcand server, paced by the wall clock or by SIM_GRANT.

Frame schedule in rig time (rig-icd.md §3): data triplets (encoder, stinger load cell, seat
accelerometer) for ``k0 = 0, 3, 6, …`` go out once sample ``k0+2`` is taken; FT6_A, FT6_B and
SHK_MON every sample; CLOCK, SAFETY and STATUS at 10 Hz (SAFETY also on every change);
SHK_BUF at 20 Hz; platform telemetry at 50 Hz and its HEARTBEAT at 1 Hz.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import can
import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

import icd
from icd.calibration import Calibration
from icd.defaults import FS_HZ
from icd.frame_ring import (CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_FRAME_DTYPE, CAN_RTR_FLAG,
                            concat_frames, frames_array, messages_from_frames)
from analysis.pilot_model import PilotTask
from icd.platform6 import LEVER_PIVOT_M, SEAT_REFERENCE_M
from sim_hw.model.cockpit import CockpitMotion, antialias_model, servo_model
from sim_hw.model.linear import INPUTS, OUTPUTS, PhysicalSetup, build_model
from sim_hw.model.params import RigPhysics
from sim_hw.model.plant import DiscretePlant
from sim_hw.platform import PlatformControllerParams, PlatformSim
from sim_hw.shaker_module import ShakerModule, ShakerModuleParams

__all__ = ["FaultRequest", "NullMavlink", "RigFaults", "SimRig", "SimRigConfig", "power_up_setup"]

_OUT = {name: i for i, name in enumerate(OUTPUTS)}
_IN = {name: i for i, name in enumerate(INPUTS)}
_MAX_CHUNK = 512
#: samples between steps of the within-run drift (5 s at the ICD's rate: each step rebuilds
#: the discrete plant, tens of ms, and the walk's time constant is minutes)
_DRIFT_STEP_N = 2560
#: the neuromuscular gains that vary from test to test and drift within a run
_VARYING = ("k_a_n_per_m", "b_a_ns_per_m", "k_p_n_per_m", "k_v_ns_per_m")
#: the data frames a sample can carry, in the order they go out
_DATA_SLOTS = np.array([icd.ENC_DATA, icd.FORCE_DATA, icd.ACC_DATA, icd.FT6_A, icd.FT6_B,
                        icd.SHK_MON])
_IMU_SLOTS = np.array([icd.IMU_ACC, icd.IMU_GYR])
#: below this, the other axes' servo and the IMU's filter count as at rest (their states snap
#: to zero: a heave-only motion then costs nothing of either)
_AT_REST = 1e-12
_DATA_ORDER = 1  # single frames of a lower order go before a sample's data frames


class SimRigConfig(BaseModel):
    """Everything that makes one simulated rig."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    fs_hz: int = Field(FS_HZ, ge=64, le=4096)
    physics: RigPhysics = RigPhysics()
    calibration: Calibration = Calibration()
    shaker_module: ShakerModuleParams = ShakerModuleParams()
    platform: PlatformControllerParams = PlatformControllerParams()
    grip_tare_counts: tuple[int, int, int, int, int, int] = (120, -85, 310, 14, -42, 23)
    imu: bool = Field(True, description="the seat IMU, node 8 (false: a rig without one)")
    seed: int = 0


class _OtherAxes(NamedTuple):
    """The platform's five other axes over a chunk of samples (:meth:`SimRig._other_axes`)."""

    pose: NDArray  #: (n, 6): surge, sway, heave (its reference), roll, pitch, yaw
    rates: NDArray  #: (n, 3): the translations' rates, base frame, heave up
    body_rates: NDArray  #: (n, 3)
    mrp_accel: NDArray  #: (n, 3): the MRP's acceleration, platform axes, gravity excluded
    #: (3, n): the pivot's extra specific force along the lever's +θ, the pitch acceleration,
    #: the seat's extra vertical specific force (the plant's inputs beyond heave)
    plant_inputs: NDArray
    imu: NDArray  #: (5, n): the seat IMU's x, y specific force and its rates, anti-aliased


class NullMavlink:
    """A MAVLink encoder that sends nothing: a rig stepped without a platform link."""

    def __getattr__(self, name: str):
        return lambda *args, **kwargs: None


class FaultRequest(BaseModel):
    """One fault to inject (``on``) or clear."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["node_silent", "node_fault", "garbage", "amplifier", "platform",
                  "mavlink_cut", "estop"]
    on: bool = True
    node: str = ""
    error: int = Field(int(icd.NodeError.INTERNAL), ge=1, le=3)
    rate_per_s: float = Field(50.0, gt=0, le=5000)


@dataclass
class RigFaults:
    """Injected faults (all off by default)."""

    silent: set[str] = field(default_factory=set)
    node_errors: dict[str, int] = field(default_factory=dict)
    garbage_per_s: float = 0.0


def power_up_setup() -> PhysicalSetup:
    """How the rig stands when it is switched on: as CD needs it (lever free, stinger
    attached, no hand on the grip)."""
    return PhysicalSetup.for_test("cd")


def _to_counts(x: NDArray[np.float64]) -> NDArray[np.int64]:
    """``x`` (in counts) rounded to the nearest integer and saturated to int16."""
    r = np.rint(x)
    return np.minimum(np.maximum(r, icd.INT16_MIN, out=r), icd.INT16_MAX, out=r).astype(np.int64)


def _ticks(k0: int, n: int, rate_hz: float, fs_hz: float) -> list[int]:
    """Samples ``k`` in ``[k0, k0+n)`` at which a ``rate_hz`` periodic event falls due: where
    ``floor(k·rate/fs)`` steps up (``rate_hz ≤ fs_hz``). One event per step of the count, found
    from its estimate and corrected with that same expression, so float rounding never moves
    an event."""
    def count(k: int) -> int:
        return math.floor(k * rate_hz / fs_hz)

    out = []
    for m in range(count(k0 - 1) + 1, count(k0 + n - 1) + 1):
        k = math.ceil(m * fs_hz / rate_hz)
        while count(k - 1) >= m:
            k -= 1
        while count(k) < m:
            k += 1
        out.append(k)
    return out


class SimRig:
    """Simulated rig state on the sample clock (see the module docstring)."""

    def __init__(self, config: SimRigConfig, platform_mav=None,
                 setup: PhysicalSetup | None = None):
        self.config = config
        self.fs_hz = float(config.fs_hz)
        self.cal = config.calibration
        self.lock = threading.RLock()
        self.rng = np.random.default_rng(config.seed)
        self.k = 0
        self.setup = setup or power_up_setup()
        self.estop = False
        self.faults = RigFaults()
        self.shaker = ShakerModule(self.fs_hz, config.shaker_module)
        self.platform = PlatformSim(self.fs_hz, platform_mav or NullMavlink(), config.platform)
        self.task = config.physics.task
        self.pilot = self._test_pilot = config.physics.pilot_for(self.task)
        self._drift = np.zeros(len(_VARYING))
        self._drift_k = 0
        self.drift_log: list[tuple[int, object]] = []  #: (sample, pilot) since the hand-on
        self.plant = DiscretePlant(self._model(), self.fs_hz)
        self.plant.x[self.plant.model.states.index("heave")] = config.platform.parked_heave_m
        self.counters = {"malformed": 0, "unknown": 0, "host_frames": 0}
        self._pending_triplets = np.zeros((0, 3), dtype=np.int64)  # raw enc, force, acc
        self._pending_k0 = 0
        self._out: list[tuple[int, int, int, bytes]] = []  # single frames (k, order, id, data)
        # data frames in sample order, per chunk: (frames, the sample each is sent at)
        self._out_rows: list[tuple[NDArray, NDArray[np.int64]]] = []
        self._safety_changed = False
        realism = config.physics.realism
        self._remnant_gain = realism.remnant_torque_nm * math.sqrt(
            self.fs_hz / (2.0 * realism.remnant_corner_hz)
        )
        self._remnant_filter = None  # built when a hand is first on the grip
        c = self.cal.grip_c
        self._grip_c_inv = np.linalg.inv(c)
        self._grip_tare_counts = np.asarray(config.grip_tare_counts, dtype=float)
        lev = config.physics.lever
        le = config.physics.grip_arm_m
        th0 = lev.theta0_rad
        # wrench of a vertical hand force at the grip end per unit pivot torque
        per_nm = np.zeros(6)
        per_nm[0] = math.cos(th0) / le
        per_nm[2] = math.sin(th0) / le
        per_nm[4] = (lev.length_m - self.cal.grip_distance_m) * per_nm[0]
        self._wrench_per_nm = per_nm
        self._noise_sigma = np.array([realism.angle_noise_rad, realism.force_noise_n,
                                      realism.accel_noise_m_s2, *[realism.grip_noise_counts] * 6,
                                      realism.current_noise_a])
        self._per_count = np.array([self.cal.angle_rad_per_count, self.cal.force_n_per_count,
                                    self.cal.accel_m_s2_per_count, *[1.0] * 6,
                                    self.cal.current_a_per_count])
        self._noisy_rows = np.flatnonzero(self._noise_sigma > 0)
        self.last_outputs = np.zeros(len(OUTPUTS))
        # the platform's other five axes (their servos) and the seat IMU's anti-alias filter
        # on its x, y force and three rates; both stepped only while something moves
        plat = config.physics.platform
        self._other_servo = DiscretePlant(servo_model(plat.bandwidth_hz, plat.zeta, 5),
                                          self.fs_hz)
        self._imu_filter = DiscretePlant(
            antialias_model(config.physics.daq_antialias_hz, 5), self.fs_hz)
        self._imu_rng = np.random.default_rng([config.seed, icd.NODE_IDS["seat_imu"]])
        self._imu_sigma = np.array([realism.accel_noise_m_s2] * 3 + [realism.gyro_noise_rad_s] * 3)
        self._imu_per_count = np.array([self.cal.imu_accel_m_s2_per_count] * 3
                                       + [self.cal.imu_rate_rad_s_per_count] * 3)
        self._slots = (np.concatenate([_DATA_SLOTS, _IMU_SLOTS]) if config.imu
                       else _DATA_SLOTS)
        self._chunk_six: _OtherAxes | None = None  # the chunk's other axes, if any move

    # -- configuration -----------------------------------------------------------------------

    def _model(self):
        return build_model(self.config.physics, self.setup, self.pilot)

    def set_setup(self, *, hand_on_grip: bool | None = None, lever_locked: bool | None = None,
                  shaker_attached: bool | None = None, task: str | None = None) -> None:
        """Change the physical set-up; the state carries over, the SAFETY frame follows.
        ``task``: the instruction the pilot was just given (position, relax, force); the
        pilot's neuromuscular state follows it from the moment the hand is on the grip."""
        with self.lock:
            new = PhysicalSetup(
                self.setup.hand_on_grip if hand_on_grip is None else hand_on_grip,
                self.setup.lever_locked if lever_locked is None else lever_locked,
                self.setup.shaker_attached if shaker_attached is None else shaker_attached,
            )
            new_task = PilotTask(task) if task is not None else self.task
            if new == self.setup and new_task == self.task:
                return
            redraw = new.hand_on_grip and (not self.setup.hand_on_grip or new_task != self.task)
            self.task = new_task
            if redraw:
                self._draw_pilot()
            self.setup = new
            self.plant = self.plant.reconfigured(self._model())
            self._safety_changed = True

    def _draw_pilot(self) -> None:
        """The session's pilot for the current task, with a fresh per-test draw on top; the
        within-run drift starts again from it."""
        sigma = self.config.physics.realism.variability
        base = self.config.physics.pilot_for(self.task)
        if sigma > 0:
            factors = dict(zip(_VARYING, np.exp(sigma * self.rng.standard_normal(len(_VARYING)))))
            self.pilot = base.scaled(factors)
        else:
            self.pilot = base
        self._test_pilot = self.pilot
        self._drift = np.zeros(len(_VARYING))
        self._drift_k = self.k + _DRIFT_STEP_N
        self.drift_log = [(self.k, self.pilot)]

    def _drift_step(self) -> None:
        """One step of the within-run walk of the log gains (Ornstein–Uhlenbeck): the plant
        takes the new pilot, its states carried over."""
        realism = self.config.physics.realism
        a = math.exp(-_DRIFT_STEP_N / self.fs_hz / realism.drift_time_s)
        self._drift = a * self._drift + realism.drift * math.sqrt(1 - a * a) \
            * self.rng.standard_normal(len(_VARYING))
        self.pilot = self._test_pilot.scaled(dict(zip(_VARYING, np.exp(self._drift))))
        self.drift_log.append((self.k, self.pilot))
        self.plant = self.plant.reconfigured(self._model())
        self._drift_k = self.k + _DRIFT_STEP_N

    @property
    def _drifting(self) -> bool:
        return self.config.physics.realism.drift > 0 and self.setup.hand_on_grip

    def set_estop(self, pressed: bool) -> None:
        with self.lock:
            if pressed != self.estop:
                self.estop = pressed
                self._safety_changed = True
                if pressed:
                    self.platform.estop(self.k)

    def inject(self, fault: FaultRequest) -> None:
        """Inject or clear a fault (the control endpoint and tests use this)."""
        with self.lock:
            kind = fault.kind
            if kind in ("node_silent", "node_fault") and fault.node not in icd.NODE_IDS:
                raise ValueError(f"unknown node {fault.node!r}; one of {sorted(icd.NODE_IDS)}")
            if kind == "node_silent":
                (self.faults.silent.add if fault.on else self.faults.silent.discard)(fault.node)
            elif kind == "node_fault":
                if fault.on:
                    self.faults.node_errors[fault.node] = fault.error
                else:
                    self.faults.node_errors.pop(fault.node, None)
            elif kind == "garbage":
                self.faults.garbage_per_s = fault.rate_per_s if fault.on else 0.0
            elif kind == "amplifier":
                if fault.on:
                    self.shaker.amplifier_failed()
                else:
                    self.shaker.amplifier_fault = False
            elif kind == "platform":
                if fault.on:
                    self.platform.fault(self.k, "platform drive fault")
            elif kind == "mavlink_cut":
                self.platform.link_cut = fault.on
            elif kind == "estop":
                self.set_estop(fault.on)

    # -- host input --------------------------------------------------------------------------

    def handle_frames(self, frames: NDArray) -> tuple[int, int | None]:
        """Act on host frames (a :data:`~icd.frame_ring.CAN_FRAME_DTYPE` array) in order, up to
        and including the first SIM_GRANT: (frames used, its ``k_until``, or None if there
        was none). Runs of drive frames go to the shaker module as arrays."""
        ids = frames["can_id"].tolist()
        lens = frames["len"].tolist()
        with self.lock:
            i = 0
            while i < len(ids):
                j = i
                while j < len(ids) and ids[j] == icd.SHK_DRIVE and lens[j] == 8:
                    j += 1
                if j > i:  # frames i … j−1: drive triplets
                    rec = np.frombuffer(frames["data"][i:j].tobytes(), dtype=icd.TRIPLET_DTYPE)
                    self.shaker.write_drive_rows(icd.unwrap_k16_array(rec["k"], self.k),
                                                 rec["v"])
                    self.counters["host_frames"] += j - i
                    i = j
                    continue
                k_until = self._handle(ids[i], lens[i], frames["data"][i].tobytes())
                i += 1
                if k_until is not None:
                    return i, k_until
            return i, None

    def _handle(self, can_id: int, length: int, data: bytes) -> int | None:
        """Act on one host frame (``can_id`` with the SocketCAN flag bits); return ``k_until``
        if it is a SIM_GRANT."""
        if can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG):
            self.counters["malformed"] += 1
            return None
        if can_id not in icd.HOST_IDS:
            if can_id not in icd.RIG_IDS:
                self.counters["unknown"] += 1
            return None
        if length != 8:
            self.counters["malformed"] += 1
            return None
        self.counters["host_frames"] += 1
        if can_id == icd.HOST_HB:
            self.shaker.on_heartbeat(self.k)
        elif can_id == icd.SHK_CMD:
            cmd = icd.ShakerCmd.decode(data)
            result, state = self.shaker.command(
                cmd.cmd, self.k, estop=self.estop, attached=self.setup.shaker_attached
            )
            if "shaker_module" not in self.faults.silent:
                self._emit(self.k, 0, icd.SHK_ACK,
                           icd.ShakerAck(cmd.cmd, cmd.seq, result, state).encode())
        elif can_id == icd.SHK_DRIVE:
            k16, *raw = icd.decode_triplet(data)
            self.shaker.write_drive(icd.unwrap_k16(k16, self.k), tuple(raw))
        else:
            return icd.decode_grant(data)
        return None

    def handle_mavlink(self, msgs: list, arrival_k: float | None = None) -> None:
        """Act on MAVLink messages read now, in order (a datagram's); ``arrival_k``: when they
        arrived (see :meth:`~sim_hw.platform.PlatformSim.handle`)."""
        with self.lock:
            for msg in msgs:
                self.platform.handle(msg, self.k, estop=self.estop, arrival_k=arrival_k)

    # -- output ------------------------------------------------------------------------------

    def _emit(self, k: int, order: int, arbitration_id: int, data: bytes) -> None:
        self._out.append((k, order, arbitration_id, data))

    @property
    def has_frames(self) -> bool:
        return bool(self._out or self._out_rows)

    def take_frame_array(self) -> tuple[NDArray, NDArray[np.int64]]:
        """Frames produced since the last call, in sample order, as one
        :data:`~icd.frame_ring.CAN_FRAME_DTYPE` array, and the sample each was sent at.

        At one sample the order is fixed: an ACK, the data frames (ENC, FORCE, ACC when a
        triplet completes, then FT6_A, FT6_B, SHK_MON), then CLOCK, SAFETY, STATUS, SHK_BUF
        and injected garbage; frames of one kind keep the order they were produced in."""
        single, rows = self._out, self._out_rows
        self._out, self._out_rows = [], []
        if rows:
            frames = concat_frames([r[0] for r in rows])
            ks = rows[0][1] if len(rows) == 1 else np.concatenate([r[1] for r in rows])
        else:
            frames, ks = np.zeros(0, dtype=CAN_FRAME_DTYPE), np.zeros(0, dtype=np.int64)
        if not single:
            return frames, ks
        single.sort(key=lambda f: (f[0], f[1]))  # stable: production order within a kind
        at = np.array([f[0] for f in single], dtype=np.int64)
        # an ACK (order 0) goes before the data frames of its sample, the rest after them
        before = np.array([f[1] < _DATA_ORDER for f in single])
        pos = np.where(before, np.searchsorted(ks, at, side="left"),
                       np.searchsorted(ks, at, side="right"))
        extra = frames_array(np.array([f[2] for f in single]),
                             np.frombuffer(b"".join(f[3].ljust(8, b"\0") for f in single),
                                           dtype=np.uint8).reshape(len(single), 8),
                             np.array([len(f[3]) for f in single]))
        # merged: single i lands at pos[i] + i (pos never decreases)
        total = len(frames) + len(single)
        is_single = np.zeros(total, dtype=bool)
        is_single[pos + np.arange(len(single))] = True
        out, out_ks = np.empty(total, dtype=CAN_FRAME_DTYPE), np.empty(total, dtype=np.int64)
        out[is_single], out_ks[is_single] = extra, at
        out[~is_single], out_ks[~is_single] = frames, ks
        return out, out_ks

    def take_frames(self) -> list[can.Message]:
        """Frames produced since the last call, in sample order, as python-can messages."""
        frames, ks = self.take_frame_array()
        return messages_from_frames(frames, ks / self.fs_hz)

    def clock_frame(self) -> can.Message:
        """The CLOCK frame with ``k_now`` = the next sample (sent after each grant)."""
        data = icd.Clock(self.k, int(self.fs_hz), icd.HubState.RUNNING).encode()
        return can.Message(timestamp=self.k / self.fs_hz, arbitration_id=icd.CLOCK, data=data,
                           is_extended_id=False)

    def clock_frame_array(self) -> NDArray:
        """:meth:`clock_frame` as a one-record frame array."""
        data = icd.Clock(self.k, int(self.fs_hz), icd.HubState.RUNNING).encode()
        return frames_array(np.array([icd.CLOCK]),
                            np.frombuffer(data, dtype=np.uint8).reshape(1, 8))

    # -- simulation --------------------------------------------------------------------------

    def advance(self, n: int) -> None:
        """Simulate samples ``k … k+n−1``; frames pile up for :meth:`take_frames`."""
        with self.lock:
            end = self.k + n
            while self.k < end:
                self.shaker.check(self.k, estop=self.estop)
                self.platform.check(self.k)
                if self._drifting and self.k >= self._drift_k:
                    self._drift_step()
                stop = min(end, self.k + _MAX_CHUNK,
                           self._drift_k if self._drifting else end)
                for ev in (self.shaker.next_event(self.k), self.platform.next_event(self.k)):
                    if ev is not None and self.k < ev < stop:
                        stop = ev
                self._run_chunk(stop - self.k)

    def _run_chunk(self, n: int) -> None:
        k0 = self.k
        saved = (self.plant.x.copy(), self.plant.u_prev)
        volts = self.shaker.play(n)
        u = self._inputs(k0, n, volts)
        ext = self._friction()
        y = self.plant.step(u, ext)
        force = y[_OUT["stinger_force_n"]]
        over = np.flatnonzero(np.abs(force) > self.config.shaker_module.force_limit_n)
        if over.size and self.setup.shaker_attached:
            # re-run up to and including the sample that tripped; the ramp starts after it
            j = int(over[0]) + 1
            self.plant.x, self.plant.u_prev = saved
            y = self.plant.step(u[:, :j], ext)
            self.shaker.k_play = k0 + j
            self.shaker.last_output_v = float(volts[j - 1])
            self.shaker.trip(icd.Interlock.FORCE_LIMIT)
            volts, n = volts[:j], j
        self.last_outputs = y[:, -1].copy()
        self._measure(k0, n, y, volts)
        self.k = k0 + n

    def _inputs(self, k0: int, n: int, volts: NDArray) -> NDArray:
        u = np.zeros((len(INPUTS), n))
        u[_IN["drive_v"]] = volts
        heave_ref = self.platform.reference(k0, n)
        u[_IN["heave_ref_m"]: _IN["heave_acc_ref_m_s2"] + 1] = heave_ref
        self._chunk_six = self._other_axes(k0, n, heave_ref)
        if self._chunk_six is not None:
            extra = self._chunk_six.plant_inputs
            u[_IN["pivot_perp_extra_m_s2"]] = extra[0]
            u[_IN["pitch_accel_rad_s2"]] = extra[1]
            u[_IN["seat_up_extra_m_s2"]] = extra[2]
        if self._remnant_gain > 0 and self.setup.hand_on_grip:
            noise = self.rng.standard_normal(n)
            u[_IN["remnant_nm"]] = self._remnant_gain * self._remnant(noise)
        return u

    def _other_axes(self, k0: int, n: int, heave_ref: NDArray) -> _OtherAxes | None:
        """The five other axes over the chunk (science.md §9), None while they rest at
        neutral. Heave enters the cockpit's kinematics as its reference (the servo's lag on
        it only matters in products with the other axes' motion, second order)."""
        ref = self.platform.other_reference(k0, n)
        servo, imu = self._other_servo, self._imu_filter
        resting = not (np.any(servo.x) or np.any(imu.x))
        if ref is None and resting:
            servo.u_prev = imu.u_prev = None
            return None
        if ref is None:
            ref = np.zeros((3, 5, n))
        out = servo.step(ref.reshape(15, n))
        pos, vel, acc = out[:5], out[5:10], out[10:]
        six = [np.insert(x, 2, h, axis=0).T for x, h in zip((pos, vel, acc), heave_ref)]
        motion = CockpitMotion(*six)
        seat = motion.specific_force(SEAT_REFERENCE_M)
        pivot = motion.specific_force(LEVER_PIVOT_M)
        th0 = self.config.physics.lever.theta0_rad
        a_heave = heave_ref[2]
        extra = np.stack([math.cos(th0) * (-pivot[:, 2] - a_heave) - math.sin(th0) * pivot[:, 0],
                          motion.alpha[:, 1], -seat[:, 2] - a_heave])
        raw = np.vstack([seat[:, :2].T, motion.omega.T])
        filtered = imu.step(raw)
        for plant in (servo, imu):
            if np.all(np.abs(plant.x) < _AT_REST) and not ref.any():
                plant.x[:] = 0.0
        return _OtherAxes(six[0], six[1][:, :3], motion.omega,
                          motion.acceleration(np.zeros(3)), extra, filtered)

    def _remnant(self, noise: NDArray) -> NDArray:
        """``noise`` through the remnant's low-pass, its state carried between calls."""
        if self._remnant_filter is None:
            from scipy import signal  # ≈ 1 s to import: only once a hand holds the grip

            sos = signal.butter(2, self.config.physics.realism.remnant_corner_hz, fs=self.fs_hz,
                                output="sos")
            self._remnant_filter = (signal.sosfilt, sos, np.zeros((sos.shape[0], 2)))
        sosfilt, sos, zi = self._remnant_filter
        out, zi = sosfilt(sos, noise, zi=zi)
        self._remnant_filter = (sosfilt, sos, zi)
        return out

    def _friction(self):
        fc = self.config.physics.realism.coulomb_friction_nm
        if fc <= 0 or self.setup.lever_locked:
            return None
        return lambda rate: -fc * math.tanh(rate / 0.005)

    def _measure(self, k0: int, n: int, y: NDArray, volts: NDArray) -> None:
        """Quantise the sensors to ICD counts and queue every frame due in the span."""
        cal = self.cal
        ks = np.arange(k0, k0 + n, dtype=np.int64)
        # rows: encoder angle, stinger force, seat acceleration, the grip's six raw channels,
        # coil current — the order the noise of each is drawn in
        wrench = np.outer(self._wrench_per_nm, y[_OUT["grip_torque_nm"]])
        measured = np.empty((10, n))
        measured[0] = cal.theta0_rad + y[_OUT["theta_rad"]]
        measured[1] = y[_OUT["stinger_force_n"]]
        measured[2] = y[_OUT["seat_accel_m_s2"]]
        measured[3:9] = self._grip_c_inv @ wrench + self._grip_tare_counts[:, None]
        measured[9] = y[_OUT["coil_current_a"]]
        noisy = self._noisy_rows
        if noisy.size == len(measured):
            noise = self.rng.standard_normal(measured.size).reshape(measured.shape)
            measured = measured + self._noise_sigma[:, None] * noise
        elif noisy.size:
            noise = np.zeros_like(measured)
            noise[noisy] = self.rng.standard_normal((noisy.size, n))
            measured = measured + self._noise_sigma[:, None] * noise
        counts = _to_counts(measured / self._per_count[:, None])
        grip, current = counts[3:9], counts[9]
        drive_mon = _to_counts(volts / cal.drive_v_per_count)

        silent = self.faults.silent
        # a row of six frame slots per sample (see _DATA_SLOTS); ENC, FORCE and ACC frames
        # for the group k, k+1, k+2 sit in the row of its last sample
        slots = self._slots
        rec = np.zeros((n, len(slots)), dtype=icd.TRIPLET_DTYPE)
        sent = np.zeros((n, len(slots)), dtype=bool)
        # triplets: complete every k0 ≡ 0 (mod 3) group, carrying partial groups over
        trip = np.concatenate((self._pending_triplets, counts[:3].T))
        start = self._pending_k0
        n_full = trip.shape[0] // 3
        if n_full:
            k_first = start + 3 * np.arange(n_full, dtype=np.int64)
            last = k_first + 2 - k0
            rec["k"][last, :3] = (k_first & 0xFFFF)[:, None]
            rec["v"][last, :3] = trip[: 3 * n_full].reshape(n_full, 3, 3).transpose(0, 2, 1)
            for ch, node in enumerate(("encoder", "stinger_load_cell", "seat_accelerometer")):
                sent[last, ch] = node not in silent
        self._pending_triplets = trip[3 * n_full:]
        self._pending_k0 = start + 3 * n_full
        rec["k"][:, 3:] = (ks & 0xFFFF)[:, None]
        rec["v"][:, 3] = grip[:3].T
        rec["v"][:, 4] = grip[3:].T
        rec["v"][:, 5, 0] = drive_mon
        rec["v"][:, 5, 1] = current
        sent[:, 3:5] = "grip_load_cell" not in silent
        sent[:, 5] = "shaker_module" not in silent
        if self.config.imu:
            rec["k"][:, 6:] = (ks & 0xFFFF)[:, None]
            imu = self._imu_counts(n, y)
            rec["v"][:, 6] = imu[:3].T
            rec["v"][:, 7] = imu[3:].T
            sent[:, 6:] = "seat_imu" not in silent
        at = np.flatnonzero(sent)  # row by row: the frames in sample order
        frames = np.zeros(at.size, dtype=CAN_FRAME_DTYPE)
        frames["can_id"] = slots[at % len(slots)]
        frames["len"] = 8
        frames["data"] = rec.reshape(-1)[at].view(np.uint8).reshape(-1, 8)
        self._out_rows.append((frames, ks[at // len(slots)]))
        self._periodic(k0, n, y)

    def _imu_counts(self, n: int, y: NDArray) -> NDArray[np.int64]:
        """The seat IMU's six raw channels over the chunk (rig-icd.md §4): specific force
        along x, y, z (z: the seat's vertical, as the accelerometer's, FRD down) and the
        body rates, noise from the IMU's own generator."""
        values = np.zeros((6, n))
        values[2] = -y[_OUT["seat_accel_m_s2"]]
        if self._chunk_six is not None:  # (a force trip may have cut the chunk short)
            filtered = self._chunk_six.imu[:, :n]
            values[:2], values[3:] = filtered[:2], filtered[2:]
        if self._imu_sigma.any():
            values += self._imu_sigma[:, None] * self._imu_rng.standard_normal((6, n))
        return _to_counts(values / self._imu_per_count[:, None])

    def _periodic(self, k0: int, n: int, y: NDArray) -> None:
        fs, silent = self.fs_hz, self.faults.silent
        for k in _ticks(k0, n, 10.0, fs):
            if "hub" not in silent:
                self._emit(k, 5, icd.CLOCK,
                           icd.Clock(k, int(fs), icd.HubState.RUNNING).encode())
            if "safety" not in silent:
                self._emit(k, 6, icd.SAFETY, self._safety(k).encode())
            for node, nid in icd.NODE_IDS.items():
                if node in silent or (node == "seat_imu" and not self.config.imu):
                    continue
                err = self.faults.node_errors.get(node, icd.NodeError.NONE)
                state = icd.NodeState.FAULT if err else icd.NodeState.OK
                self._emit(k, 7, icd.STATUS_BASE + nid, icd.Status(state, err, k).encode())
            self._garbage(k)
        if self._safety_changed and "safety" not in silent:
            self._emit(k0, 6, icd.SAFETY, self._safety(k0).encode())
        self._safety_changed = False
        if "shaker_module" not in silent:
            for k in _ticks(k0, n, 20.0, fs):
                buf = icd.ShakerBuffer(self.shaker.k_end, self.shaker.underruns,
                                       int(self.shaker.state), int(self.shaker.interlocks))
                self._emit(k, 8, icd.SHK_BUF, buf.encode())
        heave, vel = y[_OUT["heave_m"]], y[_OUT["heave_vel_m_s"]]
        accel = y[_OUT["seat_accel_m_s2"]]
        six = self._chunk_six
        for k in _ticks(k0, n, self.config.platform.telemetry_hz, fs):
            i = k - k0
            measured = None
            if six is not None:
                pose, rates = six.pose[i].copy(), six.rates[i].copy()
                pose[2], rates[2] = heave[i], vel[i]
                measured = (pose, rates, six.body_rates[i], six.mrp_accel[i])
            self.platform.telemetry(k, float(heave[i]), float(vel[i]), float(accel[i]),
                                    measured)
        for _ in _ticks(k0, n, self.config.platform.heartbeat_hz, fs):
            self.platform.heartbeat()

    def _safety(self, k: int) -> icd.Safety:
        s = self.setup
        return icd.Safety(self.estop, s.lever_locked, s.shaker_attached, s.hand_on_grip, k)

    def _garbage(self, k: int) -> None:
        rate = self.faults.garbage_per_s
        if rate <= 0:
            return
        for _ in range(self.rng.poisson(rate / 10.0)):
            if self.rng.random() < 0.5:
                aid = int(self.rng.choice([0x123, 0x3FF, 0x555, 0x6AB]))
                self._emit(k, 9, aid, bytes(self.rng.integers(0, 256, 8, dtype=np.uint8)))
            else:  # a known identifier with the wrong length
                aid = int(self.rng.choice([icd.ENC_DATA, icd.FT6_A, icd.CLOCK, icd.SHK_BUF]))
                length = int(self.rng.integers(0, 8))
                self._emit(k, 9, aid, bytes(self.rng.integers(0, 256, length, dtype=np.uint8)))

