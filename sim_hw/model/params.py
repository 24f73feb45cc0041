"""Parameters of the simulated rig's physics (science.md §3, §5, §6), as validated pydantic models.

The pilot is :class:`analysis.pilot_model.PilotParams`, scaled from the subject's
anthropometry for the task the pilot was instructed to hold, times the subject's and the
session's neuromuscular factors (``RigPhysics.neuromuscular``: the session's truth), times a
fresh per-test draw when realism's ``variability`` is on.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, field_validator

from analysis.lever import LeverParams
from analysis.pilot_model import NEUROMUSCULAR, PilotParams, PilotTask
from analysis.subject import Anthropometry
from icd.defaults import R_CRANK_M

__all__ = [
    "PilotParams",
    "PlatformParams",
    "RealismParams",
    "RigPhysics",
    "ShakerParams",
    "Subject",
]


class Subject(Anthropometry):
    """A simulated pilot's anthropometry (the task belongs to the run: ``--task``)."""

    @classmethod
    def parse_spec(cls, spec: str) -> Subject:
        """Parse ``sex=female,age=26,mass_kg=53,height_m=1.72`` (any subset)."""
        aliases = {"age": "age_years", "mass": "mass_kg", "height": "height_m"}
        values: dict[str, str] = {}
        for item in filter(None, (p.strip() for p in spec.split(","))):
            key, sep, value = item.partition("=")
            if not sep:
                raise ValueError(f"pilot spec item {item!r} is not key=value")
            if key.strip() == "task":
                raise ValueError("pilot spec: the task is the run's, not the pilot's: give it "
                                 f"as --task ({', '.join(PilotTask)})")
            values[aliases.get(key.strip(), key.strip())] = value.strip()
        return cls.model_validate(values)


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
    gyro_noise_rad_s: float = Field(2e-4, ge=0, description="seat IMU angular rate")
    grip_noise_counts: float = Field(0.5, ge=0)
    current_noise_a: float = Field(0.001, ge=0)
    remnant_torque_nm: float = Field(0.0, ge=0, description="rms pilot remnant torque, < 1 Hz")
    remnant_corner_hz: float = Field(1.0, gt=0)
    variability: float = Field(0.0, ge=0, le=0.5, description="σ of log neuromuscular gains")
    drift: float = Field(0.0, ge=0, le=0.5, description=(
        "σ of a slow random walk (Ornstein–Uhlenbeck, stationary σ) of the log neuromuscular "
        "gains *within* a run, around the test's draw, from the hand-on"))
    drift_time_s: float = Field(180.0, gt=0, description="the walk's time constant")
    coulomb_friction_nm: float = Field(0.0, ge=0, description="lever Coulomb friction torque")


class RigPhysics(BaseModel):
    """Everything the simulated rig's physics needs."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    lever: LeverParams = LeverParams()
    subject: Subject = Subject()
    task: PilotTask = Field(PilotTask.RELAX, description="what the simulated pilot holds "
                            "until a run instructs another task")
    neuromuscular: dict[str, float] = Field(
        default_factory=dict, description="this subject's and session's factors on the "
        "reference pilot's parameters (analysis.pilot_model.NEUROMUSCULAR)")
    shaker: ShakerParams = ShakerParams()
    platform: PlatformParams = PlatformParams()
    realism: RealismParams = RealismParams()
    reflex_pade_order: int = Field(4, ge=2, le=8)
    daq_antialias_hz: float = Field(100.0, gt=0, description="DAQ anti-alias filter corner")

    @field_validator("neuromuscular")
    @classmethod
    def _known_factors(cls, factors: dict[str, float]) -> dict[str, float]:
        unknown = sorted(set(factors) - set(NEUROMUSCULAR))
        if unknown:
            raise ValueError(f"unknown neuromuscular parameter(s) {unknown}; one of "
                             f"{list(NEUROMUSCULAR)}")
        if any(not f > 0 for f in factors.values()):
            raise ValueError("neuromuscular factors must be positive")
        return factors

    def pilot_for(self, task: PilotTask | str | None = None) -> PilotParams:
        """The session's true pilot holding ``task`` (the physics' own ``task`` if None)."""
        task = PilotTask(task) if task is not None else self.task
        return PilotParams.reference(self.subject, task).scaled(self.neuromuscular)

    @property
    def pilot(self) -> PilotParams:
        return self.pilot_for()

    @property
    def grip_arm_m(self) -> float:
        """Horizontal arm of the hand about the pivot, ``L_e = length·cos θ0``."""
        return self.lever.grip_arm_m
