"""A subject's anthropometry: the quantities, their units and their admissible ranges, defined
once for the catalog's subjects (the service) and the simulated pilots (the rig's model)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["AgeYears", "Anthropometry", "HeightM", "MassKg", "Sex"]

Sex = Literal["female", "male"]
AgeYears = Annotated[float, Field(ge=16, le=90)]
MassKg = Annotated[float, Field(ge=35, le=150)]
HeightM = Annotated[float, Field(ge=1.4, le=2.1)]


class Anthropometry(BaseModel):
    """What the body-segment scaling of the pilot model needs; defaults are the paper's
    subject (science.md §5)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    sex: Sex = "female"
    age_years: AgeYears = 26.0
    mass_kg: MassKg = 53.0
    height_m: HeightM = 1.72
