"""Host side of the MAVLink motion platform (rig-icd.md §6), heave axis.

The platform's state (from its HEARTBEAT), telemetry, command ACKs and STATUSTEXT events are
kept from what it sends; every reception is stamped with the rig time of the CAN layer, so link
loss is measured in rig time. On a real-time rig a reader thread takes messages as they come.
In virtual time there is no reader thread: after each clock step the run's own thread takes
every datagram waiting off the link (:meth:`PlatformDriver.receive`) and parses them while the
rig simulates the next step (:meth:`PlatformDriver.handle_received`), stamped with the step's
end, so what the host knows of the platform at a given rig sample never depends on thread
timing. Commands wait for their COMMAND_ACK through the run's clock, because in virtual time
the platform only reads its messages when time is granted.

Heave-acceleration profiles become setpoints ``(z, z', z'')`` by exact integration of the
piecewise-linear acceleration, checked against the service's envelope before anything is sent.

Setpoints go out through a :class:`SetpointStream`. The platform's watchdog counts *arrivals*
(rig-icd.md §6), so on a real-time rig a sender thread of its own spreads them evenly in wall
time, each leaving ``send_ahead_s`` before the rig time it applies at, from the engage command
until the platform is parked; protocol code only queues them, ahead, on its clock steps. In
virtual time a message arrives at the next grant, so queued setpoints are sent right before it.
"""

from __future__ import annotations

import threading
import time
from bisect import bisect_left
from dataclasses import dataclass
from typing import Callable

from icd import mavlink as mav_icd  # selects MAVLink 2 before pymavlink.mavutil loads
from icd.frames import transition_problem  # noqa: E402
from icd.platform6 import leg_lengths, pose_problem  # noqa: E402

import numpy as np  # noqa: E402
from numpy.typing import ArrayLike, NDArray  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from drivers.can_layer import CanLayer  # noqa: E402
from drivers.clock import RigClock  # noqa: E402
from drivers.config import SafetyLimits, SetpointStreamConfig  # noqa: E402

__all__ = ["HeaveProfile", "PlatformDriver", "PlatformError", "PoseProfile", "SetpointStream",
           "check_envelope", "check_pose_profile", "heave_profile", "open_host_link"]

ML = mavutil.mavlink
RESULTS = {ML.MAV_RESULT_ACCEPTED: "accepted", ML.MAV_RESULT_DENIED: "denied",
           ML.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected",
           ML.MAV_RESULT_UNSUPPORTED: "unsupported", ML.MAV_RESULT_FAILED: "failed"}
#: telemetry of which the driver keeps the latest value only: earlier packets of a datagram
#: are skipped unparsed
_LATEST_ONLY = frozenset({ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED, ML.MAVLINK_MSG_ID_HIGHRES_IMU,
                          ML.MAVLINK_MSG_ID_ATTITUDE})


class PlatformError(RuntimeError):
    """The platform refused, faulted, timed out, or a profile left the envelope."""


@dataclass(frozen=True)
class HeaveProfile:
    """Heave setpoints for samples ``k0 …``: position, velocity, acceleration (up)."""

    k0: int
    z_m: NDArray[np.float64]
    v_m_s: NDArray[np.float64]
    a_m_s2: NDArray[np.float64]


def heave_profile(accel_m_s2: ArrayLike, fs_hz: float, k0: int, limits: SafetyLimits, *,
                  z0_m: float = 0.0, v0_m_s: float = 0.0) -> HeaveProfile:
    """Integrate a heave acceleration (one value per sample) into a checked profile.

    The acceleration is taken as linear between samples, so velocity and position follow
    exactly (trapezoid, and Simpson-consistent position). Raises :class:`PlatformError` naming
    the first sample outside the service's envelope.
    """
    a = np.asarray(accel_m_s2, dtype=float)
    if a.ndim != 1 or not np.all(np.isfinite(a)):
        raise PlatformError("heave acceleration must be a 1-D array of finite values")
    dt = 1.0 / fs_hz
    dv = 0.5 * (a[1:] + a[:-1]) * dt
    v = v0_m_s + np.concatenate([[0.0], np.cumsum(dv)])
    dz = v[:-1] * dt + (2.0 * a[:-1] + a[1:]) * dt**2 / 6.0
    z = z0_m + np.concatenate([[0.0], np.cumsum(dz)])
    profile = HeaveProfile(k0, z, v, a)
    check_envelope(profile, limits)
    return profile


def check_envelope(profile: HeaveProfile, limits: SafetyLimits) -> None:
    """Raise :class:`PlatformError` naming the first sample outside the service's envelope."""
    for name, arr, lim, unit in (("heave", profile.z_m, limits.heave_m, "m"),
                                 ("velocity", profile.v_m_s, limits.heave_vel_m_s, "m/s"),
                                 ("acceleration", profile.a_m_s2, limits.heave_accel_m_s2,
                                  "m/s²")):
        bad = np.flatnonzero(np.abs(arr) > lim)
        if bad.size:
            i = int(bad[0])
            raise PlatformError(f"heave profile {name} {arr[i]:+.4f} {unit} at sample "
                                f"{profile.k0 + i} exceeds the limit ±{lim} {unit}; nothing sent")


@dataclass(frozen=True)
class PoseProfile:
    """Six-axis setpoints for samples ``k0 …`` (rig-icd.md §6.1), arrays (n, 6): the pose
    (surge, sway, heave up in m; roll, pitch, yaw in rad), its rates (translations' in the
    base frame, heave up; the rotations' as body rates) and the translations' accelerations
    (the rotations' columns carry the angular accelerations, which the wire does not: the
    platform takes them from successive body rates)."""

    k0: int
    pose: NDArray[np.float64]
    rates: NDArray[np.float64]
    accel: NDArray[np.float64]


def check_pose_profile(profile: PoseProfile, limits: SafetyLimits, fs_hz: float) -> None:
    """Raise :class:`PlatformError` naming the first sample that leaves the platform's
    workspace (rig-icd.md §6.1: the per-axis envelope, each leg's stroke and speed, the
    angular acceleration from successive body rates) or the service's heave limits."""
    t_s = (profile.k0 + np.arange(profile.pose.shape[0])) / fs_hz
    problem = pose_problem(t_s, profile.pose, profile.rates, profile.accel)
    if problem:
        raise PlatformError(f"pose profile: {problem}; nothing sent")
    check_envelope(HeaveProfile(profile.k0, profile.pose[:, 2], profile.rates[:, 2],
                                profile.accel[:, 2]), limits)


#: a setpoint: (k, z up, vz up, az up) for heave alone (§6); for six axes (§6.1) (k, the
#: pose ×6, its rates ×6, the translations' accelerations ×3)
Setpoint = tuple[float, ...]


class SetpointStream:
    """Setpoints by rig sample, sent at once (virtual time) or paced in wall time (real time).

    :meth:`schedule` files setpoints; one for sample ``k`` replaces every queued one at or after
    ``k`` (the platform does the same with what it has buffered). Paced, a thread ticks once
    per grid step of wall time and sends what is due by the rig-time estimate (the last CLOCK's
    ``k_now`` carried forward by the wall clock); a tick with nothing due repeats the last
    setpoint sent, unchanged, so the arrivals never pause while the stream is on.
    """

    def __init__(self, send: Callable[[Setpoint], None], layer: CanLayer, fs_hz: float,
                 config: SetpointStreamConfig, *, paced: bool) -> None:
        self._send = send
        self.layer = layer
        self.fs_hz = fs_hz
        self.every = config.every_samples
        self.ahead_n = config.send_ahead_s * fs_hz
        self.paced = paced
        self._lock = threading.Lock()
        self._queue: list[Setpoint] = []
        self._last: Setpoint | None = None
        self._pending: list[Setpoint] = []  # virtual time: scheduled, sent at the next grant
        self._last_sent: Setpoint | None = None
        self._repeat = False
        self._on = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if paced:
            self._thread = threading.Thread(target=self._run, daemon=True,
                                            name="platform-setpoints")
            self._thread.start()

    def grid(self, k_from: int, k_to: int, k_origin: int) -> range:
        """Samples of the setpoint grid (aligned on ``k_origin``) in ``[k_from, k_to)``."""
        return range(k_from + (-(k_from - k_origin)) % self.every, k_to, self.every)

    def schedule(self, setpoints: list[Setpoint]) -> None:
        if not setpoints:
            return
        if not self.paced:  # sent by flush(), right before the next grant
            self._pending.extend(setpoints)
            return
        with self._lock:
            del self._queue[bisect_left(self._queue, (setpoints[0][0],)):]
            self._queue.extend(setpoints)

    def flush(self) -> None:
        """Virtual time: send what was scheduled since the last grant (a clock flush: the
        packets are held by :meth:`PlatformDriver.hold` and leave right before the grant,
        so a setpoint reaches the platform at the grant after it was scheduled, whatever the
        threads do); after :meth:`repeat_if_idle`, with nothing to send, repeat the last
        setpoint, unchanged (it replaces nothing but itself)."""
        pending, self._pending = self._pending, []
        if not pending and self._repeat and self._last_sent is not None and self._on.is_set():
            pending = [self._last_sent]
        self._repeat = False
        for sp in pending:
            self._send(sp)
        if pending:
            self._last_sent = pending[-1]

    def repeat_if_idle(self) -> None:
        """Let the next :meth:`flush` repeat the last setpoint if it has nothing else: a host
        that schedules after granting (a pipelined clock) keeps one arrival per grant."""
        self._repeat = True

    @property
    def streaming(self) -> bool:
        """On from the engage command until the platform is parked."""
        return self._on.is_set()

    def start(self) -> None:
        """Stream from now on (the engage command)."""
        with self._lock:
            self._last = None  # nothing of an earlier stream is repeated
        self._last_sent = None
        self._on.set()

    def stop(self) -> None:
        """Stop streaming and forget what is queued (the platform is parked)."""
        self._on.clear()
        with self._lock:
            self._queue.clear()
            self._last = None
        self._pending, self._last_sent = [], None

    def close(self) -> None:
        self.stop()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _rig_k(self) -> float | None:
        k, wall = self.layer.k_now, self.layer.k_now_wall_s
        if k is None or wall is None:
            return None
        return k + min(time.monotonic() - wall, 0.5) * self.fs_hz

    def _due(self) -> list[Setpoint]:
        k = self._rig_k()
        with self._lock:
            if k is None or not self._queue:
                return []
            n = bisect_left(self._queue, (int(k + self.ahead_n) + 1,))
            due, self._queue[:n] = self._queue[:n], []
            return due

    def _run(self) -> None:
        period = self.every / self.fs_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # fell behind (a stalled process): restart the grid from now
                next_t = time.monotonic()
            elif delay > 0:
                self._stop.wait(delay)
            if not self._on.is_set():
                continue
            due = self._due()
            with self._lock:
                if not due and self._last is not None:
                    due = [self._last]
                if due and self._on.is_set():
                    self._last = due[-1]
            for sp in due:
                self._send(sp)


def open_host_link(url: str):
    """A pymavlink connection as the host (system 255, component 190), HEARTBEAT sent first so
    that a ``udpout`` platform learns the host's address."""
    conn = mavutil.mavlink_connection(url, source_system=mav_icd.HOST_SYSTEM,
                                      source_component=mav_icd.HOST_COMPONENT, dialect="common")
    conn.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return conn


class PlatformDriver:
    """MAVLink link to the motion platform (see the module docstring)."""

    def __init__(self, url: str, layer: CanLayer, limits: SafetyLimits, fs_hz: float, *,
                 paced: bool = False,
                 setpoints: SetpointStreamConfig = SetpointStreamConfig()) -> None:
        self.conn = open_host_link(url)
        self._send_lock = threading.Lock()  # one encoder, several sending threads
        # virtual time: a step's packets leave as one datagram, right before the grant
        self._out = mav_icd.DatagramPerFlush(self.conn, packed=not paced)
        self.conn.mav.file = self._out
        # one message, its fields set again for each setpoint (packed as a new one would be)
        self._setpoint = mav_icd.mavlink.MAVLink_set_position_target_local_ned_message(
            0, mav_icd.PLATFORM_SYSTEM, mav_icd.PLATFORM_COMPONENT, mav_icd.HEAVE_FRAME,
            mav_icd.HEAVE_TYPE_MASK, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._attitude = mav_icd.mavlink.MAVLink_set_attitude_target_message(
            0, mav_icd.PLATFORM_SYSTEM, mav_icd.PLATFORM_COMPONENT, mav_icd.ATTITUDE_TYPE_MASK,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0)
        self.stream = SetpointStream(self._send_setpoint, layer, float(fs_hz), setpoints,
                                     paced=paced)
        self.layer = layer
        self.limits = limits
        self.fs_hz = float(fs_hz)
        self._lock = threading.Lock()
        self.state: str | None = None
        self.armed = False
        self.last_heartbeat_k: int | None = None
        self.heave = (np.nan, np.nan, np.nan)  # z, vz, accel (up) from telemetry
        #: the measured pose (surge, sway, heave up; roll, pitch, yaw), from telemetry
        self.pose = np.full(6, np.nan)
        self.telemetry_k: int | None = None  # rig sample of the last position report
        self.events: list[str] = []
        self._state_code: int | None = None  # the latest HEARTBEAT's custom_mode
        self._acks: dict[int, int] = {}
        self._received: list[bytes] = []  # datagrams taken off the link, not yet parsed
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if paced:
            self._thread = threading.Thread(target=self._read, daemon=True,
                                            name="mavlink-reader")
            self._thread.start()

    # -- reception ---------------------------------------------------------------------------

    def _read(self) -> None:
        """Real time: each datagram as it comes, parsed whole. A platform may pack several
        packets into one, and pymavlink's ``recv_match`` reads a new datagram for every
        message it returns: behind such a stream it would fall further behind."""
        while not self._stop.is_set():
            try:
                if not self.conn.select(0.1):
                    continue
                data = self.conn.recv()
            except OSError:
                if self._stop.is_set():
                    return
                continue
            self._handle_datagram(data)

    def receive(self, k_from: int | None = None, k_to: int | None = None) -> None:
        """Take every datagram waiting off the link, unparsed (a clock after-hook in virtual
        time: all the platform sent in the step is here, nothing of the next)."""
        while True:
            data = self.conn.recv()
            if not data:
                return
            self._received.append(data)

    def handle_received(self, k_from: int | None = None, k_to: int | None = None) -> None:
        """Parse and handle what :meth:`receive` took (a late clock hook: the rig may already
        simulate the next step, whose messages wait on the link for the next receive)."""
        received, self._received = self._received, []
        for data in received:
            self._handle_datagram(data)

    def _handle_datagram(self, data: bytes) -> None:
        for msg in mav_icd.parse_datagram(self.conn.mav, data, _LATEST_ONLY):
            self._handle(msg)

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        with self._lock:
            if kind == "HEARTBEAT" and msg.get_srcSystem() == mav_icd.PLATFORM_SYSTEM:
                self._check_transition(msg.custom_mode)
                self.state = mav_icd.platform_state_name(msg.custom_mode)
                self.armed = bool(msg.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED)
                self.last_heartbeat_k = self.layer.k_now
            elif kind == "COMMAND_ACK":
                self._acks[msg.command] = msg.result
            elif kind == "STATUSTEXT":
                self.events.append(msg.text)
            elif kind == "LOCAL_POSITION_NED":
                self.heave = (-msg.z, -msg.vz, self.heave[2])
                self.pose[:3] = msg.x, msg.y, -msg.z
                self.telemetry_k = mav_icd.k_from_ms(msg.time_boot_ms, self.fs_hz)
            elif kind == "ATTITUDE":
                self.pose[3:] = msg.roll, msg.pitch, msg.yaw
            elif kind == "HIGHRES_IMU":
                self.heave = (self.heave[0], self.heave[1], -msg.zacc)

    def _check_transition(self, custom_mode: int) -> None:
        """A state change the ICD's state machine does not allow is kept as an event (the
        platform is believed; the record says it broke the ICD)."""
        codes = {m.value for m in mav_icd.PlatformState}
        old, self._state_code = self._state_code, custom_mode
        if old is None or old not in codes or custom_mode not in codes:
            return
        problem = transition_problem(mav_icd.PLATFORM_TRANSITIONS, mav_icd.PlatformState(old),
                                     mav_icd.PlatformState(custom_mode))
        if problem:
            self.events.append(f"unexpected platform state change: {problem}")

    # -- link --------------------------------------------------------------------------------

    def hold(self) -> bytes:
        """Virtual time: the packets written since the last hold, as one datagram to be sent
        by :meth:`release` (a clock release: held after a grant's flushes, sent as the last
        thing before that grant, once the grant before is over)."""
        return self._out.take()

    def release(self, datagram: bytes) -> None:
        """Send a datagram :meth:`hold` took."""
        self._out.send(datagram)

    def heartbeat(self) -> None:
        with self._send_lock:
            self.conn.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def _send_setpoint(self, sp: Setpoint) -> None:
        """One setpoint: heave alone as §6's SET_POSITION_TARGET_LOCAL_NED; six axes as
        §6.1's pair, the attitude first, both with the same ``time_boot_ms``."""
        with self._send_lock:
            msg = self._setpoint
            ms = mav_icd.ms_from_k(sp[0], self.fs_hz)
            msg.time_boot_ms = ms
            if len(sp) == 4:
                msg.z, msg.vz, msg.afz = -sp[1], -sp[2], -sp[3]
                self.conn.mav.send(msg)
                return
            _, x, y, z, roll, pitch, yaw, vx, vy, vz, p, q, r, ax, ay, az = sp
            att = self._attitude
            att.time_boot_ms = ms
            att.q = mav_icd.quaternion_from_euler(roll, pitch, yaw).tolist()
            att.body_roll_rate, att.body_pitch_rate, att.body_yaw_rate = p, q, r
            self.conn.mav.send(att)
            msg.x, msg.y, msg.z = x, y, -z
            msg.vx, msg.vy, msg.vz = vx, vy, -vz
            msg.afx, msg.afy, msg.afz = ax, ay, -az
            self.conn.mav.send(msg)
            msg.x = msg.y = msg.vx = msg.vy = msg.afx = msg.afy = 0.0  # as a heave-only one

    def pose_status(self) -> dict[str, list[float] | None]:
        """The measured pose and the six legs' lengths (m) it gives, for people; both None
        until every axis was reported (a §6 platform sends no ATTITUDE)."""
        known = bool(np.all(np.isfinite(self.pose)))
        return {"pose": self.pose.tolist() if known else None,
                "legs_m": leg_lengths(self.pose)[0].tolist() if known else None}

    def link_lost(self) -> bool:
        """No platform HEARTBEAT for ``platform_link_lost_s`` of rig time."""
        k_now = self.layer.k_now
        if k_now is None:
            return False
        last = self.last_heartbeat_k
        limit = self.limits.platform_link_lost_s * self.fs_hz
        return (last is None and k_now > limit) or (last is not None and k_now - last > limit)

    # -- commands ----------------------------------------------------------------------------

    def _command(self, clock: RigClock, command: int, param1: float, what: str,
                 timeout_s: float = 1.0) -> None:
        with self._lock:
            self._acks.pop(command, None)
        with self._send_lock:
            self.conn.mav.command_long_send(mav_icd.PLATFORM_SYSTEM, mav_icd.PLATFORM_COMPONENT,
                                            command, 0, param1, 0, 0, 0, 0, 0, 0)
        if not clock.wait_until(lambda: command in self._acks, timeout_s):
            raise PlatformError(f"platform did not acknowledge {what} within {timeout_s} s")
        result = self._acks[command]
        if result != ML.MAV_RESULT_ACCEPTED:
            reason = self.events[-1] if self.events else "no reason given"
            raise PlatformError(f"platform {RESULTS.get(result, result)} {what}: {reason}")

    def hold_neutral(self, k_from: int, k_to: int) -> None:
        """A clock hook: neutral setpoints for ``[k_from, k_to)`` and a little beyond, so an
        engaged platform with nothing else to do does not stall and park."""
        lead = int(0.2 * self.fs_hz)  # beyond the next step: the stall rule is 100 ms
        n = k_to + lead - k_from
        zeros = np.zeros(n)
        self.send_setpoints(HeaveProfile(k_from, zeros, zeros, zeros), k_from, k_to + lead)

    def max_grant_s(self) -> float | None:
        """The longest grant of rig time the ICD allows now (a clock step limit): while the
        setpoints stream, one grant's setpoints arrive together, so a grant may not be longer
        than the stall rule's 100 ms; otherwise the platform sets no limit."""
        return mav_icd.SETPOINT_STALL_S if self.stream.streaming else None

    def engage(self, clock: RigClock, timeout_s: float = 5.0) -> None:
        """Engage and wait until the platform reports engaged (≈ 2 s of rise), streaming
        neutral setpoints from the command on; the caller's own setpoints must be queued from
        its next clock step."""
        clock.add_hook(self.hold_neutral)
        self.stream.start()
        try:
            self._command(clock, mav_icd.CMD_ENGAGE, 1.0, "engage")
            if not clock.wait_until(lambda: self.state == "engaged", timeout_s):
                raise PlatformError(
                    f"platform not engaged after {timeout_s} s (state {self.state})")
        except BaseException:
            self.stream.stop()  # unattended, an engaging platform parks itself on the stall
            raise
        finally:
            clock.remove_hook(self.hold_neutral)

    def park(self, clock: RigClock) -> None:
        try:
            self._command(clock, mav_icd.CMD_ENGAGE, 0.0, "park")
        finally:
            self.stream.stop()

    def clear_fault(self, clock: RigClock) -> None:
        self._command(clock, mav_icd.CMD_CLEAR_FAULT, 0.0, "clear fault")

    def send_setpoints(self, profile: HeaveProfile, k_from: int, k_to: int) -> None:
        """Queue the setpoints of ``profile`` for samples in ``[k_from, k_to)`` on the stream's
        grid (aligned on the profile's first sample), each stamped with the rig time it applies
        at; the stream sends them (see :class:`SetpointStream`)."""
        n = profile.z_m.size
        self.stream.schedule([
            (k, float(profile.z_m[i]), float(profile.v_m_s[i]), float(profile.a_m_s2[i]))
            for k in self.stream.grid(k_from, k_to, profile.k0) if 0 <= (i := k - profile.k0) < n
        ])

    def send_pose_setpoints(self, profile: PoseProfile, k_from: int, k_to: int) -> None:
        """:meth:`send_setpoints` for six axes: each setpoint goes out as §6.1's pair. The
        profile must have passed :func:`check_pose_profile`."""
        n = profile.pose.shape[0]
        pose, rates, accel = profile.pose, profile.rates, profile.accel
        self.stream.schedule([
            (k, *pose[i].tolist(), *rates[i].tolist(), *accel[i, :3].tolist())
            for k in self.stream.grid(k_from, k_to, profile.k0) if 0 <= (i := k - profile.k0) < n
        ])

    def close(self) -> None:
        self.stream.close()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.conn.close()
