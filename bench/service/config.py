"""Service configuration (TOML → pydantic)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from analysis.exposure import A8_ACTION_M_S2, A8_LIMIT_M_S2, VDV_ACTION, VDV_LIMIT
from analysis.validation import describe_invalid
from drivers.rpctask import UdpUrl
from protocols.exposure import ExposureLimits, lab_timezone

__all__ = ["ServiceConfig", "load_service_config", "with_overrides"]


class ServiceConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    data_dir: Path = Path("data")
    tokens_file: Path = Path("tokens.json")
    database_url: str | None = Field(None, description="SQLAlchemy URL; default SQLite in data_dir")
    sim: Literal["fast", "realtime"] | None = "fast"
    sim_transport: Literal["process", "thread"] = Field(
        "thread", description="the embedded rig in a thread (starts faster; the default), or "
        "in a process of its own (faster on an idle machine)")
    rig_config: Path | None = Field(None, description="rig TOML; set to use an external rig")
    sim_lever: Path | None = Field(None, description="the embedded simulated rig's lever: a "
                                   "TOML file with a [lever] table (a prototype to measure)")
    seed: int = 0
    studies: tuple[Path, ...] = Field((), description="study files (TOML) runs may be filed "
                                      "under (POST /runs with study and session)")
    ethics_protocol: str = Field("bdft-bench/1", min_length=1, max_length=80, description=(
        "the ethics protocol (and version) a subject must have consented to for a pilot test"))
    require_consent: bool | None = Field(None, description=(
        "refuse a pilot test without consent; None: on an external (real) rig only — the "
        "simulated rig's virtual pilots consent by construction"))
    pilot_display: UdpUrl | None = Field(None, description=(
        "the lab's lidia display, udp://HOST:PORT; default the rig configuration's "
        "[pilot_display] udp"))
    exposure_limit_a8_m_s2: float = Field(A8_ACTION_M_S2, gt=0, le=A8_LIMIT_M_S2, description=(
        "a subject's daily vibration exposure A(8) no run may take them past, m/s² (default: "
        "the 2002/44/EC action value; at most its limit value)"))
    exposure_limit_vdv_m_s175: float = Field(VDV_ACTION, gt=0, le=VDV_LIMIT, description=(
        "… and the daily vibration dose value, m/s^1.75 (default: the action value)"))
    timezone: str | None = Field(None, description=(
        "the lab's time zone (IANA name, e.g. Europe/Rome): a subject's exposure day is the "
        "lab's; default the machine's"))

    @field_validator("timezone")
    @classmethod
    def _known_zone(cls, name: str | None) -> str | None:
        lab_timezone(name)  # ValueError naming it
        return name

    @property
    def exposure_limits(self) -> ExposureLimits:
        return ExposureLimits(a8_m_s2=self.exposure_limit_a8_m_s2,
                              vdv_m_s175=self.exposure_limit_vdv_m_s175)

    @property
    def db_url(self) -> str:
        return self.database_url or f"sqlite:///{(self.data_dir / 'catalog.sqlite').resolve()}"


def load_service_config(path: str | Path) -> ServiceConfig:
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
        return ServiceConfig.model_validate(data.get("service", data))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{p}: {exc}") from exc
    except ValidationError as exc:
        raise ValueError(describe_invalid(exc, str(p))) from exc


def with_overrides(base: ServiceConfig, **options: object) -> ServiceConfig:
    """``base`` with the command-line options that were given (not None) put over it; a rig
    file (``rig_config``) means an external rig, so it clears ``sim``."""
    given = {k: v for k, v in options.items() if v is not None}
    if "rig_config" in given:
        given["sim"] = None
    try:
        return ServiceConfig.model_validate({**base.model_dump(), **given})
    except ValidationError as exc:
        raise ValueError(describe_invalid(exc, sep="; ")) from exc
