"""Exact FRFs of the simulated rig's continuous model: the ground truth tests compare against.

Every FRF is the ratio of two responses of the same continuous model (``C (sI−A)⁻¹ B + D``),
in the sign convention of science.md §1, FRF input always the *measured* quantity (stinger
torque, seat acceleration). The reflex delay is the model's Padé approximant, i.e. exactly what
the simulated rig integrates.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim_hw.model.linear import INPUTS, OUTPUTS, PhysicalSetup, build_model
from sim_hw.model.params import PilotParams, RigPhysics

__all__ = ["FRF_NAMES", "exact_combined", "exact_frf", "exact_frfs"]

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
