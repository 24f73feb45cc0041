"""The reference pilot model of science.md §5: the task vocabulary, the parameters, their
biometric scaling, and the closed-form pilot FRFs (H_ADM, H_B2FOL) that fits are made to.

The same parameters drive the simulated rig (``sim_hw``, which integrates them in state space
with a Padé approximant of the reflex delay) and the fits (:mod:`analysis.pilot_fit`, which use
the exact delay here): one definition of the pilot for both.

Scaling from the reference male (1.78 m, 80 kg) by de Leva (1996) segment-mass fractions:

- torso mass ``m_t`` = head + upper trunk + mid trunk + one free arm + half the collective
  arm's upper arm;
- hand effective mass ``m_a`` scales with the collective arm's forearm + hand mass;
- arm gains ``k_a, b_a, k_p, k_v`` scale with the collective arm's mass;
- the spine mode keeps 5.5 Hz and ζ = 0.33.

Assumptions, stated because no published table covers them: age does not change the model
(``age_years`` is validated and recorded only); height does not enter the reduced model, whose
only length is the lever's grip arm ``L_e``.
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from analysis.lever import LeverParams
from analysis.subject import Anthropometry, Sex

__all__ = ["DE_LEVA_FRACTIONS", "NEUROMUSCULAR", "TASK_GAINS", "PilotParams", "PilotTask",
           "h_adm", "h_b2fol", "pilot_frfs", "torso_mass_kg"]


class PilotTask(StrEnum):
    """The instruction given to the pilot for a run (Venrooij et al. 2011)."""

    POSITION = "position"  #: stiff: keep the lever where it is, resist
    RELAX = "relax"  #: relax the arm
    FORCE = "force"  #: compliant: keep the grip force at zero, yield


#: de Leva (1996) segment-mass fractions of body mass, (male, female).
DE_LEVA_FRACTIONS: dict[str, tuple[float, float]] = {
    "head": (0.0694, 0.0668),
    "upper_trunk": (0.1596, 0.1545),
    "mid_trunk": (0.1633, 0.1465),
    "upper_arm": (0.0271, 0.0255),
    "forearm": (0.0162, 0.0138),
    "hand": (0.0061, 0.0056),
}

#: Arm gains of the reference male per task: k_a N/m, b_a N s/m, k_p N/m, k_v N s/m.
TASK_GAINS: dict[PilotTask, tuple[float, float, float, float]] = {
    PilotTask.POSITION: (1000.0, 40.0, 600.0, 15.0),
    PilotTask.RELAX: (300.0, 20.0, 100.0, 5.0),
    PilotTask.FORCE: (120.0, 12.0, 0.0, 0.0),
}

#: The parameters that vary from subject to subject, session to session and test to test
#: (multiplicative factors), in the order fits report them.
NEUROMUSCULAR = ("k_a_n_per_m", "b_a_ns_per_m", "m_a_kg", "spine_hz", "spine_zeta",
                 "k_p_n_per_m", "k_v_ns_per_m")

_REF_MASS_KG = 80.0
_REF_HAND_MASS_KG = 1.94
_REF_SPINE_HZ = 5.5
_REF_SPINE_ZETA = 0.33


def _segment_kg(segment: str, sex: Sex, mass_kg: float) -> float:
    male, female = DE_LEVA_FRACTIONS[segment]
    return (male if sex == "male" else female) * mass_kg


def _arm_kg(sex: Sex, mass_kg: float) -> float:
    return sum(_segment_kg(s, sex, mass_kg) for s in ("upper_arm", "forearm", "hand"))


def torso_mass_kg(subject: Anthropometry) -> float:
    """``m_t``: the mass on the spine spring, from the subject's sex and body mass."""
    sex, mass = subject.sex, subject.mass_kg
    return (_segment_kg("head", sex, mass) + _segment_kg("upper_trunk", sex, mass)
            + _segment_kg("mid_trunk", sex, mass) + _arm_kg(sex, mass)
            + 0.5 * _segment_kg("upper_arm", sex, mass))


class PilotParams(BaseModel):
    """Parameters of the reduced pilot model (science.md §5), SI units."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    m_t_kg: float = Field(gt=0, description="torso mass on the spine spring")
    spine_hz: float = Field(gt=0, description="spine axial mode, undamped")
    spine_zeta: float = Field(ge=0, description="spine mode damping ratio")
    m_a_kg: float = Field(ge=0, description="hand effective mass at the grip")
    k_a_n_per_m: float = Field(ge=0, description="intrinsic arm stiffness")
    b_a_ns_per_m: float = Field(ge=0, description="intrinsic arm damping")
    # the reflex gains may be fitted below zero where the data cannot tell them from zero
    k_p_n_per_m: float = Field(description="reflex position gain")
    k_v_ns_per_m: float = Field(description="reflex velocity gain")
    tau_s: float = Field(0.030, description="reflex delay (a fit of a pilot without reflex "
                         "cannot pin it down; it is then reported as not identified)")
    reflex_lag_s: float = Field(0.030, gt=0, description="reflex first-order lag")

    @property
    def k_t_n_per_m(self) -> float:
        return self.m_t_kg * (2.0 * math.pi * self.spine_hz) ** 2

    @property
    def c_t_ns_per_m(self) -> float:
        return 2.0 * self.spine_zeta * math.sqrt(self.k_t_n_per_m * self.m_t_kg)

    @classmethod
    def reference(cls, subject: Anthropometry = Anthropometry(),
                  task: PilotTask = PilotTask.RELAX) -> PilotParams:
        """The reference male scaled to ``subject`` holding ``task`` (module docstring)."""
        sex, mass = subject.sex, subject.mass_kg
        hand_ref = _segment_kg("forearm", "male", _REF_MASS_KG) + _segment_kg(
            "hand", "male", _REF_MASS_KG)
        hand = _segment_kg("forearm", sex, mass) + _segment_kg("hand", sex, mass)
        arm_scale = _arm_kg(sex, mass) / _arm_kg("male", _REF_MASS_KG)
        k_a, b_a, k_p, k_v = (g * arm_scale for g in TASK_GAINS[PilotTask(task)])
        return cls(m_t_kg=torso_mass_kg(subject), spine_hz=_REF_SPINE_HZ,
                   spine_zeta=_REF_SPINE_ZETA, m_a_kg=_REF_HAND_MASS_KG * hand / hand_ref,
                   k_a_n_per_m=k_a, b_a_ns_per_m=b_a, k_p_n_per_m=k_p, k_v_ns_per_m=k_v)

    def scaled(self, factors: dict[str, float]) -> PilotParams:
        """A copy with some fields multiplied (subject, session and test variability)."""
        return self.model_copy(update={k: getattr(self, k) * f for k, f in factors.items()})


def _impedances(freq_hz: ArrayLike, p: PilotParams
                ) -> tuple[NDArray[np.float64], NDArray[np.complex128], NDArray[np.complex128]]:
    """``s``-domain arm impedance ``Z_a`` and torso impedance ``T = m_t s² + c_t s + k_t``."""
    f = np.asarray(freq_hz, dtype=float)
    s = 2j * np.pi * f
    reflex = (p.k_p_n_per_m + p.k_v_ns_per_m * s) * np.exp(-s * p.tau_s) / (1 + p.reflex_lag_s * s)
    z_arm = p.k_a_n_per_m + p.b_a_ns_per_m * s + reflex
    torso = p.m_t_kg * s**2 + p.c_t_ns_per_m * s + p.k_t_n_per_m
    return s, z_arm, torso


def h_adm(freq_hz: ArrayLike, p: PilotParams, grip_arm_m: float) -> NDArray[np.complex128]:
    """Pilot admittance θ / grip torque, rad/(N m), seat still:
    ``−1 / (L_e² (m_a s² + Z_a T / (Z_a + T)))``."""
    s, z_arm, torso = _impedances(freq_hz, p)
    return -1.0 / (grip_arm_m**2 * (p.m_a_kg * s**2 + z_arm * torso / (z_arm + torso)))


def h_b2fol(freq_hz: ArrayLike, p: PilotParams, grip_arm_m: float) -> NDArray[np.complex128]:
    """Grip torque per seat acceleration with the lever locked, N m/(m/s²):
    ``−L_e (m_a + m_t Z_a / (Z_a + T))``."""
    _, z_arm, torso = _impedances(freq_hz, p)
    return -grip_arm_m * (p.m_a_kg + p.m_t_kg * z_arm / (z_arm + torso))


def pilot_frfs(freq_hz: ArrayLike, p: PilotParams, lever: LeverParams
               ) -> dict[str, NDArray[np.complex128]]:
    """The pilot's H_ADM and H_B2FOL on ``lever`` (its grip arm), and through the lever's
    H_CD and H_CDFT (science.md eq. 4 and 2) H_FDFT and H_BDFT."""
    le = lever.grip_arm_m
    adm, b2fol = h_adm(freq_hz, p, le), h_b2fol(freq_hz, p, le)
    fdft = 1.0 / (1.0 / lever.h_cd(freq_hz) - 1.0 / adm)
    return {"h_adm": adm, "h_b2fol": b2fol, "h_fdft": fdft, "h_bdft": fdft * (b2fol + lever.h_cdft)}
