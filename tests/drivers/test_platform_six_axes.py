"""The platform in six axes (rig-icd.md §6.1) between the host's driver and the simulated
platform: a pose checked leg by leg before anything is sent, the pose pair on the wire, the
platform's own refusal naming the leg, telemetry and the seat IMU read back."""

from __future__ import annotations

import math

import numpy as np
import pytest

import icd
from drivers.config import SafetyLimits
from drivers.platform import PlatformError, PoseProfile, check_pose_profile
from icd.platform6 import leg_lengths

FS = 512
G = 9.80665


def _raised_cosine(target: np.ndarray, seconds: float, hold_s: float, k0: int) -> PoseProfile:
    """From neutral to ``target`` (6,) by a raised cosine over ``seconds``, then held."""
    n, n_hold = int(seconds * FS), int(hold_s * FS)
    t = np.arange(n) / FS
    s = 0.5 * (1 - np.cos(np.pi * t / seconds))
    ds = 0.5 * np.pi / seconds * np.sin(np.pi * t / seconds)
    dds = 0.5 * (np.pi / seconds) ** 2 * np.cos(np.pi * t / seconds)
    shape = [np.concatenate([x, np.full(n_hold, x[-1] if i == 0 else 0.0)])
             for i, x in enumerate((s, ds, dds))]
    pose, rates, accel = (np.outer(x, target) for x in shape)
    return PoseProfile(k0, pose, rates, accel)


def _sine(axis: int, amplitude: float, freq_hz: float, seconds: float, k0: int) -> PoseProfile:
    """One axis moving as ``amplitude·sin(ωt)·w(t)`` with a smooth 1 s fade in."""
    t = np.arange(int(seconds * FS)) / FS
    w = 2 * np.pi * freq_hz
    fade = np.clip(t, 0, 1) ** 2 * (3 - 2 * np.clip(t, 0, 1))
    dfade = np.where(t < 1, 6 * t * (1 - t), 0.0)
    ddfade = np.where(t < 1, 6 - 12 * t, 0.0)
    x = amplitude * np.sin(w * t)
    dx = amplitude * w * np.cos(w * t)
    ddx = -amplitude * w * w * np.sin(w * t)
    pose, rates, accel = (np.zeros((t.size, 6)) for _ in range(3))
    pose[:, axis] = x * fade
    rates[:, axis] = dx * fade + x * dfade
    accel[:, axis] = ddx * fade + 2 * dx * dfade + x * ddfade
    return PoseProfile(k0, pose, rates, accel)


ICD_EXAMPLE = np.array([0.0, 0.0, 0.15, math.radians(20.0), 0.0, 0.0])  # heave + roll


def test_the_icd_example_is_refused_by_the_host_before_anything_is_sent():
    profile = _raised_cosine(ICD_EXAMPLE, 3.0, 0.5, k0=10_000)
    # every axis is inside its own box: only the legs say no
    assert np.all(np.abs(profile.pose[:, 2]) <= 0.15 + 1e-12)
    assert np.all(np.abs(profile.pose[:, 3]) <= math.radians(20) + 1e-12)
    with pytest.raises(PlatformError) as refused:
        check_pose_profile(profile, SafetyLimits(), FS)
    message = str(refused.value)
    assert message.startswith("pose profile: leg 6 length ") and "> 1.133 m" in message
    assert message.endswith("nothing sent")
    # the sample it names is the first whose leg 6 leaves the stroke
    t_named = float(message.split(" at ")[1].split(" s")[0])
    first = int(np.argmax(leg_lengths(profile.pose)[:, 5] > 1.133))
    assert t_named == pytest.approx((profile.k0 + first) / FS, abs=1e-3)


def test_a_pitch_and_surge_motion_streams_as_pairs_and_reads_back(connect):
    sim, rig = connect(setup="bdft")
    rig.platform.engage(rig.clock)
    k0 = rig.clock.k + 64
    pitch = _sine(4, math.radians(2.0), 1.0, 4.0, k0)
    surge = _sine(0, 0.02, 0.5, 4.0, k0)
    profile = PoseProfile(k0, pitch.pose + surge.pose, pitch.rates + surge.rates,
                          pitch.accel + surge.accel)
    check_pose_profile(profile, rig.config.limits, FS)
    sender = lambda a, b: rig.platform.send_pose_setpoints(profile, a, b + 64)  # noqa: E731
    rig.clock.add_hook(sender)
    rig.clock.advance(int(3.5 * FS))
    rig.clock.remove_hook(sender)
    platform = sim.rig.platform
    assert rig.platform.state == "engaged", rig.platform.events
    assert platform.six and not platform.statustexts[1:], platform.statustexts
    # telemetry (ATTITUDE, LOCAL_POSITION_NED) follows the profile through the 12 Hz servos
    i = rig.platform.telemetry_k - k0
    assert rig.platform.pose[4] == pytest.approx(profile.pose[i, 4], abs=math.radians(0.05))
    assert rig.platform.pose[0] == pytest.approx(profile.pose[i, 0], abs=2e-4)
    # the seat IMU: gravity tilted by the pitch along x (ICD §6.1: +g·sin φ nose up),
    # the surge's acceleration and the pitch's α × r at the seat (0.45 m above the MRP)
    frames = rig.layer.take_data(None)  # what the CAN layer kept: nothing read it yet
    k_imu, raw = (x.astype(float) if x.dtype != np.int64 else x
                  for x in frames.of(icd.IMU_ACC))
    _, rate = frames.of(icd.IMU_GYR)
    rate = rate * 1e-4
    j = k_imu - k0
    ok = (j >= 0) & (j < profile.pose.shape[0])
    expected_fx = (G * np.sin(profile.pose[j[ok], 4]) + profile.accel[j[ok], 0]
                   - 0.45 * profile.accel[j[ok], 4])
    fx = raw[ok, 0] * 1e-3
    assert np.max(np.abs(fx - expected_fx)) < 0.05 * np.max(np.abs(expected_fx))
    assert np.corrcoef(rate[ok, 1], profile.rates[j[ok], 4])[0, 1] > 0.99
    rig.platform.park(rig.clock)
    rig.clock.wait_until(lambda: rig.platform.state == "parked", 5.0)
    assert rig.platform.state == "parked"
    assert np.allclose(rig.platform.pose[[0, 1, 3, 4, 5]], 0.0, atol=1e-6)


def test_the_icd_example_sent_anyway_is_refused_by_the_platform_naming_the_leg(connect):
    sim, rig = connect(setup="bdft")
    rig.platform.engage(rig.clock)
    k0 = rig.clock.k + 64
    profile = _raised_cosine(ICD_EXAMPLE, 3.0, 0.5, k0)  # a test client: no host check
    sender = lambda a, b: rig.platform.send_pose_setpoints(profile, a, b + 64)  # noqa: E731
    rig.clock.add_hook(sender)
    rig.clock.wait_until(lambda: rig.platform.state in ("fault", "parked"), 5.0)
    rig.clock.remove_hook(sender)
    assert rig.platform.state == "fault"
    refusal = next(e for e in rig.platform.events if "refused" in e)
    assert refusal.startswith("refused: leg 6 length 1.13")
    assert "> 1.133 m" in refusal
    # the platform took nothing past the stroke: the legs it played stayed inside
    rig.clock.advance(3 * FS)
    assert max(leg_lengths(rig.platform.pose)[0]) < 1.133
    rig.platform.clear_fault(rig.clock)
    assert rig.platform.state == "parked"
