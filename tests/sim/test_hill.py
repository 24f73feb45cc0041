"""The Hill-type muscle arm (sim_hw.model.hill): Pennestrì's curves against the published
formulas written out here, the hold, the torque-less co-contraction, the linearisation at the
grip against its closed form, and refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from sim_hw.model.hill import (HillArm, Muscle, f1_force_length, f2_force_velocity,
                               f3_passive, muscle_force)


def _published(x: float, v: float) -> tuple[float, float, float]:
    """f₁, f₂, f₃ as Pennestrì et al. (2007) give them, term by term."""
    f1 = math.exp((x - 0.95) ** 2 - 40.0 * (x - 0.95) ** 4)
    f2 = 1.6 - 1.6 * math.exp(0.1 / (v - 1.0) ** 2 - 1.1 / (v - 1.0) ** 4)
    f3 = 1.3 * math.atan(0.1 * (x - 0.22) ** 10)
    return f1, f2, f3


@pytest.mark.parametrize("x", [0.6, 0.8, 1.0, 1.2])
@pytest.mark.parametrize("v", [-0.5, 0.0, 0.5])
def test_the_curves_are_the_published_formulas(x, v):
    f1, f2, f3 = _published(x, v)
    assert float(f1_force_length(x)) == pytest.approx(f1, rel=1e-12, abs=1e-15)
    assert float(f2_force_velocity(v)) == pytest.approx(f2, rel=1e-12, abs=1e-15)
    assert float(f3_passive(x)) == pytest.approx(f3, rel=1e-12, abs=1e-15)
    assert float(muscle_force(500.0, x, v, 0.3)) == pytest.approx(
        500.0 * (f1 * f2 * 0.3 + f3), rel=1e-12)


@pytest.fixture(scope="module")
def arm():
    return HillArm(1.78, 80.0, (0.40, -0.30))


def test_the_hold_balances_gravity_and_co_contraction_adds_no_torque(arm):
    hold = arm.hold()
    q, still = hold.q_rad, np.zeros(2)
    assert np.allclose(arm.hand_position(q), [0.40, -0.30], atol=1e-12)
    assert np.all((hold.a0 >= 0) & (hold.a0 <= 1))
    for c in (0.0, 0.2, 0.5):
        net = arm.muscle_torque(q, still, hold.a0 + c * hold.tlams) + arm.gravity_torque(q)
        assert np.abs(net).max() < 1e-6, (c, net)


def test_the_grips_damping_is_the_force_velocity_slope_through_the_arm(arm):
    """b at the grip: Σ rrᵀ f₀ f₁(1) f₂'(0) a / V₀ at the joints, through J⁻ᵀ … J⁻¹, with
    f₂'(0) = 1.6 e⁻¹ (−0.2 + 4.4) written out."""
    hold = arm.hold()
    c = 0.3
    a = hold.a0 + c * hold.tlams
    f2_slope = 1.6 * math.exp(-1.0) * 4.2
    joint = (arm.r.T * (arm.f0 * float(f1_force_length(1.0)) * f2_slope * a / arm.v0)) @ arm.r
    jinv = np.linalg.inv(arm.jacobian(hold.q_rad))
    b_closed = float((jinv.T @ joint @ jinv)[1, 1])
    got = arm.grip_impedance(hold, c)
    assert got["b_a_ns_per_m"] == pytest.approx(b_closed, rel=1e-5)
    assert got["k_a_n_per_m"] > 0


def test_calibration_reaches_what_the_arm_can(arm):
    hold = arm.hold()
    cal = arm.calibrate(hold, k_a=25.0, k_p=100.0, k_v=5.0)
    got = arm.grip_impedance(hold, cal["cocontraction"], cal["k_p"], cal["k_d"])
    assert got["k_a_n_per_m"] == pytest.approx(25.0, rel=1e-6)
    assert got["k_p_n_per_m"] == pytest.approx(100.0, rel=1e-6)
    assert got["k_v_ns_per_m"] == pytest.approx(5.0, rel=1e-6)
    with pytest.raises(ValueError, match="no co-contraction gives k_a = 1000 N/m"):
        arm.calibrate(hold, k_a=1000.0, k_p=600.0, k_v=15.0)  # §5's position task: see note


def test_bad_muscles_and_an_unreachable_hold_are_refused(arm):
    with pytest.raises(ValidationError, match="f0_n"):
        Muscle(name="m", f0_n=-1.0, l0_m=0.1, v0_m_s=1.0, r_shoulder_m=0.02, r_elbow_m=0.0)
    with pytest.raises(ValueError, match=r"no activation in \[0, 1\] holds the grip"):
        arm.hold(grip_force_n=(0.0, -5000.0))
    with pytest.raises(ValueError, match="out of the arm's reach"):
        HillArm(1.78, 80.0, (1.5, 0.0))
