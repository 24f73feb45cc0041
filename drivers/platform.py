"""Host side of the MAVLink motion platform (rig-icd.md §6), heave axis.

A reader thread keeps the platform's state (from its HEARTBEAT), telemetry, command ACKs and
STATUSTEXT events; every reception is stamped with the rig time of the CAN layer, so link loss
is measured in rig time. Commands wait for their COMMAND_ACK through the run's clock, because
in virtual time the platform only reads its messages when time is granted.

Heave-acceleration profiles become setpoints ``(z, z', z'')`` by exact integration of the
piecewise-linear acceleration, checked against the service's envelope before anything is sent.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from numpy.typing import ArrayLike, NDArray  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from drivers.can_layer import CanLayer  # noqa: E402
from drivers.clock import RigClock  # noqa: E402
from drivers.config import SafetyLimits  # noqa: E402

__all__ = ["HeaveProfile", "PlatformDriver", "PlatformError", "check_envelope", "heave_profile"]

ML = mavutil.mavlink
STATES = {0: "off", 1: "parked", 2: "engaging", 3: "engaged", 4: "parking", 5: "fault"}
HEAVE_TYPE_MASK = 0x0C00
RESULTS = {ML.MAV_RESULT_ACCEPTED: "accepted", ML.MAV_RESULT_DENIED: "denied",
           ML.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected",
           ML.MAV_RESULT_UNSUPPORTED: "unsupported", ML.MAV_RESULT_FAILED: "failed"}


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


class PlatformDriver:
    """MAVLink link to the motion platform (see the module docstring)."""

    def __init__(self, url: str, layer: CanLayer, limits: SafetyLimits, fs_hz: float) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=190,
                                               dialect="common")
        self.layer = layer
        self.limits = limits
        self.fs_hz = float(fs_hz)
        self._lock = threading.Lock()
        self.state: str | None = None
        self.armed = False
        self.last_heartbeat_k: int | None = None
        self.heave = (np.nan, np.nan, np.nan)  # z, vz, accel (up) from telemetry
        self.telemetry_k: int | None = None  # rig sample of the last position report
        self.events: list[str] = []
        self._acks: dict[int, int] = {}
        self._stop = threading.Event()
        self.heartbeat()  # udpout: the platform learns our address from the first packet
        self._thread = threading.Thread(target=self._read, daemon=True, name="mavlink-reader")
        self._thread.start()

    # -- reader ------------------------------------------------------------------------------

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.1)
            except OSError:
                if self._stop.is_set():
                    return
                continue
            if msg is None:
                continue
            kind = msg.get_type()
            with self._lock:
                if kind == "HEARTBEAT" and msg.get_srcSystem() == 1:
                    self.state = STATES.get(msg.custom_mode, f"code {msg.custom_mode}")
                    self.armed = bool(msg.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED)
                    self.last_heartbeat_k = self.layer.k_now
                elif kind == "COMMAND_ACK":
                    self._acks[msg.command] = msg.result
                elif kind == "STATUSTEXT":
                    self.events.append(msg.text)
                elif kind == "LOCAL_POSITION_NED":
                    self.heave = (-msg.z, -msg.vz, self.heave[2])
                    self.telemetry_k = int(round(msg.time_boot_ms * self.fs_hz / 1000.0))
                elif kind == "HIGHRES_IMU":
                    self.heave = (self.heave[0], self.heave[1], -msg.zacc)

    # -- link --------------------------------------------------------------------------------

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)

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
        self.conn.mav.command_long_send(1, 1, command, 0, param1, 0, 0, 0, 0, 0, 0)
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

    def engage(self, clock: RigClock, timeout_s: float = 5.0) -> None:
        """Engage and wait until the platform reports engaged (≈ 2 s of rise), holding it at
        neutral; the caller's own setpoint stream must start with its next clock step."""
        self._command(clock, ML.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, "engage")
        clock.add_hook(self.hold_neutral)
        try:
            if not clock.wait_until(lambda: self.state == "engaged", timeout_s):
                raise PlatformError(
                    f"platform not engaged after {timeout_s} s (state {self.state})")
        finally:
            clock.remove_hook(self.hold_neutral)

    def park(self, clock: RigClock) -> None:
        self._command(clock, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, "park")

    def clear_fault(self, clock: RigClock) -> None:
        self._command(clock, ML.MAV_CMD_USER_1, 0.0, "clear fault")

    def send_setpoints(self, profile: HeaveProfile, k_from: int, k_to: int,
                       every: int = 5) -> None:
        """Setpoints of ``profile`` for samples in ``[k_from, k_to)`` on a grid of ``every``
        samples (5 → 102.4 Hz at 512 Hz, just above the ICD's 100 Hz: each MAVLink message
        costs ≈ 0.1 ms to encode and decode), each stamped with the rig time it applies at."""
        first = k_from + (-(k_from - profile.k0)) % every
        for k in range(first, k_to, every):
            i = k - profile.k0
            if not 0 <= i < profile.z_m.size:
                continue
            self.conn.mav.set_position_target_local_ned_send(
                int(round(1000.0 * k / self.fs_hz)), 1, 1, ML.MAV_FRAME_LOCAL_NED,
                HEAVE_TYPE_MASK, 0.0, 0.0, -float(profile.z_m[i]), 0.0, 0.0,
                -float(profile.v_m_s[i]), 0.0, 0.0, -float(profile.a_m_s2[i]), 0.0, 0.0)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()
