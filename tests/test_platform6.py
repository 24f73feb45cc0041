"""The six-axis platform's geometry and checks (rig-icd.md §6.1), against the ICD's own numbers,
scipy's rotations and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from icd.platform6 import (LEG_BASE_M, LEG_PLATFORM_M, leg_lengths, leg_speeds, pose_problem,
                           rotation)


def test_every_leg_is_its_neutral_length_at_neutral():
    assert np.abs(leg_lengths(np.zeros(6)) - 0.9330).max() < 1e-4


def test_the_icds_example_is_refused_naming_leg_6():
    """0.15 m of heave (inside its ±0.15 m) with 20° of roll (inside ±20°) needs 0.30 m of
    extension of leg 6, where the stroke allows 0.20 m."""
    pose = [0.0, 0.0, 0.15, math.radians(20.0), 0.0, 0.0]
    assert leg_lengths(pose)[0, 5] - 0.9330 == pytest.approx(0.30, abs=0.005)
    assert pose_problem([1.25], pose, np.zeros(6)) == "leg 6 length 1.2333 m > 1.133 m at 1.250 s"
    assert pose_problem([0.0], [0, 0, 0.15, 0, 0, 0], np.zeros(6)) is None


def test_the_per_axis_envelope_and_the_rotations_acceleration():
    t = np.arange(3) / 512.0
    still = np.zeros((3, 6))
    high = still.copy()
    high[2, 2] = 0.16
    assert pose_problem(t, high, still) == \
        "heave position 0.1600 m at 0.004 s outside ±0.15 m"
    rates = still.copy()
    rates[1:, 3] = math.radians(30.0)  # a step in roll rate: an infinite acceleration
    assert pose_problem(t, still, rates).startswith(
        "roll acceleration 15360.0000 °/s² at 0.002 s outside ±300 °/s²")
    with pytest.raises(ValueError, match="six values"):
        leg_lengths([0.0] * 5)


def test_the_rotation_is_yaw_pitch_roll_as_scipy_composes_it():
    rng = np.random.default_rng(3)
    angles = rng.uniform(-0.4, 0.4, size=(20, 3))  # roll, pitch, yaw
    ours = rotation(angles[:, 0], angles[:, 1], angles[:, 2])
    theirs = Rotation.from_euler("ZYX", angles[:, ::-1]).as_matrix()
    assert np.abs(ours - theirs).max() < 1e-14


def test_leg_speeds_are_the_lengths_rate_of_change():
    """Against central differences of |t + R·p − b|, the orientation moved by the body rates
    through the matrix exponential (independent of the code's Euler angles)."""
    rng = np.random.default_rng(5)
    dt = 1e-6
    for _ in range(20):
        pose = np.concatenate([rng.uniform(-0.1, 0.1, 3), rng.uniform(-0.2, 0.2, 3)])
        rates = np.concatenate([rng.uniform(-0.4, 0.4, 3), rng.uniform(-0.4, 0.4, 3)])
        rot = rotation(*pose[3:])[0]
        wx = np.array([[0, -rates[5], rates[4]], [rates[5], 0, -rates[3]],
                       [-rates[4], rates[3], 0]])
        t = np.array([pose[0], pose[1], -pose[2]])
        t_dot = np.array([rates[0], rates[1], -rates[2]])

        def lengths(sign: float) -> np.ndarray:
            r = rot @ expm(sign * dt * wx)
            return np.linalg.norm(t + sign * dt * t_dot + LEG_PLATFORM_M @ r.T - LEG_BASE_M,
                                  axis=1)
        numeric = (lengths(1.0) - lengths(-1.0)) / (2 * dt)
        assert np.abs(leg_speeds(pose, rates)[0] - numeric).max() < 1e-7


def test_leg_lengths_on_1000_random_poses_against_the_icds_table_written_out():
    """The ICD's joint table typed in again, legs by scipy's rotation, not the module's."""
    base = np.array([[0.7825, -0.1663, 0.80], [0.7825, 0.1663, 0.80], [-0.2472, 0.7608, 0.80],
                     [-0.5353, 0.5945, 0.80], [-0.5353, -0.5945, 0.80],
                     [-0.2472, -0.7608, 0.80]])
    top = np.array([[0.3680, -0.4087, 0.0], [0.3680, 0.4087, 0.0], [0.1700, 0.5231, 0.0],
                    [-0.5380, 0.1144, 0.0], [-0.5380, -0.1144, 0.0], [0.1700, -0.5231, 0.0]])
    rng = np.random.default_rng(11)
    n = 1000
    pose = np.column_stack([rng.uniform(-0.24, 0.24, (n, 2)), rng.uniform(-0.15, 0.15, n),
                            rng.uniform(-math.radians(20), math.radians(20), (n, 3))])
    rot = Rotation.from_euler("ZYX", pose[:, [5, 4, 3]]).as_matrix()  # yaw, pitch, roll
    t = np.column_stack([pose[:, 0], pose[:, 1], -pose[:, 2]])
    theirs = np.array([[np.linalg.norm(t[i] + rot[i] @ top[j] - base[j]) for j in range(6)]
                       for i in range(n)])
    assert np.abs(leg_lengths(pose) - theirs).max() < 1e-9
