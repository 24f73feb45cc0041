"""The simulated rig's physics: exact FRFs, biometric scaling, discretisation, set-up changes."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
from scipy import signal

from analysis.decomposition import decompose
from sim_hw.model import (
    INPUTS,
    OUTPUTS,
    DiscretePlant,
    PhysicalSetup,
    PilotParams,
    RigPhysics,
    Subject,
    build_model,
    exact_frfs,
)
from sim_hw.model.linear import controllable_canonical, pade_delay
from sim_hw.model.plant import foh

F = np.round(np.arange(0.5, 7.51, 0.1), 10)
REF_MALE = dict(sex="male", mass_kg=80.0, height_m=1.78, age_years=30)


def test_h_cd_is_the_lever_model_whatever_the_shaker_does():
    physics = RigPhysics()
    np.testing.assert_allclose(exact_frfs(F, physics)["h_cd"], physics.lever.h_cd(F), rtol=1e-10)


def test_exact_frfs_obey_the_decomposition_identities():
    e = exact_frfs(F, RigPhysics())
    d = decompose(e["h_cd"], e["h_fdft"], e["h_b2fol"], e["h_cdft"])
    np.testing.assert_allclose(d.h_bdft, e["h_bdft"], rtol=1e-9)
    np.testing.assert_allclose(d.h_adm, e["h_adm"], rtol=1e-9)
    assert e["h_adm"][0].real < 0  # negative-real at low frequency (science §1)


@pytest.mark.parametrize("task, f_peak, gain", [
    ("position", 2.9, 0.032), ("relax", 1.5, 0.056), ("force", 0.8, 0.145)])
def test_reference_male_reproduces_the_task_table(task, f_peak, gain):
    physics = RigPhysics(subject=Subject(**REF_MALE), task=task)
    f = np.arange(0.2, 8.0, 0.01)
    h = np.abs(exact_frfs(f, physics)["h_bdft"])
    assert f[np.argmax(h)] == pytest.approx(f_peak, abs=0.1)
    assert h.max() == pytest.approx(gain, rel=0.05)


def test_biometric_scaling():
    ref = PilotParams.reference(Subject(**REF_MALE), "relax")
    assert ref.m_t_kg == pytest.approx(36.4, abs=0.05)
    assert ref.k_t_n_per_m == pytest.approx(43.5e3, rel=0.01)
    assert ref.c_t_ns_per_m == pytest.approx(831, rel=0.01)
    assert ref.m_a_kg == pytest.approx(1.94)
    assert (ref.k_a_n_per_m, ref.b_a_ns_per_m) == pytest.approx((300.0, 20.0))
    paper = PilotParams.reference(Subject())  # female, 53 kg
    # m_t = 53·(0.0668 + 0.1545 + 0.1465 + 0.0255 + 0.0138 + 0.0056 + 0.0255/2)
    assert paper.m_t_kg == pytest.approx(53 * 0.42545, rel=1e-9)
    arm = (0.0255 + 0.0138 + 0.0056) * 53 / ((0.0271 + 0.0162 + 0.0061) * 80)
    assert paper.k_a_n_per_m == pytest.approx(300 * arm)
    assert Subject(age_years=70).model_dump() != Subject().model_dump()
    assert PilotParams.reference(Subject(age_years=70)) == paper  # age: documented no-op


def test_subject_spec_parsing():
    s = Subject.parse_spec("sex=male,age=40,mass_kg=90,height_m=1.85")
    assert (s.sex, s.age_years, s.mass_kg) == ("male", 40, 90)
    with pytest.raises(ValueError, match="--task"):
        Subject.parse_spec("sex=male,task=position")
    with pytest.raises(ValueError, match="key=value"):
        Subject.parse_spec("male")
    with pytest.raises(ValueError, match="mass_kg"):
        Subject.parse_spec("mass_kg=5")


def test_pade_delay_matches_the_true_delay_in_band():
    num, den = pade_delay(0.03, 4)
    s = 2j * np.pi * F
    approx = np.polyval(num, s) / np.polyval(den, s)
    np.testing.assert_allclose(approx, np.exp(-s * 0.03), atol=1e-6)


@pytest.mark.parametrize("num, den", [
    (np.polymul([80.0, 1500.0], pade_delay(0.12, 3)[0]),
     np.polymul([0.05, 1.0], pade_delay(0.12, 3)[1])),
    ([0.0, 0.0, 2.0, 1.0], [4.0, 3.0, 2.0, 1.0]),  # leading zeros, strictly proper
    ([3.0], [2.0]),  # no state
])
def test_controllable_canonical_realises_the_transfer_function(num, den):
    """``C (sI − A)⁻¹ B + D = num(s)/den(s)``, and it is scipy's realisation, bit for bit."""
    a, b, c, d = controllable_canonical(np.asarray(num), np.asarray(den))
    s = 2j * np.pi * np.array([0.1, 1.0, 7.0])
    tf = np.polyval(num, s) / np.polyval(den, s)
    ss = np.array([(c @ np.linalg.solve(si * np.eye(a.shape[0]) - a, b) + d)[0, 0] for si in s])
    np.testing.assert_allclose(ss, tf, rtol=1e-12)
    with pytest.warns(signal.BadCoefficients) if num[0] == 0 else contextlib.nullcontext():
        ref = signal.tf2ss(num, den)
    for got, want in zip((a, b, c, d), ref):
        assert got.shape == want.shape and np.array_equal(got, want)


def test_foh_step_is_exact_for_a_ramp_input():
    """First-order hold integrates a linear input exactly: compare with scipy's lsim."""
    model = build_model(RigPhysics(), PhysicalSetup.for_test("cd"))
    fs = 512.0
    t = np.arange(200) / fs
    u = np.zeros((len(INPUTS), t.size))
    u[0] = np.interp(t, [0, 0.1, 0.2, 0.39], [0, 1.0, -0.5, 0.2])
    plant = DiscretePlant(model, fs)
    y = plant.step(u)
    sys = signal.StateSpace(model.a, model.b, model.c, model.d)
    t_fine = np.arange(0, t[-1], 1 / (fs * 64))
    u_fine = np.vstack([np.interp(t_fine, t, row) for row in u])
    _, y_ref, _ = signal.lsim(sys, u_fine.T, t_fine, interp=True)
    k = OUTPUTS.index("theta_rad")
    np.testing.assert_allclose(y[k, :-1], y_ref[::64, k], atol=1e-7 * np.max(np.abs(y[k])))


def test_modal_block_stepping_equals_the_sample_loop():
    model = build_model(RigPhysics(), PhysicalSetup.for_test("fdft"))
    u = np.zeros((len(INPUTS), 3000))
    u[0] = np.random.default_rng(3).standard_normal(3000)
    modal = DiscretePlant(model, 512.0)
    loop = DiscretePlant(model, 512.0)
    loop._modal = False
    y_modal = np.hstack([modal.step(u[:, i: i + 77]) for i in range(0, 3000, 77)])
    y_loop = loop.step(u)
    scale = np.maximum(np.max(np.abs(y_loop), axis=1, keepdims=True), 1e-6)  # idle rows: 0
    assert np.max(np.abs(y_modal - y_loop) / scale) < 1e-8  # round-off × cond(eigenvectors)


def test_reconfiguration_keeps_shared_states():
    physics = RigPhysics()
    plant = DiscretePlant(build_model(physics, PhysicalSetup.for_test("fdft")), 512.0)
    u = np.zeros((len(INPUTS), 512))
    u[0] = 0.3
    plant.step(u)
    theta = plant.x[plant.model.states.index("theta")]
    free = plant.reconfigured(build_model(physics, PhysicalSetup(False, False, True)))
    assert free.x[free.model.states.index("theta")] == theta
    locked = plant.reconfigured(build_model(physics, PhysicalSetup.for_test("b2fol")))
    assert "theta" not in locked.model.states
    np.testing.assert_array_equal(locked.x[:4], plant.x[:4])  # platform and torso carry over


def test_foh_matrices():
    a = np.array([[0.0, 1.0], [-4.0, -0.4]])
    b = np.array([[0.0], [1.0]])
    phi, g0, g1 = foh(a, b, 0.01)
    # a constant input: Γ0 + Γ1 equals the zero-order-hold input matrix
    zoh = signal.cont2discrete((a, b, np.eye(2), np.zeros((2, 1))), 0.01, method="zoh")
    np.testing.assert_allclose(phi, zoh[0], rtol=1e-12)
    np.testing.assert_allclose(g0 + g1, zoh[1], rtol=1e-10)


def test_the_pilot_drifts_within_a_run_as_a_seeded_slow_walk():
    from sim_hw.model.params import RealismParams
    from sim_hw.rig import SimRig, SimRigConfig

    def walk(seed: int, drift: float) -> np.ndarray:
        physics = RigPhysics(realism=RealismParams(drift=drift, drift_time_s=60.0))
        rig = SimRig(SimRigConfig(physics=physics, seed=seed))
        rig.set_setup(hand_on_grip=True, lever_locked=False, shaker_attached=True, task="force")
        start = rig.pilot
        rig.advance(int(rig.fs_hz * 300))
        assert rig.drift_log[0] == (0, start)
        return np.array([[np.log(getattr(p, n) / getattr(start, n))
                          for n in ("k_a_n_per_m", "b_a_ns_per_m")] for _, p in rig.drift_log])

    a = walk(5, 0.2)
    assert a.shape == (60, 2)  # the hand-on, then a step every 5 s of rig time (5 … 295 s)
    np.testing.assert_array_equal(a, walk(5, 0.2))  # seeded
    assert not np.array_equal(a, walk(6, 0.2))
    # an Ornstein–Uhlenbeck walk: slow (neighbouring steps close), spread about σ
    steps = np.diff(a, axis=0)
    assert np.std(steps) < 0.2 * np.sqrt(2 * 5 / 60) * 1.5
    assert 0.05 < np.std(a) < 0.4
    assert np.all(walk(5, 0.0) == 0)  # no drift: the pilot stays the test's draw
