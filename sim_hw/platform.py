"""Rig side of the MAVLink motion platform (rig-icd.md §6 and §6.1): six axes.

A state machine (off, parked, engaging, engaged, parking, fault) and a reference generator:
the reference the platform's position servos follow, sample by sample — heave
(:meth:`PlatformSim.reference`, as a §6 platform) and the other five axes
(:meth:`PlatformSim.other_reference`, zero until a host moves one of them). It never touches
a socket: incoming messages are handed to :meth:`PlatformSim.handle`, outgoing ones go through
a pymavlink ``MAVLink`` encoder given at construction. Time is the hub's sample clock;
``time_boot_ms`` follows :func:`icd.mavlink.ms_from_k`.

Stall rule (rig-icd.md §6): the watchdog counts *arrivals*. While engaged, the platform parks
when more than ``setpoint_stall_s`` passes between two received setpoints (or since it
reported engaged, if none came since), whatever rig times their ``time_boot_ms`` carry.
Setpoints that arrive while engaging are buffered. Each setpoint's arrival time (rig samples,
fractional in real time) is kept in :attr:`PlatformSim.arrivals_k` for diagnostics.

Six axes (§6.1): a SET_ATTITUDE_TARGET is kept until the position setpoint of the same
``time_boot_ms`` arrives, which then carries that attitude (the last one received if none
came with it; neutral since the engage). Each pose setpoint is checked as it arrives
(:func:`icd.platform6.pose_problem`: the per-axis envelope, the angular acceleration from the
previous setpoint's body rates, every leg's stroke and speed); a refusal names the axis or
leg, and the platform faults and parks. Between setpoints angles and rates are interpolated
linearly, the angular acceleration is the rates' slope.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from icd.frames import transition_problem
from icd.mavlink import (ATTITUDE_TYPE_MASK, CMD_CLEAR_FAULT, CMD_ENGAGE, HEAVE_FRAME,
                         HEAVE_TYPE_MASK, PLATFORM_TRANSITIONS, SETPOINT_STALL_S, PlatformState,
                         euler_from_quaternion, k_from_ms, mavlink, ms_from_k, us_from_k)
from icd.platform6 import pose_problem
from sim_hw.model.cockpit import euler_rates

__all__ = ["PlatformControllerParams", "PlatformSim", "PlatformState", "arrival_gaps_s"]


def arrival_gaps_s(arrivals_k: NDArray[np.float64], fs_hz: float) -> dict[str, float | int]:
    """Statistics of the gaps between consecutive arrivals: count, largest and p99 (ms)."""
    k = np.asarray(arrivals_k, dtype=float)
    if k.size < 2:
        return {"arrivals": int(k.size), "max_gap_ms": float("nan"), "p99_gap_ms": float("nan")}
    gaps_ms = np.diff(k) * 1000.0 / fs_hz
    return {"arrivals": int(k.size), "max_gap_ms": float(gaps_ms.max()),
            "p99_gap_ms": float(np.percentile(gaps_ms, 99))}


class PlatformControllerParams(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    parked_heave_m: float = Field(-0.20, description="heave of the parked platform, from neutral")
    engage_s: float = Field(2.0, gt=0)
    heave_limit_m: float = Field(0.15, gt=0)
    velocity_limit_m_s: float = Field(0.6, gt=0)
    accel_limit_m_s2: float = Field(7.8, gt=0)
    washout_accel_m_s2: float = Field(1.0, gt=0)
    washout_angular_accel_deg_s2: float = Field(30.0, gt=0)
    setpoint_stall_s: float = Field(SETPOINT_STALL_S, gt=0)
    host_heartbeat_timeout_s: float = Field(3.0, gt=0)
    buffer_ahead_s: float = Field(1.0, gt=0)
    telemetry_hz: float = Field(50.0, gt=0)
    heartbeat_hz: float = Field(1.0, gt=0)
    heartbeat_on_change: bool = Field(True, description=(
        "§6.1: a HEARTBEAT at once on every state change (false: a §6 platform, 1 Hz only)"))


@dataclass(frozen=True)
class _Move:
    """Raised-cosine move from ``z0`` to ``z1`` starting at sample ``k0`` over ``n`` samples,
    leaving ``z0`` at velocity ``v0`` (a Hermite term ``v0·T·t(1 − t)²`` fades it out), so the
    reference stays continuous in position and velocity where the move takes over."""

    k0: float
    n: float
    z0: float | NDArray
    z1: float | NDArray
    v0: float | NDArray = 0.0

    def at(self, k: NDArray[np.float64], fs_hz: float) -> tuple[NDArray, NDArray, NDArray]:
        """Position, velocity and acceleration at samples ``k`` (a column per axis where the
        move's ends are arrays: shape (axes, n))."""
        if np.ndim(self.z0):
            k = np.asarray(k)[None, :]
            z0, z1, v0 = (np.asarray(x, dtype=float)[:, None] for x in (self.z0, self.z1,
                                                                          self.v0))
            return _Move(self.k0, self.n, z0, z1, v0)._at(k, fs_hz)
        return self._at(k, fs_hz)

    def _at(self, k: NDArray[np.float64], fs_hz: float) -> tuple[NDArray, NDArray, NDArray]:
        t = np.clip((k - self.k0) / self.n, 0.0, 1.0)
        inside = (k >= self.k0) & (k <= self.k0 + self.n)
        dur = self.n / fs_hz
        d = self.z1 - self.z0
        z = self.z0 + d * 0.5 * (1.0 - np.cos(np.pi * t)) + self.v0 * dur * t * (1 - t) ** 2
        v = np.where(inside, d * 0.5 * np.pi / dur * np.sin(np.pi * t)
                     + self.v0 * (1 - t) * (1 - 3 * t), 0.0)
        a = np.where(inside, d * 0.5 * (np.pi / dur) ** 2 * np.cos(np.pi * t)
                     + self.v0 * (6 * t - 4) / dur, 0.0)
        return z, v, a

    def done(self, k: float) -> bool:
        return k >= self.k0 + self.n


class PlatformSim:
    """Heave platform: state machine, setpoint schedule and telemetry (see module docstring)."""

    def __init__(self, fs_hz: float, mav: mavlink.MAVLink,
                 params: PlatformControllerParams = PlatformControllerParams()) -> None:
        self.fs_hz = fs_hz
        self.p = params
        self.mav = mav
        self.state = PlatformState.PARKED  # at power-up
        self._move: _Move | None = None
        self._hold_z = params.parked_heave_m
        self._sp: list[tuple[float, float, float, float]] = []  # (k, z, vz, az), sorted
        self._engaged_k = 0.0
        self._arrival_k = 0.0  # last setpoint arrival (rig samples)
        self.arrivals_k: deque[float] = deque(maxlen=1_000_000)
        #: (k0, heave acceleration m/s² per sample) played from the host's setpoints (not
        #: from the platform's own engage and park moves), for diagnostics
        self.played: deque[tuple[int, NDArray[np.float64]]] = deque(maxlen=100_000)
        self.last_host_hb_k: int | None = None
        self.link_cut = False
        self.statustexts: list[str] = []
        self._reference_zv = (params.parked_heave_m, 0.0)  #: the last reference sample
        self._stall_n = params.setpoint_stall_s * fs_hz
        self._hb_timeout_n = params.host_heartbeat_timeout_s * fs_hz
        # one message per telemetry kind, its fields set and packed again for each report
        # (pymavlink's send packs it: the bytes of *_send without a new object each time)
        self._position = mavlink.MAVLink_local_position_ned_message(0, 0.0, 0.0, 0.0, 0.0,
                                                                     0.0, 0.0)
        self._imu = mavlink.MAVLink_highres_imu_message(
            0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0b111111)
        self._attitude = mavlink.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        # -- the five other axes (§6.1) --
        #: on once a setpoint moved any axis but heave since the engage
        self.six = False
        self._other_move: _Move | None = None
        #: (k, positions ×5, rates ×5, accelerations ×5) per position setpoint while six is on:
        #: surge and sway as sent, the rotations as Euler angles, Euler rates and their slope
        self._sp6: list[tuple[float, ...]] = []
        self._att_pending: dict[int, tuple[float, ...]] = {}  # time_boot_ms → (euler, body rates)
        self._att_last = (0.0,) * 6
        self._reference_other = (np.zeros(5), np.zeros(5))  #: the last reference sample
        #: attitude setpoints received, and position setpoints that came without the
        #: attitude of their time_boot_ms after one had (the pair out of order), for
        #: diagnostics
        self.attitudes = self.unpaired = 0

    # -- messages ----------------------------------------------------------------------------

    def _enter(self, state: PlatformState) -> None:
        """Change state as the ICD's state machine allows (anything else is a bug here)."""
        problem = transition_problem(PLATFORM_TRANSITIONS, self.state, state)
        if problem:
            raise RuntimeError(f"simulated platform: {problem}")
        changed, self.state = state != self.state, state
        if changed and self.p.heartbeat_on_change:  # §6.1: a HEARTBEAT at once
            self.heartbeat()

    def _text(self, severity: int, text: str) -> None:
        self.statustexts.append(text)
        if not self.link_cut:
            self.mav.statustext_send(severity, text.encode()[:50])

    def _ack(self, command: int, result: int) -> None:
        if not self.link_cut:
            self.mav.command_ack_send(command, result)

    def handle(self, msg: mavlink.MAVLink_message, k: int, *, estop: bool,
               arrival_k: float | None = None) -> None:
        """Act on one message from the host received at rig sample ``k``; ``arrival_k`` is
        when it arrived on the platform's clock (default ``k``; in real time the wall clock's
        sample, which may run ahead of the simulated one)."""
        if self.link_cut:
            return
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.last_host_hb_k = k
        elif kind == "COMMAND_LONG":
            self._command(msg, k, estop=estop)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            arrived = float(k if arrival_k is None else arrival_k)
            self.arrivals_k.append(arrived)
            if self.state in (PlatformState.ENGAGING, PlatformState.ENGAGED):
                self._arrival_k = arrived
            self._setpoint(msg, k)
        elif kind == "SET_ATTITUDE_TARGET":
            self._attitude_setpoint(msg, k)

    def _command(self, msg: mavlink.MAVLink_command_long_message, k: int, *, estop: bool) -> None:
        cmd = msg.command
        if cmd == CMD_ENGAGE:
            if msg.param1 >= 0.5:
                if estop:
                    self._ack(cmd, mavlink.MAV_RESULT_DENIED)
                    self._text(mavlink.MAV_SEVERITY_WARNING, "engage refused: e-stop pressed")
                elif self.state == PlatformState.PARKED:
                    self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED)
                    self._enter(PlatformState.ENGAGING)
                    self._move = _Move(k, self.p.engage_s * self.fs_hz, self._hold_z, 0.0)
                    self.six, self._sp6, self._att_pending = False, [], {}
                    self._att_last = (0.0,) * 6
                elif self.state in (PlatformState.ENGAGING, PlatformState.ENGAGED):
                    self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED)
                else:
                    self._ack(cmd, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
                    self._text(mavlink.MAV_SEVERITY_WARNING,
                               f"engage refused in state {self.state.name.lower()}")
            else:
                if self.state in (PlatformState.ENGAGING, PlatformState.ENGAGED):
                    self._park(k, PlatformState.PARKING, "park commanded")
                self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED)
        elif cmd == CMD_CLEAR_FAULT:
            if self.state == PlatformState.FAULT and (self._move is None or self._move.done(k)):
                self._enter(PlatformState.PARKED)
                self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED)
            else:
                self._ack(cmd, mavlink.MAV_RESULT_DENIED)
                self._text(mavlink.MAV_SEVERITY_WARNING, "clear fault refused: not in fault")
        else:
            self._ack(cmd, mavlink.MAV_RESULT_UNSUPPORTED)

    def _setpoint(self, msg: mavlink.MAVLink_set_position_target_local_ned_message, k: int) -> None:
        if self.state not in (PlatformState.ENGAGING, PlatformState.ENGAGED):
            return
        att = self._att_pending.pop(msg.time_boot_ms, None)
        if att is not None:
            self._att_last = att
            for ms in [ms for ms in self._att_pending if ms < msg.time_boot_ms]:
                del self._att_pending[ms]
        else:
            att = self._att_last
            if self.attitudes:  # a §6.1 host's position setpoint without its attitude
                self.unpaired += 1
        if self.six or any(att) or any((msg.x, msg.y, msg.vx, msg.vy, msg.afx, msg.afy)):
            self._pose_setpoint(msg, att, k)
            return
        z, vz, az = -msg.z, -msg.vz, -msg.afz
        bad = []
        if abs(z) > self.p.heave_limit_m:
            bad.append(f"heave {z:+.3f} m")
        if abs(vz) > self.p.velocity_limit_m_s:
            bad.append(f"velocity {vz:+.3f} m/s")
        if abs(az) > self.p.accel_limit_m_s2:
            bad.append(f"accel {az:+.2f} m/s2")
        if msg.type_mask != HEAVE_TYPE_MASK or msg.coordinate_frame != HEAVE_FRAME:
            bad.append("frame or type_mask")
        if bad:
            self._park(k, PlatformState.FAULT, "setpoint refused: " + ", ".join(bad))
            return
        k_at = float(k_from_ms(msg.time_boot_ms, self.fs_hz))
        if k_at > k + self.p.buffer_ahead_s * self.fs_hz:
            self._text(mavlink.MAV_SEVERITY_WARNING, "setpoint beyond buffer dropped")
            return
        while self._sp and self._sp[-1][0] >= k_at:  # it replaces any at or after its time
            self._sp.pop()
        self._sp.append((k_at, z, vz, az))

    def _attitude_setpoint(self, msg: mavlink.MAVLink_set_attitude_target_message,
                           k: int) -> None:
        if self.state not in (PlatformState.ENGAGING, PlatformState.ENGAGED):
            return
        if msg.type_mask != ATTITUDE_TYPE_MASK:
            self._park(k, PlatformState.FAULT, "attitude setpoint refused: type_mask "
                       f"0x{msg.type_mask:02X}, expected 0x{ATTITUDE_TYPE_MASK:02X}")
            return
        self.attitudes += 1
        roll, pitch, yaw = euler_from_quaternion(msg.q)
        self._att_pending[msg.time_boot_ms] = (roll, pitch, yaw, msg.body_roll_rate,
                                               msg.body_pitch_rate, msg.body_yaw_rate)

    def _pose_setpoint(self, msg: mavlink.MAVLink_set_position_target_local_ned_message,
                       att: tuple[float, ...], k: int) -> None:
        """A setpoint of the six axes (module docstring): checked, then buffered."""
        if msg.type_mask != HEAVE_TYPE_MASK or msg.coordinate_frame != HEAVE_FRAME:
            self._park(k, PlatformState.FAULT, "setpoint refused: frame or type_mask")
            return
        pose = np.array([msg.x, msg.y, -msg.z, *att[:3]])
        rates = np.array([msg.vx, msg.vy, -msg.vz, *att[3:]])
        accel = np.array([msg.afx, msg.afy, -msg.afz, 0.0, 0.0, 0.0])
        k_at = float(k_from_ms(msg.time_boot_ms, self.fs_hz))
        if k_at > k + self.p.buffer_ahead_s * self.fs_hz:
            self._text(mavlink.MAV_SEVERITY_WARNING, "setpoint beyond buffer dropped")
            return
        if not self.six:  # the heave setpoints buffered so far: the other axes at neutral
            self.six = True
            self._sp6 = [(sp[0], *(0.0,) * 15) for sp in self._sp]
        while self._sp and self._sp[-1][0] >= k_at:  # it replaces any at or after its time
            self._sp.pop()
        while self._sp6 and self._sp6[-1][0] >= k_at:
            self._sp6.pop()
        d_euler = euler_rates(pose[None, 3:], rates[None, 3:])[0]
        # the setpoint before it (neutral at rest after the engage): the angular acceleration
        # is the change of rates between the two
        k_prev, prev_pose, prev_rates = k_at - self.fs_hz, np.zeros(6), np.zeros(6)
        if self._sp6:
            last = self._sp6[-1]
            k_prev = last[0]
            prev_pose = np.array([last[1], last[2], self._sp[-1][1], *last[3:6]])
            prev_rates = np.array([last[6], last[7], self._sp[-1][2], *last[8:11]])
        # as STATUSTEXT's 50 characters allow: what and the value, not the time
        problem = pose_problem([k_prev / self.fs_hz, k_at / self.fs_hz], [prev_pose, pose],
                               [prev_rates, np.r_[rates[:3], d_euler]], [np.zeros(6), accel],
                               timed=False)
        if problem:
            self._park(k, PlatformState.FAULT, "refused: " + problem)
            return
        slope = (d_euler - prev_rates[3:]) * self.fs_hz / (k_at - k_prev)
        self._sp.append((k_at, pose[2], rates[2], accel[2]))
        self._sp6.append((k_at, pose[0], pose[1], *pose[3:], rates[0], rates[1], *d_euler,
                          accel[0], accel[1], *slope))

    # -- events from the rig -----------------------------------------------------------------

    def _park(self, k: int, state: PlatformState, reason: str) -> None:
        """Move to the parked heave from where the reference is (not from the measured heave,
        which lags it: a step in the servo's reference would jolt the seat)."""
        z0, v0 = self._reference_zv
        dist = abs(self.p.parked_heave_m - z0)
        dur_s = max(math.pi * math.sqrt(dist / (2.0 * self.p.washout_accel_m_s2)), 0.05)
        p0, w0 = self._reference_other
        self._other_move = None
        if p0.any() or w0.any():  # the other axes return to neutral over the same move
            limit = np.array([self.p.washout_accel_m_s2] * 2
                             + [math.radians(self.p.washout_angular_accel_deg_s2)] * 3)
            dur_s = max(dur_s, float(np.max(math.pi * np.sqrt(np.abs(p0) / (2.0 * limit)))))
            self._other_move = _Move(k, dur_s * self.fs_hz, p0, np.zeros(5), w0)
        self._move = _Move(k, dur_s * self.fs_hz, z0, self.p.parked_heave_m, v0)
        self._sp, self._sp6, self._att_pending = [], [], {}
        self._enter(state)
        sev = mavlink.MAV_SEVERITY_CRITICAL if state == PlatformState.FAULT else (
            mavlink.MAV_SEVERITY_NOTICE)
        self._text(sev, reason)

    def estop(self, k: int) -> None:
        if self.state in (PlatformState.ENGAGING, PlatformState.ENGAGED):
            self._park(k, PlatformState.PARKING, "e-stop: parking")

    def fault(self, k: int, reason: str) -> None:
        self._park(k, PlatformState.FAULT, reason)

    def next_event(self, k: int) -> int | None:
        """First sample ≥ k where a time-driven transition happens (engaged, stall, parked)."""
        events: list[float] = []
        if self._move is not None and not self._move.done(k):
            events.append(self._move.k0 + self._move.n)
        if self.state == PlatformState.ENGAGED:
            events.append(max(self._engaged_k, self._arrival_k) + self._stall_n)
            if self.last_host_hb_k is not None:
                events.append(self.last_host_hb_k + self._hb_timeout_n)
        return max(k, int(math.ceil(min(events)))) if events else None

    def check(self, k: int) -> None:
        """Time-driven transitions at sample ``k``."""
        if self.state == PlatformState.ENGAGING and self._move is not None and self._move.done(k):
            self._enter(PlatformState.ENGAGED)
            self._engaged_k = float(k)
            self._hold_z = 0.0
            self._move = self._other_move = None
        elif self.state == PlatformState.PARKING and self._move is not None and self._move.done(k):
            self._enter(PlatformState.PARKED)
            self._hold_z = self.p.parked_heave_m
            self._move = self._other_move = None
        elif self.state == PlatformState.ENGAGED:
            last = max(self._engaged_k, self._arrival_k)
            if k > last + self._stall_n:
                gap_ms = (k - last) * 1000.0 / self.fs_hz
                self._park(k, PlatformState.PARKING,
                           f"setpoint stall: none for {gap_ms:.0f} ms, parking")
            elif self.last_host_hb_k is not None and k - self.last_host_hb_k >= self._hb_timeout_n:
                self._park(k, PlatformState.PARKING, "host heartbeat lost: parking")

    def reference(self, k0: int, n: int) -> NDArray[np.float64]:
        """Heave reference (z, z', z'') for samples ``k0 … k0+n−1``, shape (3, n)."""
        ref = self._reference(k0, n)
        if n:
            self._reference_zv = (float(ref[0, -1]), float(ref[1, -1]))
        return ref

    def _reference(self, k0: int, n: int) -> NDArray[np.float64]:
        k = k0 + np.arange(n, dtype=float)
        if self._move is not None:
            return np.vstack(self._move.at(k, self.fs_hz))
        if self.state == PlatformState.ENGAGED and self._sp:
            old = 0  # keep one second of history for interpolation
            while old + 1 < len(self._sp) and self._sp[old + 1][0] < k0 - self.fs_hz:
                old += 1
            del self._sp[:old]
            # the setpoints that bracket the span are all interpolation looks at
            lo = max(bisect_right(self._sp, (k0, math.inf)) - 1, 0)
            hi = bisect_left(self._sp, (k0 + n - 1,)) + 1
            table = np.array(self._sp[lo:hi]).T
            ref = np.vstack([np.interp(k, table[0], row) for row in table[1:]])
            before = k < self._sp[0][0]
            ref[0, before], ref[1:, before] = self._hold_z, 0.0
            after = k > self._sp[-1][0]
            ref[1:, after] = 0.0
            self.played.append((k0, ref[2]))
            return ref
        return np.vstack([np.full(n, self._hold_z), np.zeros(n), np.zeros(n)])

    def other_reference(self, k0: int, n: int) -> NDArray[np.float64] | None:
        """The five other axes' reference (position, rate, acceleration of surge, sway, roll,
        pitch, yaw; Euler angles and rates) for samples ``k0 … k0+n−1``, shape (3, 5, n), or
        None where they all rest at neutral (a heave-only motion)."""
        ref = self._other_reference(k0, n)
        if ref is None:
            self._reference_other = (np.zeros(5), np.zeros(5))
        elif n:
            self._reference_other = (ref[0, :, -1].copy(), ref[1, :, -1].copy())
        return ref

    def _other_reference(self, k0: int, n: int) -> NDArray[np.float64] | None:
        k = k0 + np.arange(n, dtype=float)
        if self._other_move is not None:
            if self._other_move.done(k0):
                return None
            return np.stack(self._other_move.at(k, self.fs_hz))
        if self._move is not None or not (self.state == PlatformState.ENGAGED and self.six
                                          and self._sp6):
            return None
        sp = self._sp6
        old = 0
        while old + 1 < len(sp) and sp[old + 1][0] < k0 - self.fs_hz:
            old += 1
        del sp[:old]
        lo = max(bisect_right(sp, (k0, math.inf)) - 1, 0)
        hi = bisect_left(sp, (k0 + n - 1,)) + 1
        table = np.array(sp[lo:hi]).T
        ref = np.stack([np.interp(k, table[0], row) for row in table[1:]]).reshape(3, 5, n)
        ref[1:, :, k < sp[0][0]] = 0.0
        ref[0, :, k < sp[0][0]] = 0.0
        ref[1:, :, k > sp[-1][0]] = 0.0
        return ref

    # -- telemetry ---------------------------------------------------------------------------

    def heartbeat(self) -> None:
        if self.link_cut:
            return
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.state == PlatformState.ENGAGED:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_CRITICAL if self.state == PlatformState.FAULT else (
            mavlink.MAV_STATE_ACTIVE if self.state == PlatformState.ENGAGED else
            mavlink.MAV_STATE_STANDBY)
        self.mav.heartbeat_send(mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID, base,
                                int(self.state), status)

    def telemetry(self, k: int, heave_m: float, vel_m_s: float, accel_m_s2: float,
                  six: tuple[NDArray, NDArray, NDArray, NDArray] | None = None) -> None:
        """LOCAL_POSITION_NED, ATTITUDE and HIGHRES_IMU of rig sample ``k``: heave, its rate
        and acceleration (up), and with ``six`` the measured pose (6,), translational rates
        (3,, base frame, heave up), body rates (3,) and the MRP's acceleration in platform
        axes, gravity excluded (3,); without it the other axes are at neutral."""
        if self.link_cut:
            return
        ms = ms_from_k(k, self.fs_hz)
        position, attitude, imu = self._position, self._attitude, self._imu
        position.time_boot_ms = attitude.time_boot_ms = ms
        imu.time_usec = us_from_k(k, self.fs_hz)
        if six is None:
            position.z, position.vz = -heave_m, -vel_m_s
            imu.zacc = -accel_m_s2
        else:
            pose, vel, body, acc = (np.asarray(x, dtype=float).tolist() for x in six)
            position.x, position.y, position.z = pose[0], pose[1], -pose[2]
            position.vx, position.vy, position.vz = vel[0], vel[1], -vel[2]
            attitude.roll, attitude.pitch, attitude.yaw = pose[3:]
            attitude.rollspeed, attitude.pitchspeed, attitude.yawspeed = body
            imu.xacc, imu.yacc, imu.zacc = acc
            imu.xgyro, imu.ygyro, imu.zgyro = body
        self.mav.send(position)
        self.mav.send(attitude)
        self.mav.send(imu)
        if six is not None:  # back to neutral for a heave-only report
            position.x = position.y = position.vx = position.vy = 0.0
            attitude.roll = attitude.pitch = attitude.yaw = 0.0
            attitude.rollspeed = attitude.pitchspeed = attitude.yawspeed = 0.0
            imu.xacc = imu.yacc = imu.xgyro = imu.ygyro = imu.zgyro = 0.0
