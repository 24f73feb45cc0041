"""Biodynamic feedthrough from surge and pitch on the simulated rig (science.md §9), read by
the host as a lab would: the pose pair streamed by the driver, the lever's encoder and the
seat IMU through the host's calibrated streams, H_BDFT per excited line of a periodic
multisine against the model's exact FRF for that axis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.platform import PoseProfile, check_pose_profile
from analysis.frf import backward_difference_response
from drivers.streams import Block
from sim_hw.model.exact import exact_axis_frf

FS = 512
PERIOD_N = 4 * FS  # 4 s periods: lines every 0.25 Hz
LINES = np.arange(2, 31)  # 0.5 … 7.5 Hz
SETTLE_PERIODS, PERIODS = 2, 4


def _multisine(axis: int, accel_per_line: float, k0: int) -> PoseProfile:
    """A flat-acceleration multisine on one axis (Schroeder phases), every derivative exact,
    for SETTLE_PERIODS + PERIODS + 1 periods, faded in over the first."""
    n = (SETTLE_PERIODS + PERIODS + 1) * PERIOD_N  # one more: the stream goes on while read
    t = np.arange(n) / FS
    w = 2 * np.pi * LINES * FS / PERIOD_N
    phase = -np.pi * LINES * (LINES - 1) / LINES.size
    arg = w[:, None] * t[None, :] + phase[:, None]
    a = accel_per_line
    x = (-a / w**2)[:, None] * np.sin(arg)
    dx = (-a / w)[:, None] * np.cos(arg)
    ddx = a * np.sin(arg)
    x, dx, ddx = x.sum(0), dx.sum(0), ddx.sum(0)
    T = PERIOD_N / FS  # a quintic fade over the first period: smooth to the second derivative
    s = np.clip(t / T, 0, 1)
    f, df, ddf = (s**3 * (10 - 15 * s + 6 * s**2), 30 * s**2 * (1 - s) ** 2 / T,
                  60 * s * (1 - s) * (1 - 2 * s) / T**2)
    pose, rates, accel = (np.zeros((n, 6)) for _ in range(3))
    pose[:, axis] = f * x
    rates[:, axis] = df * x + f * dx
    accel[:, axis] = ddf * x + 2 * df * dx + f * ddx
    return PoseProfile(k0, pose, rates, accel)


def _lines(signal: np.ndarray) -> np.ndarray:
    """Mean line spectrum of the acquired periods on LINES."""
    periods = signal[: PERIODS * PERIOD_N].reshape(PERIODS, PERIOD_N)
    return np.fft.rfft(periods, axis=1)[:, LINES].mean(axis=0)


@pytest.mark.parametrize("axis, accel_per_line, input_channel", [
    (0, 0.06, "imu_fx"),  # surge: the IMU's specific force along x
    (4, 0.08, "imu_ay"),  # pitch: the angular acceleration about y
], ids=["surge", "pitch"])
def test_bdft_from_surge_and_pitch_is_the_exact_frf(connect, axis, accel_per_line,
                                                    input_channel):
    sim, rig = connect(setup="bdft")
    rig.platform.engage(rig.clock)
    k0 = rig.clock.k + 32  # within the stall rule of the engage
    profile = _multisine(axis, accel_per_line, k0)
    check_pose_profile(profile, rig.config.limits, FS)  # inside the workspace, leg by leg
    sender = lambda a, b: rig.platform.send_pose_setpoints(profile, a, b + 64)  # noqa: E731
    rig.clock.add_hook(sender)
    start = k0 + SETTLE_PERIODS * PERIOD_N
    end = start + PERIODS * PERIOD_N
    theta, u = np.full(end - start, np.nan), np.full(end - start, np.nan)
    while rig.clock.k < end + FS // 2:
        rig.clock.advance(51)
        for item in rig.streams.poll():
            if not isinstance(item, Block):
                continue
            ks = item.k0 + np.arange(item.n)
            sel = (ks >= start) & (ks < end)
            theta[ks[sel] - start] = item.data["theta_cd"][sel]
            u[ks[sel] - start] = item.data[input_channel][sel]
    rig.clock.remove_hook(sender)
    assert rig.platform.state == "engaged", rig.platform.events
    assert not np.isnan(theta).any() and not np.isnan(u).any()
    freq = LINES * FS / PERIOD_N
    h = _lines(theta) / _lines(u)
    if input_channel == "imu_ay":  # the rate's backward difference made exact
        h = h * backward_difference_response(freq, FS)
    exact = exact_axis_frf("bdft", ("surge", "sway", "heave", "roll", "pitch", "yaw")[axis],
                           freq, sim.rig.config.physics, sim.rig.pilot)
    err_db = 20 * np.log10(np.abs(h / exact))
    err_deg = np.degrees(np.angle(h / exact))
    print(f"\n{input_channel}: median |error| {np.median(np.abs(err_db)):.3f} dB, "
          f"{np.median(np.abs(err_deg)):.3f}°; max {np.abs(err_db).max():.3f} dB, "
          f"{np.abs(err_deg).max():.2f}°")
    assert np.median(np.abs(err_db)) < 0.1 and np.median(np.abs(err_deg)) < 1.0
    rig.platform.park(rig.clock)
    rig.clock.wait_until(lambda: rig.platform.state == "parked", 10.0)
    assert rig.platform.state == "parked"
    assert math.isclose(rig.platform.pose[axis], 0.0, abs_tol=1e-6)
