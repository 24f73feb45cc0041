"""Exact FRFs of the simulated rig's continuous model: the ground truth tests compare against.

Every FRF is the ratio of two responses of the same continuous model (``C (sI−A)⁻¹ B + D``),
in the sign convention of science.md §1, FRF input always the *measured* quantity (stinger
torque, seat acceleration). The reflex delay is the model's Padé approximant, i.e. exactly what
the simulated rig integrates.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from icd.platform6 import AXES, LEVER_PIVOT_M, SEAT_REFERENCE_M
from sim_hw.model.cockpit import G_M_S2
from sim_hw.model.linear import INPUTS, OUTPUTS, PhysicalSetup, build_model
from sim_hw.model.params import PilotParams, RigPhysics

__all__ = ["FRF_NAMES", "exact_axis_frf", "exact_combined", "exact_frf", "exact_frfs"]

FRF_NAMES = ("h_cd", "h_fdft", "h_b2fol", "h_adm", "h_cdft", "h_bdft")


def _response(physics: RigPhysics, setup: PhysicalSetup, pilot: PilotParams | None,
              freq_hz: NDArray, excitation: str) -> dict[str, NDArray[np.complex128]]:
    """Every output's response to a unit drive voltage or a unit heave acceleration."""
    model = build_model(physics, setup, pilot)
    h = model.frequency_response(freq_hz)  # (f, outputs, inputs)
    if excitation == "drive":
        col = h[:, :, INPUTS.index("drive_v")]
    else:
        # a consistent setpoint (z, z', z'') of unit acceleration: z = a/s², z' = a/s
        s = 2j * np.pi * freq_hz
        col = (
            h[:, :, INPUTS.index("heave_ref_m")] / s[:, None] ** 2
            + h[:, :, INPUTS.index("heave_vel_ref_m_s")] / s[:, None]
            + h[:, :, INPUTS.index("heave_acc_ref_m_s2")]
        )
    return {name: col[:, i] for i, name in enumerate(OUTPUTS)}


def exact_frfs(
    freq_hz: ArrayLike, physics: RigPhysics = RigPhysics(), pilot: PilotParams | None = None
) -> dict[str, NDArray[np.complex128]]:
    """All six FRFs of science.md §1 on ``freq_hz`` (Hz > 0)."""
    f = np.asarray(freq_hz, dtype=float)
    if np.any(f <= 0):
        raise ValueError("exact FRFs are defined for positive frequencies only")
    r = physics.shaker.r_crank_m
    cd = _response(physics, PhysicalSetup.for_test("cd"), pilot, f, "drive")
    fdft = _response(physics, PhysicalSetup.for_test("fdft"), pilot, f, "drive")
    b2fol = _response(physics, PhysicalSetup.for_test("b2fol"), pilot, f, "heave")
    bdft = _response(physics, PhysicalSetup.for_test("bdft"), pilot, f, "heave")
    return {
        "h_cd": cd["theta_rad"] / (r * cd["stinger_force_n"]),
        "h_fdft": fdft["theta_rad"] / (r * fdft["stinger_force_n"]),
        "h_b2fol": b2fol["grip_torque_nm"] / b2fol["seat_accel_m_s2"],
        "h_adm": fdft["theta_rad"] / fdft["grip_torque_nm"],
        "h_cdft": np.full(f.shape, physics.lever.h_cdft, dtype=complex),
        "h_bdft": bdft["theta_rad"] / bdft["seat_accel_m_s2"],
    }


def exact_frf(
    test: str,
    freq_hz: ArrayLike,
    physics: RigPhysics = RigPhysics(),
    pilot: PilotParams | None = None,
) -> NDArray[np.complex128]:
    """One exact FRF: ``test`` is a test name (cd, fdft, b2fol, bdft) or an FRF name (h_adm …)."""
    key = test.lower()
    key = key if key.startswith("h_") else f"h_{key}"
    if key not in FRF_NAMES:
        raise ValueError(f"unknown FRF {test!r}; expected one of {FRF_NAMES}")
    return exact_frfs(freq_hz, physics, pilot)[key]


def exact_combined(
    freq_hz: ArrayLike, physics: RigPhysics = RigPhysics(), pilot: PilotParams | None = None
) -> dict[str, NDArray[np.complex128]]:
    """What the combined fdbt set-up (hand on the grip, lever free, stinger attached, seat
    moving) gives per line: the lever angle as ``θ = H_T·T + H_a·a`` over the *measured*
    stinger torque ``T`` and seat acceleration ``a``, solved from the model's responses to
    the drive and to the heave command. ``{"h_fdft": H_T, "h_bdft": H_a}``; the load cell at
    the crank makes them the FDFT test's H_FDFT and the bare-lever (stinger-off) H_BDFT."""
    f = np.asarray(freq_hz, dtype=float)
    if np.any(f <= 0):
        raise ValueError("exact FRFs are defined for positive frequencies only")
    r = physics.shaker.r_crank_m
    setup = PhysicalSetup(hand_on_grip=True, lever_locked=False, shaker_attached=True)
    by_drive = _response(physics, setup, pilot, f, "drive")
    by_heave = _response(physics, setup, pilot, f, "heave")
    # per line: [θ_d, θ_h] = [H_T, H_a] · [[T_d, T_h], [a_d, a_h]]
    u = np.array([[r * by_drive["stinger_force_n"], r * by_heave["stinger_force_n"]],
                  [by_drive["seat_accel_m_s2"], by_heave["seat_accel_m_s2"]]])
    y = np.array([by_drive["theta_rad"], by_heave["theta_rad"]])
    h = np.einsum("jf,fjk->kf", y, np.linalg.inv(np.moveaxis(u, -1, 0)))
    return {"h_fdft": h[0], "h_bdft": h[1]}


def _unit_input(axis: str, freq_hz: NDArray) -> tuple[NDArray, NDArray]:
    """The linearised specific force change (platform axes, FRD; rows: frequencies) at the
    pivot and at the seat for a unit FRF input along ``axis`` (science.md §9): a unit
    specific force for a translation, a unit angular acceleration for a rotation (whose
    angle is ``−1/ω²``: gravity tilts by it)."""
    i = AXES.index(axis)
    n = freq_hz.size
    if i < 3:
        e = np.zeros(3)
        e[i] = 1.0
        return np.tile(e, (n, 1)), np.tile(e, (n, 1))
    alpha = np.zeros(3)
    alpha[i - 3] = 1.0
    tilt = np.zeros((n, 3))
    angle = -1.0 / (2 * np.pi * freq_hz) ** 2
    if axis == "roll":  # right side down reads −g·sin φ along y
        tilt[:, 1] = -G_M_S2 * angle
    elif axis == "pitch":  # nose up reads +g·sin φ along x
        tilt[:, 0] = G_M_S2 * angle
    return (np.cross(alpha, LEVER_PIVOT_M) + tilt, np.cross(alpha, SEAT_REFERENCE_M) + tilt)


def exact_axis_frf(test: str, axis: str, freq_hz: ArrayLike,
                   physics: RigPhysics = RigPhysics(), pilot: PilotParams | None = None
                   ) -> NDArray[np.complex128]:
    """The exact H_BDFT (``test = "bdft"``: lever angle) or H_B2FOL (``"b2fol"``: grip
    torque) with the platform moving along ``axis`` (science.md §9), per unit of that axis's
    FRF input: the seat IMU's specific force along it for a translation (heave: the seat
    accelerometer, :func:`exact_frfs`), the angular acceleration about it for a rotation.
    The model is linearised about neutral (the cockpit's centripetal terms are second order)."""
    if axis not in AXES:
        raise ValueError(f"unknown axis {axis!r}; one of {', '.join(AXES)}")
    key = test.lower().removeprefix("h_")
    if key not in ("bdft", "b2fol"):
        raise ValueError(f"a motion FRF is bdft or b2fol, not {test!r}")
    f = np.asarray(freq_hz, dtype=float)
    if axis == "heave":
        return exact_frf(key, f, physics, pilot)
    h = build_model(physics, PhysicalSetup.for_test(key), pilot).frequency_response(f)
    out = OUTPUTS.index("theta_rad" if key == "bdft" else "grip_torque_nm")
    pivot, seat = _unit_input(axis, f)
    th0 = physics.lever.theta0_rad
    perp = np.cos(th0) * -pivot[:, 2] - np.sin(th0) * pivot[:, 0]
    alpha = np.full(f.shape, 1.0 if axis == "pitch" else 0.0)
    col = (h[:, out, INPUTS.index("pivot_perp_extra_m_s2")] * perp
           + h[:, out, INPUTS.index("pitch_accel_rad_s2")] * alpha
           + h[:, out, INPUTS.index("seat_up_extra_m_s2")] * -seat[:, 2])
    # the measured input passes the DAQ's anti-alias filter as the output does
    antialias = h[:, OUTPUTS.index("seat_accel_m_s2"), INPUTS.index("seat_up_extra_m_s2")]
    return col / antialias
