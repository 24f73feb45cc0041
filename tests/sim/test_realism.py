"""Realism switches (seeded, off by default): remnant, variability, Coulomb friction."""

from __future__ import annotations

import numpy as np

from sim_hw.model.linear import OUTPUTS, PhysicalSetup
from sim_hw.model.params import RealismParams, RigPhysics
from sim_hw.platform import PlatformState
from sim_hw.rig import FaultRequest, SimRig, SimRigConfig


def rig_with(setup: str, seed: int = 0, **realism) -> SimRig:
    config = SimRigConfig(physics=RigPhysics(realism=RealismParams(**realism)), seed=seed)
    return SimRig(config, None, PhysicalSetup.for_test(setup))


def grip_torque_series(rig: SimRig, seconds: float) -> np.ndarray:
    out = []
    for _ in range(int(seconds * 10)):
        rig.advance(51)
        rig.take_frames()
        out.append(rig.plant.model.c[OUTPUTS.index("grip_torque_nm")] @ rig.plant.x)
    return np.array(out)


def test_remnant_adds_low_frequency_grip_torque_only_with_the_hand_on():
    quiet = grip_torque_series(rig_with("bdft"), 20)
    noisy = grip_torque_series(rig_with("bdft", remnant_torque_nm=0.05), 20)
    assert np.std(quiet) < 1e-6 and np.std(noisy) > 1e-3
    off = grip_torque_series(rig_with("cd", remnant_torque_nm=0.05), 5)
    assert np.std(off) < 1e-6


def test_variability_draws_new_gains_per_hand_placement_and_is_seeded():
    def gains(seed):
        rig = rig_with("cd", seed=seed, variability=0.2)
        drawn = []
        for _ in range(3):
            rig.set_setup(hand_on_grip=True)
            drawn.append(rig.pilot.k_a_n_per_m)
            rig.set_setup(hand_on_grip=False)
        return drawn
    a, b = gains(1), gains(1)
    assert a == b and len(set(a)) == 3
    nominal = RigPhysics().pilot.k_a_n_per_m
    assert all(0.4 * nominal < g < 2.5 * nominal for g in a)
    rig = rig_with("cd")
    rig.set_setup(hand_on_grip=True)
    assert rig.pilot == RigPhysics().pilot


def test_coulomb_friction_holds_the_lever_against_a_small_torque():
    def swing(friction):
        rig = rig_with("cd", coulomb_friction_nm=friction)
        rig.shaker.on_heartbeat(0)
        rig.shaker.command(1, 0, estop=False, attached=True)
        theta = []
        for i in range(20):
            rig.shaker.on_heartbeat(rig.k)
            t = (rig.k + np.arange(51)) / rig.fs_hz
            for j in range(0, 51, 3):
                mv = np.rint(20 * np.sin(2 * np.pi * 2.0 * t[j:j + 3])).astype(int)
                rig.shaker.write_drive(rig.k + j, tuple(mv))
            rig.advance(51)
            rig.take_frames()
            theta.append(rig.last_outputs[OUTPUTS.index("theta_rad")])
        return np.ptp(theta)
    free, stuck = swing(0.0), swing(0.5)
    assert free > 1e-4 and stuck < 0.2 * free


def test_platform_fault_injection_parks():
    rig = rig_with("bdft")
    rig.inject(FaultRequest(kind="platform"))
    assert rig.platform.state == PlatformState.FAULT
    assert "fault" in rig.platform.statustexts[-1]
