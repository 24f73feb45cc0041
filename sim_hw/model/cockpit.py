"""What the platform's motion does at the cockpit's points (rig-icd.md §6.1, science.md §9).

Pure functions over arrays of samples. A motion is the platform's pose, its rates and its
accelerations, each (n, 6): surge, sway, heave (m, heave up) and roll, pitch, yaw (rad) with
their time derivatives — Euler angles and Euler rates, ``R = Rz(yaw)·Ry(pitch)·Rx(roll)``.
Body rates, body angular accelerations and specific forces are in platform axes (FRD).

At a point ``r`` of the platform frame the specific force is
``f = Rᵀ(a_MRP − g) + α × r + ω × (ω × r)`` with ``g = (0, 0, 9.80665)`` in the base frame
(NED: down), tared at the neutral pose as the seat IMU tares itself: a level seat at rest
reads zero, a nose-up pitch φ reads ``+g·sin φ`` along x.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from analysis.lever import STANDARD_GRAVITY_M_S2
from icd.platform6 import rotation
from sim_hw.model.linear import ContinuousModel, PhysicalSetup

__all__ = ["G_M_S2", "CockpitMotion", "antialias_model", "body_rates", "euler_rates",
           "servo_model"]

G_M_S2 = STANDARD_GRAVITY_M_S2


def body_rates(euler: NDArray, euler_rate: NDArray) -> NDArray[np.float64]:
    """Body rates (p, q, r) from Euler angles (roll, pitch, yaw) and their rates, (n, 3)."""
    phi, th = euler[:, 0], euler[:, 1]
    dphi, dth, dpsi = euler_rate.T
    sp, cp, st, ct = np.sin(phi), np.cos(phi), np.sin(th), np.cos(th)
    return np.stack([dphi - dpsi * st, dth * cp + dpsi * sp * ct,
                     -dth * sp + dpsi * cp * ct], axis=-1)


def euler_rates(euler: NDArray, body: NDArray) -> NDArray[np.float64]:
    """The inverse of :func:`body_rates`: Euler rates from body rates at ``euler``, (n, 3)
    (|pitch| < 90°: the platform's ±20° never comes near the singularity)."""
    phi, th = euler[:, 0], euler[:, 1]
    p, q, r = body.T
    sp, cp, tt, ct = np.sin(phi), np.cos(phi), np.tan(th), np.cos(th)
    return np.stack([p + (q * sp + r * cp) * tt, q * cp - r * sp, (q * sp + r * cp) / ct],
                    axis=-1)


def _body_accel(euler: NDArray, rate: NDArray, accel: NDArray) -> NDArray[np.float64]:
    """Body angular acceleration: the time derivative of :func:`body_rates`, (n, 3)."""
    phi, th = euler[:, 0], euler[:, 1]
    dphi, dth, dpsi = rate.T
    ddphi, ddth, ddpsi = accel.T
    sp, cp, st, ct = np.sin(phi), np.cos(phi), np.sin(th), np.cos(th)
    return np.stack([
        ddphi - ddpsi * st - dpsi * dth * ct,
        ddth * cp - dth * dphi * sp + ddpsi * sp * ct + dpsi * dphi * cp * ct
        - dpsi * dth * sp * st,
        -ddth * sp - dth * dphi * cp + ddpsi * cp * ct - dpsi * dphi * sp * ct
        - dpsi * dth * cp * st], axis=-1)


class CockpitMotion:
    """A platform motion (module docstring) and what it does to points of the cockpit."""

    def __init__(self, pose: NDArray, rate: NDArray, accel: NDArray) -> None:
        self.pose = np.asarray(pose, dtype=float)
        self.rot = rotation(self.pose[:, 3], self.pose[:, 4], self.pose[:, 5])
        self.omega = body_rates(self.pose[:, 3:], np.asarray(rate, dtype=float)[:, 3:])
        self.alpha = _body_accel(self.pose[:, 3:], np.asarray(rate, dtype=float)[:, 3:],
                                 np.asarray(accel, dtype=float)[:, 3:])
        acc = np.asarray(accel, dtype=float)
        # the MRP's acceleration (base frame, NED) and gravity's, both in platform axes
        a_base = np.stack([acc[:, 0], acc[:, 1], -acc[:, 2]], axis=-1)
        self._a_mrp = np.einsum("nji,nj->ni", self.rot, a_base)
        self._gravity = G_M_S2 * self.rot[:, 2, :]  # Rᵀ·(0, 0, g)

    def acceleration(self, r_m: NDArray) -> NDArray[np.float64]:
        """Acceleration of the platform point ``r_m`` (3,), platform axes, gravity excluded,
        (n, 3)."""
        r = np.broadcast_to(np.asarray(r_m, dtype=float), self.omega.shape)
        return self._a_mrp + np.cross(self.alpha, r) + np.cross(self.omega,
                                                                np.cross(self.omega, r))

    def specific_force(self, r_m: NDArray) -> NDArray[np.float64]:
        """Specific force at the platform point ``r_m`` (3,), tared at neutral, (n, 3)."""
        f = self.acceleration(r_m) - self._gravity
        f[:, 2] += G_M_S2
        return f


def servo_model(bandwidth_hz: float, zeta: float, axes: int) -> ContinuousModel:
    """``axes`` independent position servos like the heave axis of :mod:`sim_hw.model.linear`
    (``x'' = ω²(x_ref − x) + 2ζω(v_ref − v) + a_ref``). Inputs: the references' positions,
    rates, accelerations (axes each, in that order); outputs: positions, rates and
    accelerations; states: position and rate of each axis."""
    w = 2 * np.pi * bandwidth_hz
    eye, zero = np.eye(axes), np.zeros((axes, axes))
    a = np.block([[zero, eye], [-w * w * eye, -2 * zeta * w * eye]])
    b = np.block([[zero, zero, zero], [w * w * eye, 2 * zeta * w * eye, eye]])
    c = np.block([[eye, zero], [zero, eye], [-w * w * eye, -2 * zeta * w * eye]])
    d = np.block([[zero, zero, zero], [zero, zero, zero], [w * w * eye, 2 * zeta * w * eye, eye]])
    states = tuple(f"{kind}{i}" for kind in ("x", "v") for i in range(axes))
    return ContinuousModel(a, b, c, d, states, PhysicalSetup())


def antialias_model(corner_hz: float, channels: int) -> ContinuousModel:
    """The DAQ's anti-alias filter (2nd-order Butterworth, as on every sensed channel of
    :mod:`sim_hw.model.linear`) on ``channels`` inputs, one output each."""
    w = 2 * np.pi * corner_hz
    eye, zero = np.eye(channels), np.zeros((channels, channels))
    a = np.block([[zero, eye], [-w * w * eye, -np.sqrt(2.0) * w * eye]])
    b = np.vstack([zero, w * w * eye])
    c = np.hstack([eye, zero])
    states = tuple(f"{kind}{i}" for kind in ("y", "dy") for i in range(channels))
    return ContinuousModel(a, b, c, np.zeros((channels, channels)), states, PhysicalSetup())
