"""A pilot's arm driven by Hill-type muscles (the paper's eq. 8–9), and its linearisation at the
grip: the first part of a nonlinear simulated pilot (issue 43; not yet in the simulated rig).

**Muscle** (Pennestrì et al. 2007, J. Biomech. 40: the curves MBDyn's ``module-muscles``
implements as ``muscle pennestri``), with ``x = l/l₀`` and ``v = l̇/V₀`` (lengthening > 0)::

    f_m = f₀ (f₁(x) f₂(v) a + f₃(x))
    f₁(x) = exp((x − 0.95)² − 40 (x − 0.95)⁴)              active force–length
    f₂(v) = 1.6 − 1.6 exp(0.1/(v − 1)² − 1.1/(v − 1)⁴)     force–velocity (v < 1)
    f₃(x) = 1.3 atan(0.1 (x − 0.22)¹⁰)                    passive force–length

**Activation** (eq. 9): ``a = clip(a₀ + a_r + a_TLAMS, 0, 1)`` with the reflex
``a_r = k_p (x − x_hold) + k_d v`` (delayed by §5's τ in a simulation; quasi-static here),
``a₀`` the activation that holds the posture at θ0 with the least effort, and ``a_TLAMS`` a
co-contraction of antagonists that adds no joint torque at the hold ("torque-less activation
modes") but stiffens the limb.

**Arm.** Two links in the lever's plane, the shoulder on the torso: upper arm and forearm
lengths 0.186 H and 0.146 H + half the hand (Winter's segment fractions of the height H),
segment masses by de Leva's fractions (science.md §5). Six muscles, constant moment arms: the
shoulder's flexor and extensor, the elbow's, and a biarticular pair (biceps and triceps long
heads). Their maximal forces, optimal lengths and moment arms are of the order the two-joint
arm models of the literature use (e.g. Kistemaker, Van Soest & Bobbert 2006, J. Neurophysiol.
95; Lemay & Crago 1996, IEEE Trans. Rehab. Eng. 4): :data:`DEFAULT_MUSCLES`. Each muscle is at
its optimal length (x = 1) in the hold.

**At the grip.** The hand moves along the grip's path, vertical at the reference posture. The
arm's force against a small vertical displacement δ and rate δ̇ of the hand, from a numerical
Jacobian of the muscles' joint torques mapped through the arm's kinematics, gives §5's
impedance terms: ``k_a`` and ``b_a`` with the reflex off, ``k_p`` and ``k_v`` the reflex's own
share. :func:`calibrate` chooses, per task, the co-contraction and the reflex gains that give
§5's ``k_a``, ``k_p`` and ``k_v``; ``b_a`` then follows from the force–velocity curve (it is
reported, not tuned).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field
from scipy import optimize

__all__ = ["ArmHold", "DEFAULT_MUSCLES", "HillArm", "Muscle", "f1_force_length",
           "f2_force_velocity", "f3_passive", "muscle_force"]


def f1_force_length(x: ArrayLike) -> NDArray[np.float64]:
    """Active force–length curve f₁ at normalised length ``x = l/l₀``."""
    d = np.asarray(x, dtype=float) - 0.95
    return np.exp(d**2 - 40.0 * d**4)


def f2_force_velocity(v: ArrayLike) -> NDArray[np.float64]:
    """Force–velocity curve f₂ at normalised velocity ``v = l̇/V₀`` (lengthening > 0,
    v < 1)."""
    w = np.asarray(v, dtype=float) - 1.0
    return 1.6 - 1.6 * np.exp(0.1 / w**2 - 1.1 / w**4)


def f3_passive(x: ArrayLike) -> NDArray[np.float64]:
    """Passive force–length curve f₃ at normalised length ``x``."""
    return 1.3 * np.arctan(0.1 * (np.asarray(x, dtype=float) - 0.22) ** 10)


def muscle_force(f0_n: ArrayLike, x: ArrayLike, v: ArrayLike, a: ArrayLike
                 ) -> NDArray[np.float64]:
    """Eq. 8: the tension of muscles of maximal force ``f0_n`` (N) at normalised length ``x``,
    velocity ``v`` and activation ``a`` (taken as given: clamp it first)."""
    return np.asarray(f0_n, dtype=float) * (f1_force_length(x) * f2_force_velocity(v)
                                            * np.asarray(a, dtype=float) + f3_passive(x))


class Muscle(BaseModel):
    """One muscle: maximal isometric force, optimal length, maximal velocity and its moment
    arms about the shoulder and the elbow (m; positive: it flexes the joint)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    f0_n: float = Field(gt=0, description="maximal isometric force, N")
    l0_m: float = Field(gt=0, description="optimal fibre length, m")
    v0_m_s: float = Field(gt=0, description="velocity normalising v (≈ 10 l₀/s), m/s")
    r_shoulder_m: float = Field(description="moment arm about the shoulder, m")
    r_elbow_m: float = Field(description="moment arm about the elbow, m")


#: The arm's six muscles (see the module docstring for where the values come from).
DEFAULT_MUSCLES: tuple[Muscle, ...] = (
    Muscle(name="shoulder flexor (anterior deltoid)", f0_n=800.0, l0_m=0.12, v0_m_s=1.2,
           r_shoulder_m=0.04, r_elbow_m=0.0),
    Muscle(name="shoulder extensor (posterior deltoid)", f0_n=800.0, l0_m=0.12, v0_m_s=1.2,
           r_shoulder_m=-0.04, r_elbow_m=0.0),
    Muscle(name="elbow flexor (brachialis)", f0_n=1000.0, l0_m=0.10, v0_m_s=1.0,
           r_shoulder_m=0.0, r_elbow_m=0.025),
    Muscle(name="elbow extensor (triceps lateral head)", f0_n=1000.0, l0_m=0.10, v0_m_s=1.0,
           r_shoulder_m=0.0, r_elbow_m=-0.025),
    Muscle(name="biarticular flexor (biceps)", f0_n=600.0, l0_m=0.14, v0_m_s=1.4,
           r_shoulder_m=0.03, r_elbow_m=0.03),
    Muscle(name="biarticular extensor (triceps long head)", f0_n=600.0, l0_m=0.14,
           v0_m_s=1.4, r_shoulder_m=-0.03, r_elbow_m=-0.03),
)
#: antagonist pairs (flexor, extensor) whose balanced co-contraction is a TLAMS
_PAIRS = ((0, 1), (2, 3), (4, 5))
_G = 9.81


@dataclass(frozen=True)
class ArmHold:
    """The arm holding the grip: joint angles (rad), each muscle's activation without
    co-contraction ``a0`` and the torque-less co-contraction mode ``tlams`` (per unit)."""

    q_rad: NDArray[np.float64]
    a0: NDArray[np.float64]
    tlams: NDArray[np.float64]


class HillArm:
    """The two-link arm of ``height_m`` and ``mass_kg`` whose hand is at ``hand_m`` (x
    forward, y up, from the shoulder) — see the module docstring."""

    def __init__(self, height_m: float, mass_kg: float, hand_m: tuple[float, float],
                 muscles: tuple[Muscle, ...] = DEFAULT_MUSCLES, *, female: bool = False
                 ) -> None:
        self.muscles = muscles
        self.l1_m = 0.186 * height_m
        self.l2_m = (0.146 + 0.108 / 2) * height_m
        fractions = (0.0255, 0.0138) if female else (0.0271, 0.0162)
        self.m1_kg, self.m2_kg = (f * mass_kg for f in fractions)
        self.r = np.array([[m.r_shoulder_m, m.r_elbow_m] for m in muscles])  # (muscles, 2)
        self.f0 = np.array([m.f0_n for m in muscles])
        self.l0 = np.array([m.l0_m for m in muscles])
        self.v0 = np.array([m.v0_m_s for m in muscles])
        self.hand = np.asarray(hand_m, dtype=float)
        self.q_hold = self._inverse_kinematics(self.hand)

    # -- kinematics ---------------------------------------------------------------------

    def _inverse_kinematics(self, p: NDArray) -> NDArray:
        d = float(np.hypot(*p))
        if not abs(self.l1_m - self.l2_m) < d < self.l1_m + self.l2_m:
            raise ValueError(f"the grip at {d:.3f} m from the shoulder is out of the arm's "
                             f"reach ({self.l1_m + self.l2_m:.3f} m)")
        c2 = (d**2 - self.l1_m**2 - self.l2_m**2) / (2 * self.l1_m * self.l2_m)
        q2 = math.acos(c2)  # elbow flexed (the forearm below the line shoulder–hand)
        q1 = math.atan2(p[1], p[0]) - math.atan2(self.l2_m * math.sin(q2),
                                                 self.l1_m + self.l2_m * math.cos(q2))
        return np.array([q1, q2])

    def hand_position(self, q: NDArray) -> NDArray:
        q1, q12 = q[0], q[0] + q[1]
        return np.array([self.l1_m * math.cos(q1) + self.l2_m * math.cos(q12),
                         self.l1_m * math.sin(q1) + self.l2_m * math.sin(q12)])

    def jacobian(self, q: NDArray) -> NDArray:
        """∂(hand x, y)/∂(q1, q2)."""
        q1, q12 = q[0], q[0] + q[1]
        return np.array([
            [-self.l1_m * math.sin(q1) - self.l2_m * math.sin(q12), -self.l2_m * math.sin(q12)],
            [self.l1_m * math.cos(q1) + self.l2_m * math.cos(q12), self.l2_m * math.cos(q12)]])

    def gravity_torque(self, q: NDArray) -> NDArray:
        """Joint torques of the segments' weights (centres at 0.436 and 0.682 of their
        lengths from the proximal joint, after Winter), N m."""
        q1, q12 = q[0], q[0] + q[1]
        c1, c2 = 0.436 * self.l1_m, 0.682 * self.l2_m
        t2 = -self.m2_kg * _G * c2 * math.cos(q12)
        t1 = -self.m1_kg * _G * c1 * math.cos(q1) \
            - self.m2_kg * _G * (self.l1_m * math.cos(q1)) + t2
        return np.array([t1, t2])

    # -- muscles ------------------------------------------------------------------------

    def stretch(self, q: NDArray, qd: NDArray) -> tuple[NDArray, NDArray]:
        """Each muscle's ``x`` and ``v`` at joint angles ``q`` and rates ``qd``: optimal
        length at the hold, shortening as the joints it flexes flex."""
        dl = -self.r @ (np.asarray(q) - self.q_hold)
        return 1.0 + dl / self.l0, -(self.r @ np.asarray(qd)) / self.v0

    def muscle_torque(self, q: NDArray, qd: NDArray, a_base: NDArray,
                      k_p: float = 0.0, k_d: float = 0.0) -> NDArray:
        """Joint torques of the muscles (eq. 8) with activations ``a_base`` plus the reflex
        (eq. 9, gains ``k_p``, ``k_d`` on x and v), clamped to [0, 1]."""
        x, v = self.stretch(q, qd)
        a = np.clip(a_base + k_p * (x - 1.0) + k_d * v, 0.0, 1.0)
        return self.r.T @ muscle_force(self.f0, x, v, a)

    def hold(self, grip_force_n: tuple[float, float] = (0.0, 0.0)) -> ArmHold:
        """The least-effort activations that hold the hand still at the grip against gravity
        and ``grip_force_n`` (the force the grip applies to the hand, N), and the TLAMS.
        ``ValueError`` when no activation in [0, 1] holds it."""
        q = self.q_hold
        gain = self.f0 * f1_force_length(1.0) * f2_force_velocity(0.0)  # N per activation
        passive = self.r.T @ (self.f0 * f3_passive(np.ones(len(self.muscles))))
        need = -(self.gravity_torque(q) + self.jacobian(q).T @ np.asarray(grip_force_n)
                 + passive)
        lsq = optimize.lsq_linear(np.vstack([self.r.T * gain, 1e-3 * np.eye(len(gain))]),
                                  np.concatenate([need, np.zeros(len(gain))]),
                                  bounds=(0.0, 1.0))
        residual = self.r.T @ (gain * lsq.x) - need
        if np.abs(residual).max() > 1e-6 * max(1.0, np.abs(need).max()):
            raise ValueError(f"no activation in [0, 1] holds the grip: joint torques "
                             f"{need.round(2).tolist()} N m needed, "
                             f"{residual.round(2).tolist()} N m short")
        # torque-less: each antagonist pair balanced, flexor's activation 1 per unit
        tlams = np.zeros(len(gain))
        for flexor, extensor in _PAIRS:
            f_arm, e_arm = self.r[flexor], self.r[extensor]
            j = int(np.argmax(np.abs(f_arm)))
            tlams[flexor] = 1.0
            tlams[extensor] = gain[flexor] * f_arm[j] / (-gain[extensor] * e_arm[j])
        return ArmHold(q, lsq.x, tlams)

    # -- at the grip --------------------------------------------------------------------

    def grip_impedance(self, hold: ArmHold, cocontraction: float, k_p: float = 0.0,
                       k_d: float = 0.0, step_m: float = 1e-6) -> dict[str, float]:
        """The arm's vertical force against the hand's vertical displacement and velocity at
        the hold (numerical Jacobian, central differences): stiffness N/m and damping
        N s/m, intrinsic (reflex off) and the reflex's own share."""
        a = hold.a0 + cocontraction * hold.tlams
        jac = self.jacobian(hold.q_rad)
        dq = np.linalg.solve(jac, np.array([0.0, 1.0]))  # joint motion per m of hand rise

        def vertical_force(delta: float, rate: float, kp: float, kd: float) -> float:
            q = hold.q_rad + dq * delta
            tau = self.muscle_torque(q, dq * rate, a, kp, kd) + self.gravity_torque(q)
            # the force the hand exerts on the grip: joint torques through J^-T
            return float(np.linalg.solve(self.jacobian(q).T, tau)[1])

        def slopes(kp: float, kd: float) -> tuple[float, float]:
            k = -(vertical_force(step_m, 0, kp, kd) - vertical_force(-step_m, 0, kp, kd)) \
                / (2 * step_m)
            b = -(vertical_force(0, step_m, kp, kd) - vertical_force(0, -step_m, kp, kd)) \
                / (2 * step_m)
            return k, b

        k_a, b_a = slopes(0.0, 0.0)
        k_all, b_all = slopes(k_p, k_d)
        return {"k_a_n_per_m": k_a, "b_a_ns_per_m": b_a, "k_p_n_per_m": k_all - k_a,
                "k_v_ns_per_m": b_all - b_a}

    def calibrate(self, hold: ArmHold, k_a: float, k_p: float, k_v: float
                  ) -> dict[str, float]:
        """The co-contraction and reflex gains that give the intrinsic stiffness ``k_a`` and
        the reflex's ``k_p`` and ``k_v`` at the grip; ``ValueError`` if no co-contraction
        in [0, 1] reaches ``k_a``."""
        def stiffness_gap(c: float) -> float:
            return self.grip_impedance(hold, c)["k_a_n_per_m"] - k_a

        lo, hi = 0.0, float(1.0 / max(hold.tlams.max(), 1e-12))
        if stiffness_gap(lo) > 0 or stiffness_gap(hi) < 0:
            raise ValueError(f"no co-contraction gives k_a = {k_a:g} N/m (from "
                             f"{stiffness_gap(lo) + k_a:.0f} to {stiffness_gap(hi) + k_a:.0f})")
        c = optimize.brentq(stiffness_gap, lo, hi, xtol=1e-12)
        unit = self.grip_impedance(hold, c, 1.0, 1.0)  # the reflex is linear in its gains
        return {"cocontraction": c, "k_p": k_p / unit["k_p_n_per_m"],
                "k_d": k_v / unit["k_v_ns_per_m"] if k_v else 0.0}
