"""Continuous-time state-space models of the rig in each physical set-up.

Degrees of freedom (all positive up, torques on the lever in the +θ sense):

- platform heave ``z`` (position servo of bandwidth ω_p, damping ζ_p, with velocity and
  acceleration feed-forward); the seat acceleration is ``a = z''``, plus what the other five
  axes add at the seat (an input, computed from their motion by :mod:`sim_hw.model.cockpit`);
- torso ``u`` relative to the seat: ``m_t (u'' + a) + c_t u' + k_t u = F_arm``;
- lever rotation ``θ`` from θ0 (absent when the pin locks it);
- the arm between shoulder and hand, ``F_arm = Z_a(s)·(L_e θ − u)`` with
  ``Z_a = k_a + b_a s + (k_p + k_v s) e^{−sτ}/(1 + t_r s)``, the delay as a Padé approximant.

The pilot's torque on the lever (what the grip load cell measures, hand inertia included) is
``T_pilot = −L_e (m_a (L_e θ'' + a) + F_arm) + T_rem``; the stinger force the load cell sees is
``F = Bl G V − m_s (r θ'' + a) − c_s r θ' − k_s r θ`` (armature riding on the crank). The lever:
``J θ'' + c θ' + K θ = −S cos θ0 · a + r F + T_pilot + T_ext``. The other axes (science.md §9)
enter as the extra specific force along the lever's +θ at the pivot, ``Δf⊥``, and the angular
acceleration about its axis, ``α``: ``−(S + m_a d)·Δf⊥ − (J + m_a d²)·α`` (``d`` the lever's
length), the hand's part in ``T_pilot``.

The sensed channels (lever angle, stinger force, seat acceleration, grip torque) pass through
the DAQ's anti-alias filter, a 2nd-order Butterworth low-pass, before they are sampled: without
it, the kinks of a linearly interpolated platform command alias back into the band (0.2 % of
H_BDFT). Every FRF is a ratio of two sensed channels, so the common filter cancels in it.

Each model is built from linear expressions over (states, inputs), so that every equation above
appears once, in the form written here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_hw.model.params import RigPhysics

__all__ = ["INPUTS", "OUTPUTS", "TEST_SETUPS", "ContinuousModel", "PhysicalSetup", "build_model",
           "pade_delay"]

#: Model inputs, in order.
INPUTS: tuple[str, ...] = (
    "drive_v",  # amplifier input voltage actually played, V
    "heave_ref_m",  # platform setpoint (interpolated), m
    "heave_vel_ref_m_s",
    "heave_acc_ref_m_s2",
    "remnant_nm",  # pilot's voluntary torque noise through the grip, N m
    "external_nm",  # any other torque on the lever (Coulomb friction), N m
    # the platform's other axes (science.md §9), beyond what heave alone does:
    "pivot_perp_extra_m_s2",  # specific force at the pivot along the lever's +θ, minus cos θ0·a
    "pitch_accel_rad_s2",  # angular acceleration about the pivot's (lateral) axis
    "seat_up_extra_m_s2",  # the seat's vertical specific force, minus the heave acceleration
)

#: Model outputs, in order.
OUTPUTS: tuple[str, ...] = (
    "theta_rad",  # θ_cd, lever angle from θ0
    "theta_rate_rad_s",
    "stinger_force_n",
    "seat_accel_m_s2",
    "grip_torque_nm",  # torque of the pilot on the lever about the pivot
    "coil_current_a",
    "heave_m",
    "heave_vel_m_s",
)


#: Outputs a sensor samples through the DAQ's anti-alias filter.
_SENSED = ("theta_rad", "stinger_force_n", "seat_accel_m_s2", "grip_torque_nm")


@dataclass(frozen=True)
class PhysicalSetup:
    """Physical configuration of the rig (what a person changes by hand)."""

    hand_on_grip: bool = False
    lever_locked: bool = False
    shaker_attached: bool = True

    @classmethod
    def for_test(cls, test: str) -> PhysicalSetup:
        """The set-up in which science.md §2 measures ``test``'s FRF (:data:`TEST_SETUPS`)."""
        try:
            return TEST_SETUPS[test.lower()]
        except KeyError:
            raise ValueError(f"unknown test {test!r}; expected one of {list(TEST_SETUPS)}") from None


#: The rig's set-up for each of science.md's tests: the physics the exact FRFs are defined in.
#: The test definitions (``protocols/definitions/*.toml``) say the same as the operator's set-up,
#: and tests/protocols/test_definitions.py holds the two equal.
TEST_SETUPS: dict[str, PhysicalSetup] = {
    "cd": PhysicalSetup(hand_on_grip=False, lever_locked=False, shaker_attached=True),
    "fdft": PhysicalSetup(hand_on_grip=True, lever_locked=False, shaker_attached=True),
    "b2fol": PhysicalSetup(hand_on_grip=True, lever_locked=True, shaker_attached=False),
    "bdft": PhysicalSetup(hand_on_grip=True, lever_locked=False, shaker_attached=False),
    "fdbt": PhysicalSetup(hand_on_grip=True, lever_locked=False, shaker_attached=True),
}


@dataclass(frozen=True)
class ContinuousModel:
    """``x' = A x + B u``, ``y = C x + D u`` with named states, inputs and outputs."""

    a: NDArray[np.float64]
    b: NDArray[np.float64]
    c: NDArray[np.float64]
    d: NDArray[np.float64]
    states: tuple[str, ...]
    setup: PhysicalSetup

    def output_index(self, name: str) -> int:
        return OUTPUTS.index(name)

    def frequency_response(self, freq_hz: NDArray[np.float64]) -> NDArray[np.complex128]:
        """``C (sI − A)⁻¹ B + D`` at ``s = j2πf``, shape (frequencies, outputs, inputs)."""
        s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
        n = self.a.shape[0]
        eye = np.eye(n)
        resolvent = np.linalg.solve(s[:, None, None] * eye - self.a, self.b)
        return self.c @ resolvent + self.d


def pade_delay(tau_s: float, order: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Padé approximant of ``e^{−sτ}`` as (numerator, denominator), highest power first."""
    if tau_s == 0:
        return np.array([1.0]), np.array([1.0])
    k = np.arange(order + 1)
    coef = np.array(
        [
            math.factorial(2 * order - i) * math.factorial(order)
            / (math.factorial(2 * order) * math.factorial(i) * math.factorial(order - i))
            for i in k
        ]
    ) * tau_s**k
    num = coef * (-1.0) ** k
    return num[::-1].copy(), coef[::-1].copy()


def controllable_canonical(num: NDArray[np.float64], den: NDArray[np.float64]
                           ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """``(A, B, C, D)`` of ``num(s)/den(s)`` (highest power first, ``deg num ≤ deg den``) in
    controllable canonical form: first row of ``A`` is ``−den[1:]/den[0]``, ``B = e₁``, the
    same realisation as ``scipy.signal.tf2ss``, whose module costs ≈ 1 s to import."""
    den = np.trim_zeros(np.asarray(den, dtype=float), "f")
    num = np.asarray(num, dtype=float)
    if den.size == 0:
        raise ValueError("denominator polynomial is zero")
    num, den = num / den[0], den / den[0]
    nonzero = np.flatnonzero(np.abs(num) > 1e-14)
    num = num[nonzero[0]:] if nonzero.size else num[-1:]
    n = den.size - 1  # states
    if num.size > n + 1:
        raise ValueError(f"improper transfer function: numerator degree {num.size - 1} "
                         f"above denominator degree {n}")
    num = np.concatenate([np.zeros(n + 1 - num.size), num])
    d = np.array([[num[0]]])
    if n == 0:
        return np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), d
    a = np.vstack([-den[1:], np.eye(n - 1, n)])
    b = np.eye(n, 1)
    c = (num[1:] - num[0] * den[1:])[None, :]
    return a, b, c, d


class _Lin:
    """A linear expression ``cx·x + cu·u`` over the model's states and inputs."""

    __slots__ = ("cx", "cu")

    def __init__(self, cx: NDArray[np.float64], cu: NDArray[np.float64]) -> None:
        self.cx, self.cu = cx, cu

    def __add__(self, other: _Lin) -> _Lin:
        return _Lin(self.cx + other.cx, self.cu + other.cu)

    def __sub__(self, other: _Lin) -> _Lin:
        return _Lin(self.cx - other.cx, self.cu - other.cu)

    def __mul__(self, k: float) -> _Lin:
        return _Lin(self.cx * k, self.cu * k)

    __rmul__ = __mul__

    def __neg__(self) -> _Lin:
        return _Lin(-self.cx, -self.cu)


class _Builder:
    def __init__(self, states: list[str]) -> None:
        self.states = states
        self.nx, self.nu = len(states), len(INPUTS)

    def zero(self) -> _Lin:
        return _Lin(np.zeros(self.nx), np.zeros(self.nu))

    def x(self, name: str) -> _Lin:
        e = self.zero()
        e.cx[self.states.index(name)] = 1.0
        return e

    def u(self, name: str) -> _Lin:
        e = self.zero()
        e.cu[INPUTS.index(name)] = 1.0
        return e


def build_model(physics: RigPhysics, setup: PhysicalSetup, pilot=None) -> ContinuousModel:
    """State-space model of the rig in ``setup`` (see the module docstring).

    ``pilot`` overrides ``physics.pilot`` (per-test variability scales a copy of it).
    """
    lev, shk, plat = physics.lever, physics.shaker, physics.platform
    pil = pilot if pilot is not None else physics.pilot
    le = physics.grip_arm_m
    r = shk.r_crank_m
    hand, free, attached = setup.hand_on_grip, not setup.lever_locked, setup.shaker_attached

    # reflex path (k_p + k_v s) e^{-sτ} / (1 + t_r s) as its own state-space block
    pn, pd = pade_delay(pil.tau_s, physics.reflex_pade_order)
    num = np.polymul([pil.k_v_ns_per_m, pil.k_p_n_per_m], pn)
    den = np.polymul([pil.reflex_lag_s, 1.0], pd)
    ar = br = cr = dr = None
    if hand and np.any(num):
        ar, br, cr, dr = controllable_canonical(num, den)
    n_reflex = 0 if ar is None else ar.shape[0]

    states = ["heave", "heave_vel", "torso", "torso_vel"]
    if free:
        states += ["theta", "theta_rate"]
    states += [f"reflex{i}" for i in range(n_reflex)]
    states += [f"aa_{name}{suffix}" for name in _SENSED for suffix in ("", "_rate")]
    m = _Builder(states)

    wp = 2.0 * math.pi * plat.bandwidth_hz
    z, vz = m.x("heave"), m.x("heave_vel")
    accel = (
        wp**2 * (m.u("heave_ref_m") - z)
        + 2.0 * plat.zeta * wp * (m.u("heave_vel_ref_m_s") - vz)
        + m.u("heave_acc_ref_m_s2")
    )
    seat_up = accel + m.u("seat_up_extra_m_s2")
    perp_extra, alpha = m.u("pivot_perp_extra_m_s2"), m.u("pitch_accel_rad_s2")
    d = lev.length_m
    u, du = m.x("torso"), m.x("torso_vel")
    th = m.x("theta") if free else m.zero()
    dth = m.x("theta_rate") if free else m.zero()
    drive_force = shk.bl_n_per_a * shk.amp_gain_a_per_v * m.u("drive_v")

    # arm force, all terms but the hand's own inertia
    f_arm = m.zero()
    reflex_rows: list[_Lin] = []
    if hand:
        e, de = le * th - u, le * dth - du
        f_arm = pil.k_a_n_per_m * e + pil.b_a_ns_per_m * de
        if n_reflex:
            xr = [m.x(f"reflex{i}") for i in range(n_reflex)]
            for i in range(n_reflex):
                row = m.zero()
                for j in range(n_reflex):
                    row = row + ar[i, j] * xr[j]
                reflex_rows.append(row + br[i, 0] * e)
            out = m.zero()
            for j in range(n_reflex):
                out = out + cr[0, j] * xr[j]
            f_arm = f_arm + out + dr[0, 0] * e

    m_hand = pil.m_a_kg if hand else 0.0
    m_arm = shk.armature_mass_kg if attached else 0.0
    # every θ''-free part of the lever's torque balance; θ'' then follows from the inertia
    torque_rest = (
        -lev.damping_nms_per_rad * dth
        - lev.k_net_nm_per_rad * th
        - lev.s_kgm * math.cos(lev.theta0_rad) * accel
        + m.u("external_nm")
        - lev.s_kgm * perp_extra
        - lev.j_pivot_kgm2 * alpha
    )
    stinger_rest = m.zero()
    if attached:
        stinger_rest = (
            drive_force
            - m_arm * accel
            - shk.suspension_c_ns_per_m * r * dth
            - shk.suspension_k_n_per_m * r * th
        )
    pilot_rest = m.u("remnant_nm") if hand else m.zero()
    if hand:
        pilot_rest = pilot_rest - le * (m_hand * accel + f_arm) \
            - m_hand * d * perp_extra - m_hand * d**2 * alpha
    if free:
        j_eff = lev.j_pivot_kgm2 + m_hand * le**2 + m_arm * r**2
        ddth = (1.0 / j_eff) * (torque_rest + r * stinger_rest + pilot_rest)
    else:
        ddth = m.zero()
    stinger = stinger_rest - m_arm * r * ddth if attached else m.zero()
    grip = pilot_rest - le * m_hand * le * ddth if hand else m.zero()
    ddu = (1.0 / pil.m_t_kg) * (f_arm - pil.c_t_ns_per_m * du - pil.k_t_n_per_m * u) - seat_up

    derivs = {"heave": vz, "heave_vel": accel, "torso": du, "torso_vel": ddu}
    if free:
        derivs |= {"theta": dth, "theta_rate": ddth}
    derivs |= {f"reflex{i}": row for i, row in enumerate(reflex_rows)}
    outputs = {
        "theta_rad": th,
        "theta_rate_rad_s": dth,
        "stinger_force_n": stinger,
        "seat_accel_m_s2": seat_up,
        "grip_torque_nm": grip,
        "coil_current_a": shk.amp_gain_a_per_v * m.u("drive_v"),
        "heave_m": z,
        "heave_vel_m_s": vz,
    }
    # the DAQ's anti-alias filter (2nd-order Butterworth) on every sampled sensor channel
    wa = 2.0 * math.pi * physics.daq_antialias_hz
    for name in _SENSED:
        w, dw = m.x(f"aa_{name}"), m.x(f"aa_{name}_rate")
        derivs[f"aa_{name}"] = dw
        derivs[f"aa_{name}_rate"] = wa**2 * (outputs[name] - w) - math.sqrt(2.0) * wa * dw
        outputs[name] = w
    a = np.array([derivs[s].cx for s in states])
    b = np.array([derivs[s].cu for s in states])
    c = np.array([outputs[o].cx for o in OUTPUTS])
    d = np.array([outputs[o].cu for o in OUTPUTS])
    return ContinuousModel(a, b, c, d, tuple(states), setup)
