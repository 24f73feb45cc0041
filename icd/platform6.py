"""The motion platform in six degrees of freedom (rig-icd.md §6.1): the frames, the per-axis
envelope, the six legs' joints and stroke, the cockpit points — defined once, for the host's
supervisor and the simulated platform alike — and the checks every pose setpoint must pass.

Poses are arrays over samples: ``pose[:, i]`` is surge, sway, heave (m; heave up), roll,
pitch, yaw (rad) for ``i = 0 … 5``; their rates the same way (m/s and rad/s body rates).
The base frame is FRD (x forward, y right, z down) with its origin at the motion reference
point (MRP) at neutral; ``t = (surge, sway, −heave)``; the platform's orientation is
``R = Rz(yaw)·Ry(pitch)·Rx(roll)`` (platform to base). Leg ``i`` runs from base joint ``b_i``
to platform joint ``p_i``: ``L_i = |t + R·p_i − b_i|``, and its speed
``dL_i/dt = u_i · (ṫ + ω × R·p_i)`` with ``u_i`` the leg's unit vector and ``ω = R·ω_body``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["AXES", "ENVELOPE", "LEG_BASE_M", "LEG_PLATFORM_M", "LEG_MAX_M", "LEG_MIN_M",
           "LEG_NEUTRAL_M", "LEG_SPEED_MAX_M_S", "LEVER_PIVOT_M", "SEAT_REFERENCE_M",
           "leg_lengths", "leg_speeds", "pose_problem", "rotation"]

#: The six axes, in the order of a pose's columns.
AXES = ("surge", "sway", "heave", "roll", "pitch", "yaw")
#: Per axis about neutral (each with the others at neutral): position, velocity and
#: acceleration limits (m, m/s, m/s²; rad, rad/s, rad/s² for the rotations).
ENVELOPE: dict[str, tuple[float, float, float]] = {
    "surge": (0.24, 0.5, 7.8), "sway": (0.24, 0.5, 7.8), "heave": (0.15, 0.6, 7.8),
    **{axis: (math.radians(20.0), math.radians(30.0), math.radians(300.0))
       for axis in ("roll", "pitch", "yaw")}}
#: The legs' base joints (base frame) and platform joints (platform frame), m, FRD.
LEG_BASE_M = np.array([
    (0.7825, -0.1663, 0.80), (0.7825, 0.1663, 0.80), (-0.2472, 0.7608, 0.80),
    (-0.5353, 0.5945, 0.80), (-0.5353, -0.5945, 0.80), (-0.2472, -0.7608, 0.80)])
LEG_PLATFORM_M = np.array([
    (0.3680, -0.4087, 0.0), (0.3680, 0.4087, 0.0), (0.1700, 0.5231, 0.0),
    (-0.5380, 0.1144, 0.0), (-0.5380, -0.1144, 0.0), (0.1700, -0.5231, 0.0)])
LEG_NEUTRAL_M, LEG_MIN_M, LEG_MAX_M = 0.9330, 0.7330, 1.1330
LEG_SPEED_MAX_M_S = 0.6
#: Cockpit points, platform frame from the MRP, m: the seat reference point (the seat
#: accelerometer and IMU) and the collective lever's pivot.
SEAT_REFERENCE_M = np.array([0.00, 0.00, -0.45])
LEVER_PIVOT_M = np.array([0.30, -0.30, -0.55])


def _as_poses(values: ArrayLike) -> NDArray[np.float64]:
    a = np.atleast_2d(np.asarray(values, dtype=float))
    if a.shape[-1] != 6:
        raise ValueError(f"a pose has six values ({', '.join(AXES)}), not {a.shape[-1]}")
    return a


def rotation(roll_rad: ArrayLike, pitch_rad: ArrayLike, yaw_rad: ArrayLike
             ) -> NDArray[np.float64]:
    """``Rz(yaw)·Ry(pitch)·Rx(roll)`` (platform to base) for each sample, shape (n, 3, 3)."""
    r, p, y = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (roll_rad, pitch_rad, yaw_rad))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
        np.stack([-sp, cp * sr, cp * cr], axis=-1)], axis=-2)


def _legs(pose: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """(R, the platform joints in the base frame relative to the MRP, the leg vectors)."""
    rot = rotation(pose[:, 3], pose[:, 4], pose[:, 5])
    t = np.stack([pose[:, 0], pose[:, 1], -pose[:, 2]], axis=-1)
    arm = np.einsum("nij,lj->nli", rot, LEG_PLATFORM_M)  # (n, 6, 3)
    return rot, arm, t[:, None, :] + arm - LEG_BASE_M[None]


def leg_lengths(pose: ArrayLike) -> NDArray[np.float64]:
    """Each leg's length (m) at each pose, shape (n, 6)."""
    _, _, legs = _legs(_as_poses(pose))
    return np.linalg.norm(legs, axis=-1)


def leg_speeds(pose: ArrayLike, rates: ArrayLike) -> NDArray[np.float64]:
    """Each leg's rate of extension (m/s) at each pose moving at ``rates`` (surge, sway and
    heave rates, body roll, pitch and yaw rates), shape (n, 6)."""
    pose, rates = _as_poses(pose), _as_poses(rates)
    rot, arm, legs = _legs(pose)
    t_dot = np.stack([rates[:, 0], rates[:, 1], -rates[:, 2]], axis=-1)
    omega = np.einsum("nij,nj->ni", rot, rates[:, 3:])  # body rates to the base frame
    joint_velocity = t_dot[:, None, :] + np.cross(omega[:, None, :], arm)
    unit = legs / np.linalg.norm(legs, axis=-1, keepdims=True)
    return np.einsum("nli,nli->nl", unit, joint_velocity)


def pose_problem(t_s: ArrayLike, pose: ArrayLike, rates: ArrayLike,
                 accel: ArrayLike | None = None, *, timed: bool = True) -> str | None:
    """The first sample of a profile that leaves the platform's workspace — the per-axis
    envelope (position, velocity; acceleration where ``accel`` is given: translations, and
    for the rotations the change of body rates between samples), a leg's stroke or its speed
    — said as the platform says it (the axis or leg, the time unless not ``timed``, and the
    value), or None."""
    t, pose, rates = np.atleast_1d(np.asarray(t_s, dtype=float)), _as_poses(pose), \
        _as_poses(rates)
    checks: list[tuple[int, float, str]] = []  # (first bad sample, how far past, message)

    def at(j: int) -> str:
        return f" at {t[j]:.3f} s" if timed else ""

    for i, axis in enumerate(AXES):
        pos_max, vel_max, acc_max = ENVELOPE[axis]
        unit, scale = ("m", 1.0) if i < 3 else ("°", 180 / math.pi)
        for values, limit, what, u in ((pose[:, i], pos_max, "position", unit),
                                       (rates[:, i], vel_max, "velocity", f"{unit}/s")):
            bad = np.abs(values) > limit
            if bad.any():
                j = int(np.argmax(bad))
                checks.append((j, abs(values[j]) / limit - 1.0,
                               f"{axis} {what} {values[j] * scale:.4f} {u}{at(j)} "
                               f"outside ±{limit * scale:g} {u}"))
        if accel is not None and i < 3:
            values = _as_poses(accel)[:, i]
            bad = np.abs(values) > acc_max
        elif i >= 3 and t.size > 1:
            dt = np.diff(t)
            values = np.concatenate([[0.0], np.diff(rates[:, i]) / np.where(dt > 0, dt, np.inf)])
            bad = np.abs(values) > acc_max
        else:
            continue
        if bad.any():
            j = int(np.argmax(bad))
            u = "m/s²" if i < 3 else "°/s²"
            s = 1.0 if i < 3 else 180 / math.pi
            checks.append((j, abs(values[j]) / acc_max - 1.0,
                           f"{axis} acceleration {values[j] * s:.4f} {u}{at(j)} "
                           f"outside ±{acc_max * s:g} {u}"))
    lengths, speeds = leg_lengths(pose), leg_speeds(pose, rates)
    for leg in range(6):
        for values, lo, hi, what, u in ((lengths[:, leg], LEG_MIN_M, LEG_MAX_M, "length", "m"),
                                        (speeds[:, leg], -LEG_SPEED_MAX_M_S,
                                         LEG_SPEED_MAX_M_S, "speed", "m/s")):
            bad = (values < lo) | (values > hi)
            if bad.any():
                j = int(np.argmax(bad))
                side = f"> {hi:g}" if values[j] > hi else f"< {lo:g}"
                past = (values[j] - hi if values[j] > hi else lo - values[j]) / (hi - lo)
                checks.append((j, past, f"leg {leg + 1} {what} {values[j]:.4f} {u} {side} {u}"
                                        f"{at(j)}"))
    if not checks:
        return None
    # the earliest sample; of what fails there, what fails the most
    return min(checks, key=lambda c: (c[0], -c[1]))[2]
