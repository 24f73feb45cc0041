"""Physics against truth: random tests through the bus, FRFs estimated with the analysis core,
compared with the simulated rig's exact FRFs (noise on, remnant and variability off).

16 averages of 10 s keep the suite short; the 95 % regions widen accordingly. The line at
0.5 Hz of H_CD sits next to the free lever's 0.32 Hz mode and carries the Hann window's
smoothing bias (≈ 20 %), one of the ≤ 10 % of lines the criterion allows to fall outside.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink import mavutil

from analysis.frf import estimate
from sim_hw.model.exact import exact_frf
from sim_hw.model.linear import OUTPUTS, PhysicalSetup, build_model
from sim_hw.rig import SimRigConfig
from tests.sim.host import FS, ID_ACC, ID_ENC, ID_FORCE, ID_FT6A, ID_FT6B
from tests.sim.test_icd_conformance import GRIP_C

AVERAGES, RECORD_S, SETTLE_S = 16, 10.0, 16.0
THETA0 = math.radians(22.0)


def force_shaped_drive(rng, n, force_rms, setup):
    """A periodic drive whose stinger force is flat over 0.5–7.5 Hz and zero outside it.

    This is what closed-loop force control achieves; the test shapes it open loop from the
    model, so that nothing outside the band (the lever's slow mode) leaks into the estimate.
    """
    f = np.fft.rfftfreq(n, 1 / FS)
    spec = np.exp(2j * np.pi * rng.random(f.size))
    spec[(f < 0.5) | (f > 7.5)] = 0.0
    model = build_model(SimRigConfig().physics, setup)
    inside = spec != 0
    h = model.frequency_response(f[inside])[:, OUTPUTS.index("stinger_force_n"), 0]
    force = np.fft.irfft(spec, n)
    spec[inside] /= h
    drive = np.fft.irfft(spec, n)
    return drive * force_rms / np.std(force)


def heave_profile(rng, n, accel_rms):
    """Band-limited heave acceleration with its exact position and velocity (periodic)."""
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, 1 / FS)
    spec[(f < 0.5) | (f > 7.5)] = 0.0
    a = np.fft.irfft(spec, n)
    scale = accel_rms / np.std(a)
    w = 2j * np.pi * f
    w[0] = 1.0
    v = np.fft.irfft(spec / w, n) * scale
    z = np.fft.irfft(spec / w**2, n) * scale
    return z, v, a * scale


def inside_fraction(frf, truth):
    return float(np.mean(np.abs(frf.hv - truth) <= frf.ci95_radius()))


@pytest.mark.parametrize("test", ["cd", "fdft"])
def test_shaker_tests_match_exact_frf(make_sim, test):
    sim, host = make_sim(setup=PhysicalSetup.for_test(test))
    rng = np.random.default_rng(7)
    n = int((SETTLE_S + AVERAGES * RECORD_S) * FS) + 51 + 6
    host.grant(51)
    assert host.shaker_cmd(1, 1)[2] == 0
    drive = np.zeros(n)
    drive[51:] = force_shaped_drive(rng, n - 51, 4.0, PhysicalSetup.for_test(test))
    drive[51:] *= np.clip(np.arange(n - 51) / (2 * FS), 0, 1)  # 2 s fade-in
    host.start_drive(drive)
    host._drive_sent = 51
    host.grant(n)
    k0 = int(SETTLE_S * FS) + 51
    theta = host.series(ID_ENC, n)[k0:] * 2e-5 - THETA0
    torque = host.series(ID_FORCE, n)[k0:] * 0.02 * 0.1
    m = AVERAGES * int(RECORD_S * FS)
    frf = estimate(torque[:m], theta[:m], FS)
    truth = exact_frf(test, frf.freq_hz, SimRigConfig().physics)
    assert np.degrees(np.max(np.abs(theta[:m]))) < 6.0  # linear range: a few degrees
    assert inside_fraction(frf, truth) >= 0.90
    assert np.median(np.abs(frf.hv / truth - 1)) < 0.03


@pytest.mark.parametrize("test", ["b2fol", "bdft"])
def test_platform_tests_match_exact_frf(make_sim, test):
    sim, host = make_sim(setup=PhysicalSetup.for_test(test), mavlink=True)
    rng = np.random.default_rng(11)
    n_exc = int((SETTLE_S + AVERAGES * RECORD_S + 1.0) * FS)
    z, v, a = heave_profile(rng, n_exc, 0.5)
    k_on = 3 * FS
    pad = np.zeros(k_on)
    host.start_setpoints(np.r_[pad, z], np.r_[pad, v], np.r_[pad, a])
    host.grant(51)
    host.mav_command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    k0 = k_on + int(SETTLE_S * FS)
    m = AVERAGES * int(RECORD_S * FS)
    n = k0 + m + 6
    host.grant(n)
    assert [m.custom_mode for m in host.mav_of("HEARTBEAT")][-1] == 3
    accel = host.series(ID_ACC, n)[k0: k0 + m] * 1e-3
    if test == "bdft":
        out = host.series(ID_ENC, n)[k0: k0 + m] * 2e-5 - THETA0
    else:
        raw = np.vstack([host.per_sample(ID_FT6A, n), host.per_sample(ID_FT6B, n)])
        tare = raw[:, 51: FS].mean(axis=1, keepdims=True)  # hand on, seat still
        w = GRIP_C @ (raw - tare)
        out = (w[4] + 0.450 * w[0])[k0: k0 + m]
    frf = estimate(accel, out, FS)
    truth = exact_frf(test, frf.freq_hz, SimRigConfig().physics)
    assert inside_fraction(frf, truth) >= 0.90
    assert np.median(np.abs(frf.hv / truth - 1)) < 0.03
