"""Rig configuration: transports, calibration and the service's own safety limits.

Loaded from TOML into validated pydantic models; a bad file fails with the dotted key and the
reason (``RigConfigError: rig.toml: limits.drive_v: Input should be greater than 0``). The
example lives in ``deploy/rig.example.toml``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from urllib.parse import urlparse

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from icd import HOST_WATCHDOG_S
from analysis.lever import LeverParams
from analysis.validation import describe_invalid
from icd.calibration import Calibration
from icd.defaults import DEFAULT_MAVLINK_URL, FS_HZ
from drivers.rpctask import UdpUrl

__all__ = ["PilotDisplayConfig", "RigConfig", "RigConfigError", "SafetyLimits", "load_lever",
           "load_rig_config"]

CAN_SCHEMES = ("socketcan", "virtual", "inproc", "socketcand")


class RigConfigError(ValueError):
    """A rig configuration file that cannot be used; the message names the key."""


class SafetyLimits(BaseModel):
    """Limits the service checks on every block, inside the hardware's own."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    drive_v: float = Field(8.0, gt=0, le=10.0, description="peak shaker drive the host sends")
    drive_rms_v: float = Field(4.0, gt=0, le=10.0)
    stinger_force_n: float = Field(300.0, gt=0, le=400.0)
    lever_angle_deg: float = Field(10.0, gt=0, le=37.5, description="|θ_cd| allowed")
    heave_m: float = Field(0.12, gt=0, le=0.15)
    heave_vel_m_s: float = Field(0.5, gt=0, le=0.6)
    heave_accel_m_s2: float = Field(6.0, gt=0, le=7.8)
    translation_accel_m_s2: float = Field(6.0, gt=0, le=7.8, description=(
        "surge and sway acceleration (rig-icd.md §6.1 allows 7.8)"))
    angular_accel_deg_s2: float = Field(240.0, gt=0, le=300.0, description=(
        "roll, pitch and yaw acceleration (rig-icd.md §6.1 allows 300)"))
    node_lost_s: float = Field(0.2, gt=0, le=1.0)
    platform_link_lost_s: float = Field(3.0, gt=0, le=10.0)


class SetpointStreamConfig(BaseModel):
    """How the host streams platform setpoints (rig-icd.md §6: the watchdog counts arrivals)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    every_samples: int = Field(5, ge=1, le=64, description="setpoint grid in rig samples "
                               "(5 → 102.4 Hz at 512 Hz; the ICD asks ≥ 100 Hz)")
    send_ahead_s: float = Field(0.25, gt=0, le=0.9, description="real time: a setpoint leaves "
                                "this long before the rig time it applies at")


class VirtualTimeConfig(BaseModel):
    """How the host grants rig time to a simulated rig in virtual time (rig-icd.md §3)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    step_s: float = Field(0.2, gt=0, lt=HOST_WATCHDOG_S, description="rig time per grant "
                          "while the platform does not stream; a grant's HOST_HB frames arrive "
                          "together, so a grant must be shorter than the shaker's host watchdog "
                          "(while the platform streams, the ICD's 100 ms applies)")


class PilotDisplayConfig(BaseModel):
    """The display in front of the pilot: the service's ``/pilot`` page and, if ``udp`` is
    set, the lab's lidia ``rpctask`` display (:mod:`drivers.rpctask`)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    udp: UdpUrl | None = Field(None, description="the lab's display: udp://HOST:PORT or "
                               "HOST:PORT (lidia rpctask's port is 5004 by default)")
    rate_hz: int = Field(50, ge=10, le=200, description="datagrams and page updates per second "
                         "of rig time")
    band_deg: float = Field(1.0, gt=0, le=10.0, description="the position task's tolerance "
                            "band about θ0, ± degrees")
    scale_deg: float = Field(5.0, gt=0, le=22.0, description="the page's scale, ± degrees "
                             "about θ0")
    page_timeout_s: float = Field(2.0, gt=0, le=60.0, description="a pilot test acquiring with "
                                  "no page open this long counts the page display as lost")
    page_required: bool | None = Field(None, description="count the page as the pilot's "
                                       "display; None: on an external (real) rig only")


class RigConfig(BaseModel):
    """Everything the drivers need to talk to one rig."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    can: str = Field("virtual://bdft-sim", description="CAN transport URL")
    mavlink: str = Field(DEFAULT_MAVLINK_URL, description="pymavlink connection string")
    fs_hz: int = Field(FS_HZ, ge=64, le=4096, description="rig sample rate the host expects")
    calibration: Calibration = Calibration()
    lever: LeverParams = Field(LeverParams(), description="the lever's nameplate parameters: "
                               "recorded with every run, and where a prediction starts from")
    limits: SafetyLimits = SafetyLimits()
    ack_timeout_s: float = Field(0.5, gt=0, le=10.0)
    setpoints: SetpointStreamConfig = SetpointStreamConfig()
    virtual_time: VirtualTimeConfig = VirtualTimeConfig()
    pilot_display: PilotDisplayConfig = PilotDisplayConfig()

    @field_validator("can")
    @classmethod
    def _can_url(cls, url: str) -> str:
        parsed = urlparse(url)
        if parsed.scheme not in CAN_SCHEMES:
            raise ValueError(f"CAN URL {url!r}: scheme must be one of {', '.join(CAN_SCHEMES)}")
        if parsed.scheme == "socketcand":
            if not parsed.hostname or not parsed.port or not parsed.path.strip("/"):
                raise ValueError(f"CAN URL {url!r}: expected socketcand://HOST:PORT/CHANNEL")
        elif not (parsed.netloc or parsed.path.strip("/")):
            raise ValueError(f"CAN URL {url!r}: the channel name is missing")
        return url

    @field_validator("mavlink")
    @classmethod
    def _mavlink_url(cls, url: str) -> str:
        kind, _, rest = url.partition(":")
        host, _, port = rest.rpartition(":")
        if kind not in ("udpout", "udpin", "udp", "tcp") or not host or not port.isdigit():
            raise ValueError(f"MAVLink URL {url!r}: expected e.g. {DEFAULT_MAVLINK_URL}")
        return url

    def with_links(self, can: str | None = None, mavlink: str | None = None) -> RigConfig:
        """This configuration with the links a command line names (``--can``, ``--mavlink``);
        a link it does not name stays this configuration's. ``ValueError`` for a bad URL."""
        given = {k: v for k, v in (("can", can), ("mavlink", mavlink)) if v is not None}
        return RigConfig.model_validate({**self.model_dump(), **given}) if given else self


def _read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RigConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise RigConfigError(f"{path}: not valid TOML: {exc}") from exc


def load_lever(path: str | Path) -> LeverParams:
    """A lever file: a ``[lever]`` table of :class:`~analysis.lever.LeverParams` in TOML
    (a prototype's parameters, or a simulated rig's lever). Errors name the file and key."""
    p = Path(path)
    data = _read_toml(p)
    if not isinstance(data.get("lever"), dict):
        raise RigConfigError(f"{p}: a lever file has a [lever] table")
    try:
        return LeverParams.model_validate(data["lever"])
    except ValidationError as exc:
        raise RigConfigError(describe_invalid(exc, f"{p}: lever")) from exc


def load_rig_config(path: str | Path) -> RigConfig:
    """Read and validate a rig configuration TOML file."""
    p = Path(path)
    data = _read_toml(p)
    try:
        return RigConfig.model_validate(data.get("rig", data))
    except ValidationError as exc:
        raise RigConfigError(describe_invalid(exc, str(p))) from exc
