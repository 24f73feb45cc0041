"""The two actuators a run can excite, behind one small interface.

An :class:`Actuator` says what its drive must stay under (:meth:`~Actuator.drive_limits`), is
switched on (:meth:`~Actuator.start`, in increasing ``start_rank``), is given drive samples ahead of
the play position (:meth:`~Actuator.play`, which returns what it actually commands — for the
platform the washed-out heave acceleration), reports a fault that must end the run
(:meth:`~Actuator.fault`), records its telemetry once per step (:meth:`~Actuator.record`) and
is ramped to zero and switched off in two halves around the ramp's rig time
(:meth:`~Actuator.begin_stop`, :meth:`~Actuator.end_stop`), so that several actuators ramp down
together. While the run steps with a pipelined clock, :meth:`~Actuator.before_grant` runs
before every grant (the platform repeats its last setpoint there when none went out since the
last grant: its watchdog counts arrivals).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from drivers.platform import (HeaveProfile, PoseProfile, check_envelope,
                              check_pose_profile)
from icd.platform6 import AXES
from drivers.rig import RigConnection
from protocols.definition import Excitation, TestDefinition

__all__ = ["Actuator", "PlatformActuator", "ShakerActuator", "actuator_class", "actuator_for"]

_WASHOUT_HZ = 0.05  # heave command washout: keeps the platform centred below the band
_PARK_WAIT_S = 15.0  # longest a park move takes (0.2 m at the platform's parking speed)


class Actuator(Protocol):
    kind: str  #: "shaker" or "platform"
    drive_kinds: tuple[str, ...]  #: what /drive records per drive: "volts", "heave_accel", …
    lead_s: float  #: how far ahead of the play position the drive is written
    start_rank: int  #: actuators start in increasing rank
    level_text: str  #: what an excitation's ``level_rms`` is, for people

    def drive_limits(self, d: TestDefinition, excitation: Excitation) -> tuple[float, float]:
        """(peak, rms) the drive loop must keep its drive under."""

    def start(self) -> None: ...
    def play(self, k0: int, samples: NDArray[np.float64], upto: int) -> NDArray[np.float64]: ...
    def fault(self) -> str | None: ...
    def record(self, rec, k: int) -> None: ...
    def before_grant(self, k_from: int, k_to: int) -> None: ...
    def begin_stop(self, k: int, n_ramp: int, written_upto: int) -> None: ...
    def end_stop(self) -> None: ...


class ShakerActuator:
    """The inertial shaker: drive volts streamed to the module, faded out on stop."""

    kind = "shaker"
    drive_kinds = ("volts",)
    lead_s = 0.5
    start_rank = 1  # last: an enabled shaker must be fed at once
    level_text = "N rms stinger force"  #: what an excitation's level_rms is

    def __init__(self, rig: RigConnection) -> None:
        self.rig = rig
        self._k0: int | None = None
        self._parts: list[NDArray[np.float64]] = []

    def drive_limits(self, d: TestDefinition, excitation: Excitation) -> tuple[float, float]:
        limits = self.rig.config.limits
        peak = min(limits.drive_v, d.limits.drive_v or limits.drive_v)
        return peak, min(limits.drive_rms_v, peak / excitation.crest_factor)

    def start(self) -> None:
        self.rig.shaker.enable()

    def play(self, k0: int, samples: NDArray[np.float64], upto: int) -> NDArray[np.float64]:
        if self._k0 is None:
            self._k0 = k0
        self.rig.shaker.write(k0, samples)
        self._parts.append(samples)
        return samples

    def fault(self) -> str | None:
        st = self.rig.shaker.status()
        if st is not None and st.state == "fault":
            return f"shaker module fault: {', '.join(st.interlocks) or 'amplifier'}"
        return None

    def record(self, rec, k: int) -> None:
        """The shaker module's status travels on CAN and is recorded with the blocks."""

    def begin_stop(self, k: int, n_ramp: int, written_upto: int) -> None:
        """Rewrite the queued future: the drive fades to zero over the ramp, then zeros."""
        written = np.concatenate(self._parts) if self._parts else np.zeros(0)
        start = max(k - (self._k0 if self._k0 is not None else k), 0)
        queued = written[start:start + n_ramp]
        ramp = np.zeros(n_ramp)
        ramp[: queued.size] = queued * np.linspace(1.0, 0.0, n_ramp)[: queued.size]
        tail = max(written_upto - k - n_ramp, 0) + 3
        self.rig.shaker.write(k, np.concatenate([ramp, np.zeros(tail)]))

    def before_grant(self, k_from: int, k_to: int) -> None:
        pass  # the module's watchdogs watch the buffer and HOST_HB, both kept up anyway

    def end_stop(self) -> None:
        self.rig.shaker.disable()


class _Washout:
    """Heave command → consistent (z, z', z'') through ``1/(s² + 2ζω s + ω²)`` (exactly
    discretised per sample), so low-frequency drift of the integrated command is washed out."""

    _CHUNK = 64  # samples per cached block product

    def __init__(self, fs_hz: float) -> None:
        w, zeta = 2 * np.pi * _WASHOUT_HZ, 0.7
        self.a = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
        big = np.zeros((3, 3))
        big[:2, :2], big[1, 2] = self.a, 1.0
        e = expm(big / fs_hz)
        self.phi, self.gam = e[:2, :2], e[:2, 2]
        self.x = np.zeros(2)
        # x[i] = Φ^i x[0] + Σ_{j<i} Φ^(i−1−j) Γ a[j] over a chunk: Φ^i and Φ^i Γ, i < chunk
        powers = [np.eye(2)]
        for _ in range(self._CHUNK):
            powers.append(self.phi @ powers[-1])
        self._phi_pow = np.array(powers)  # (chunk + 1, 2, 2)
        self._phi_pow_gam = self._phi_pow @ self.gam  # (chunk + 1, 2)
        self._forced: dict[int, NDArray[np.float64]] = {}

    def _forced_matrix(self, n: int) -> NDArray[np.float64]:
        """``(2n, n)``: rows ``2·i + s`` give state ``s`` at sample ``i`` from ``a[j], j < i``."""
        m = self._forced.get(n)
        if m is None:
            lag = np.arange(n)[:, None] - 1 - np.arange(n)[None, :]  # i − 1 − j
            m = np.where((lag >= 0)[:, :, None], self._phi_pow_gam[np.maximum(lag, 0)], 0.0)
            m = np.ascontiguousarray(m.transpose(0, 2, 1)).reshape(2 * n, n)
            self._forced[n] = m
        return m

    def run(self, accel: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        """States before each sample (z, z') and the commanded acceleration."""
        n = accel.size
        states = np.empty((n, 2))
        for s in range(0, n, self._CHUNK):
            chunk = accel[s:s + self._CHUNK]
            m = chunk.size
            states[s:s + m] = (self._forced_matrix(m) @ chunk).reshape(m, 2) \
                + self._phi_pow[:m] @ self.x
            self.x = self.phi @ states[s + m - 1] + self.gam * chunk[-1]
        z, v = states[:, 0], states[:, 1]
        a_cmd = accel + self.a[1, 0] * z + self.a[1, 1] * v
        return z, v, a_cmd


class PlatformActuator:
    """The motion platform along one axis or several at once: each axis's commanded
    acceleration washed out to its position, rate and acceleration, the pose checked against
    the envelope and (off heave alone) every leg, sent over MAVLink — heave alone as §6's
    setpoints, anything else as §6.1's pose pair. :meth:`play` takes one drive per axis, as
    columns (a single axis: a vector)."""

    kind = "platform"
    lead_s = 0.3
    start_rank = 0  # first: engaging takes rig time
    level_text = "m/s² rms seat acceleration (rad/s² rms about a rotation axis)"

    def __init__(self, rig: RigConnection, axis: str | tuple[str, ...] = "heave") -> None:
        self.rig = rig
        self.axes = (axis,) if isinstance(axis, str) else tuple(axis)
        self.axis = self.axes[0]
        self._columns = [AXES.index(a) for a in self.axes]
        self.drive_kinds = tuple("heave_accel" if a == "heave" else f"{a}_accel"
                                 for a in self.axes)
        self.washouts = [_Washout(rig.config.fs_hz) for _ in self.axes]
        self._sent: list[tuple[int, NDArray, NDArray, NDArray]] = []  # (k0, z, v, input)

    def drive_limits(self, d: TestDefinition, excitation: Excitation) -> tuple[float, float]:
        limits = self.rig.config.limits
        column = AXES.index(excitation.axis)
        peak = (limits.heave_accel_m_s2 if excitation.axis == "heave"
                else limits.translation_accel_m_s2 if column < 3
                else math.radians(limits.angular_accel_deg_s2))
        return peak, peak / excitation.crest_factor

    def start(self) -> None:
        self.rig.platform.engage(self.rig.clock)

    def _send(self, k0: int, z: NDArray, v: NDArray, a: NDArray, upto: int) -> None:
        """The axes' positions, rates and accelerations (samples × axes) from ``k0`` on,
        checked, then queued."""
        if self.axes == ("heave",):
            profile = HeaveProfile(k0, z[:, 0], v[:, 0], a[:, 0])
            check_envelope(profile, self.rig.config.limits)
            self.rig.platform.send_setpoints(profile, k0, upto)
            return
        pose, rates, accel = (np.zeros((z.shape[0], 6)) for _ in range(3))
        pose[:, self._columns], rates[:, self._columns], accel[:, self._columns] = z, v, a
        profile = PoseProfile(k0, pose, rates, accel)
        check_pose_profile(profile, self.rig.config.limits, self.rig.config.fs_hz)
        self.rig.platform.send_pose_setpoints(profile, k0, upto)

    def _washed(self, washouts: list[_Washout], commands: NDArray
                ) -> tuple[NDArray, NDArray, NDArray]:
        """(z, z', z'') per axis, samples × axes, of the commands (samples × axes)."""
        runs = [w.run(commands[:, i]) for i, w in enumerate(washouts)]
        return tuple(np.stack([r[j] for r in runs], axis=1) for j in range(3))

    def play(self, k0: int, samples: NDArray[np.float64], upto: int) -> NDArray[np.float64]:
        columns = samples.reshape(samples.shape[0], -1)
        z, v, a = self._washed(self.washouts, columns)
        self._send(k0, z, v, a, upto)
        self._sent = [*self._sent[-8:], (k0, z, v, columns)]  # the queued future and a little
        return a.reshape(samples.shape)

    def fault(self) -> str | None:
        p = self.rig.platform
        if p.link_lost():
            return "MAVLink link to the platform lost"
        if p.state in ("fault", "parking", "parked"):
            return f"platform {p.state}: {p.events[-1] if p.events else ''}"
        return None

    def record(self, rec, k: int) -> None:
        z, vz, az = self.rig.platform.heave
        rec.write("/platform", k, {"k": k, "state": self.rig.platform.state,
                                   "heave_m": _num(z), "heave_vel_m_s": _num(vz),
                                   "accel_m_s2": _num(az),
                                   "pose": [_num(x) for x in self.rig.platform.pose]})

    def before_grant(self, k_from: int, k_to: int) -> None:
        self.rig.platform.stream.repeat_if_idle()

    def begin_stop(self, k: int, n_ramp: int, written_upto: int) -> None:
        """Rewrite the queued future from ``k``: each axis's commanded acceleration fades to
        zero over the ramp through the same washout, from the position and rate the axis is
        at, so the setpoints stay continuous (no position step); parking then moves it
        smoothly."""
        n = n_ramp + 64
        washouts = [_Washout(self.rig.config.fs_hz) for _ in self.axes]
        queued = np.zeros((n, len(self.axes)))
        for k0, z, v, accel in self._sent:
            if k0 <= k < k0 + z.shape[0]:
                for i, w in enumerate(washouts):
                    w.x = np.array([z[k - k0, i], v[k - k0, i]])
            lo, hi = max(k, k0), min(k + n, k0 + accel.shape[0])
            if hi > lo:
                queued[lo - k:hi - k] = accel[lo - k0:hi - k0]
        queued[:n_ramp] *= np.linspace(1.0, 0.0, n_ramp)[:, None]
        queued[n_ramp:] = 0.0
        z, v, a = self._washed(washouts, queued)
        self._send(k, z, v, a, k + n)

    def end_stop(self) -> None:
        """Park, and wait until parked: the next step (freeing the lever, a hand off the grip)
        must not happen while the seat still moves."""
        p = self.rig.platform
        if p.state in ("engaged", "engaging"):
            p.park(self.rig.clock)
        self.rig.clock.wait_until(lambda: p.state in ("parked", "fault", "off"), _PARK_WAIT_S)


_ACTUATORS: dict[str, type[ShakerActuator] | type[PlatformActuator]] = {
    ShakerActuator.kind: ShakerActuator, PlatformActuator.kind: PlatformActuator}


def actuator_class(kind: str) -> type[ShakerActuator] | type[PlatformActuator]:
    """The actuator an excitation of ``kind`` ("shaker" or "platform") drives."""
    return _ACTUATORS[kind]


def actuator_for(excitation: Excitation, rig: RigConnection, axes: tuple[str, ...] = ()
                 ) -> Actuator:
    """The actuator of ``excitation``; the platform's moves ``axes`` (default: the
    excitation's own)."""
    if excitation.kind == PlatformActuator.kind:
        return PlatformActuator(rig, axes or excitation.axis)
    return ShakerActuator(rig)


def _num(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)
