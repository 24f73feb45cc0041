"""Parameters of the simulated rig's physics (science.md §3, §5, §6), as validated pydantic models.

The pilot is the reduced linear model of science.md §5 scaled from a reference male
(1.78 m, 80 kg) by segment-mass fractions of de Leva (1996):

- torso mass ``m_t`` = head + upper trunk + mid trunk + one free arm + half the collective
  arm's upper arm;
- hand effective mass ``m_a`` scales with the collective arm's forearm + hand mass;
- arm gains ``k_a, b_a, k_p, k_v`` scale with the collective arm's mass;
- ``k_t, c_t`` follow from the spine frequency and damping ratio (held at 5.5 Hz, ζ = 0.33).

Assumptions, stated because no published table covers them: age does not change the model
(``age_years`` is validated and recorded only); height does not enter the reduced model, whose
only length is the lever's grip arm ``L_e``.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from analysis.lever import LeverParams
from analysis.subject import Anthropometry, Sex
from icd.defaults import R_CRANK_M

__all__ = [
    "DE_LEVA_FRACTIONS",
    "TASK_GAINS",
    "PilotParams",
    "PlatformParams",
    "RealismParams",
    "RigPhysics",
    "ShakerParams",
    "Subject",
]

Task = Literal["stiff", "relaxed", "compliant"]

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
TASK_GAINS: dict[str, tuple[float, float, float, float]] = {
    "stiff": (1000.0, 40.0, 600.0, 15.0),
    "relaxed": (300.0, 20.0, 100.0, 5.0),
    "compliant": (120.0, 12.0, 0.0, 0.0),
}

_REF_MASS_KG = 80.0
_REF_HAND_MASS_KG = 1.94
_REF_SPINE_HZ = 5.5
_REF_SPINE_ZETA = 0.33


def _segment_kg(segment: str, sex: Sex, mass_kg: float) -> float:
    male, female = DE_LEVA_FRACTIONS[segment]
    return (male if sex == "male" else female) * mass_kg


def _arm_kg(sex: Sex, mass_kg: float) -> float:
    return sum(_segment_kg(s, sex, mass_kg) for s in ("upper_arm", "forearm", "hand"))


class Subject(Anthropometry):
    """A simulated pilot: the shared anthropometry, and the neuromuscular task the pilot
    holds (it belongs to the run, not the subject: it moves there with the studies work)."""

    task: Task = "relaxed"

    @classmethod
    def parse_spec(cls, spec: str) -> Subject:
        """Parse ``sex=female,age=26,mass_kg=53,height_m=1.72,task=relaxed`` (any subset)."""
        aliases = {"age": "age_years", "mass": "mass_kg", "height": "height_m"}
        values: dict[str, str] = {}
        for item in filter(None, (p.strip() for p in spec.split(","))):
            key, sep, value = item.partition("=")
            if not sep:
                raise ValueError(f"pilot spec item {item!r} is not key=value")
            values[aliases.get(key.strip(), key.strip())] = value.strip()
        return cls.model_validate(values)


class PilotParams(BaseModel):
    """Parameters of the reduced pilot model (science.md §5), SI units."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    m_t_kg: float = Field(gt=0, description="torso mass on the spine spring")
    k_t_n_per_m: float = Field(gt=0)
    c_t_ns_per_m: float = Field(ge=0)
    m_a_kg: float = Field(ge=0, description="hand effective mass at the grip")
    k_a_n_per_m: float = Field(ge=0)
    b_a_ns_per_m: float = Field(ge=0)
    k_p_n_per_m: float = Field(ge=0, description="reflex position gain")
    k_v_ns_per_m: float = Field(ge=0, description="reflex velocity gain")
    tau_s: float = Field(0.030, ge=0, description="reflex delay")
    reflex_lag_s: float = Field(0.030, gt=0, description="reflex first-order lag")

    @classmethod
    def from_subject(cls, subject: Subject = Subject()) -> PilotParams:
        """Scale the reference male to ``subject`` (see the module docstring)."""
        sex, mass = subject.sex, subject.mass_kg
        m_t = (
            _segment_kg("head", sex, mass)
            + _segment_kg("upper_trunk", sex, mass)
            + _segment_kg("mid_trunk", sex, mass)
            + _arm_kg(sex, mass)
            + 0.5 * _segment_kg("upper_arm", sex, mass)
        )
        hand_ref = _segment_kg("forearm", "male", _REF_MASS_KG) + _segment_kg(
            "hand", "male", _REF_MASS_KG
        )
        hand = _segment_kg("forearm", sex, mass) + _segment_kg("hand", sex, mass)
        arm_scale = _arm_kg(sex, mass) / _arm_kg("male", _REF_MASS_KG)
        k_a, b_a, k_p, k_v = (g * arm_scale for g in TASK_GAINS[subject.task])
        w = 2.0 * math.pi * _REF_SPINE_HZ
        k_t = m_t * w**2
        return cls(
            m_t_kg=m_t,
            k_t_n_per_m=k_t,
            c_t_ns_per_m=2.0 * _REF_SPINE_ZETA * math.sqrt(k_t * m_t),
            m_a_kg=_REF_HAND_MASS_KG * hand / hand_ref,
            k_a_n_per_m=k_a,
            b_a_ns_per_m=b_a,
            k_p_n_per_m=k_p,
            k_v_ns_per_m=k_v,
        )

    def scaled(self, factors: dict[str, float]) -> PilotParams:
        """A copy with some fields multiplied (per-test neuromuscular variability)."""
        return self.model_copy(update={k: getattr(self, k) * f for k, f in factors.items()})


class ShakerParams(BaseModel):
    """Electrodynamic shaker with a current-mode amplifier (science.md §6)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    r_crank_m: float = Field(R_CRANK_M, gt=0)  # the truth; the host calibrates its own
    amp_gain_a_per_v: float = Field(1.0, gt=0)
    bl_n_per_a: float = Field(20.0, gt=0)
    armature_mass_kg: float = Field(0.3, ge=0)
    suspension_k_n_per_m: float = Field(2000.0, ge=0)
    suspension_c_ns_per_m: float = Field(5.0, ge=0)


class PlatformParams(BaseModel):
    """Heave position servo of the motion platform (science.md §6)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    bandwidth_hz: float = Field(12.0, gt=0)
    zeta: float = Field(0.7, gt=0)


class RealismParams(BaseModel):
    """Realism switches. Noise levels are rms, in engineering units, before quantisation."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    angle_noise_rad: float = Field(1e-5, ge=0)
    force_noise_n: float = Field(0.02, ge=0)
    accel_noise_m_s2: float = Field(0.002, ge=0)
    grip_noise_counts: float = Field(0.5, ge=0)
    current_noise_a: float = Field(0.001, ge=0)
    remnant_torque_nm: float = Field(0.0, ge=0, description="rms pilot remnant torque, < 1 Hz")
    remnant_corner_hz: float = Field(1.0, gt=0)
    variability: float = Field(0.0, ge=0, le=0.5, description="σ of log neuromuscular gains")
    coulomb_friction_nm: float = Field(0.0, ge=0, description="lever Coulomb friction torque")


class RigPhysics(BaseModel):
    """Everything the simulated rig's physics needs."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    lever: LeverParams = LeverParams()
    subject: Subject = Subject()
    shaker: ShakerParams = ShakerParams()
    platform: PlatformParams = PlatformParams()
    realism: RealismParams = RealismParams()
    reflex_pade_order: int = Field(4, ge=2, le=8)
    daq_antialias_hz: float = Field(100.0, gt=0, description="DAQ anti-alias filter corner")

    @property
    def pilot(self) -> PilotParams:
        return PilotParams.from_subject(self.subject)

    @property
    def grip_arm_m(self) -> float:
        """Horizontal arm of the hand about the pivot, ``L_e = length·cos θ0``."""
        return self.lever.length_m * math.cos(self.lever.theta0_rad)
