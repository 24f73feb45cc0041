"""The seat vibration a test exposes its subject to: an upper bound before it runs, the one
check every path that moves a seat goes through, and the filing of what a run did expose.

**The bound** (:func:`predicted_exposure`) follows the run's timeline from its definition,
segment by segment, each at the most its control lets it play:

- the play delay after the actuators start, at the first ramp frame's level;
- the ramp frames, each at its ramp level (``start_db`` rising to 0 dB), and every control
  frame the control may spend converging (``max_converge_frames``) at full level;
- the acquisition's full span: a Welch acquisition's first record and each further one's hop
  (``record_s·(1 − overlap)``), a periodic one's periods including the transient ones it may
  discard (``max_discarded_periods``) and the combined test's switching periods;
- the clock step the stop decision may overshoot, and the ramp-down.

A full-level segment plays at most the target rms raised by the control's tolerance
(``tolerance_db``; a multisine matched to the random test's peak by ``crest_factor`` over the
lowest crest factor a multisine reaches here), W_k-weighted as a flat spectrum over the band
(along another axis: ISO 2631-1's 1.4·W_d of what reaches the seat, :func:`_weighted_gain`).
A(8) adds the segments' energies; the VDV their fourth powers as of a Gaussian signal
(kurtosis 3: a random drive clipped at its crest factor and a multisine are flatter).

**While a run plays**, the runner stops it (as any abort: ramped down) should what its seat
accelerometer (and seat IMU, where the rig has one: ISO 2631-1's vector sum of the three
axes) has recorded, on top of the day before it, pass a limit after all
(:meth:`ExposureGuard.overrun`): the bound is a prediction, the meter is the measurement.

**The check** (:func:`check_exposure`) adds the bound of the tests about to run to what the
subject already had today and refuses (:class:`ExposurePastLimit`, naming the subject, the
predicted A(8) and VDV and the limits) before anything moves. :class:`ExposureGuard` holds
the check's inputs — the subject, the limits and an :class:`ExposureLedger` that knows the day's
exposures — and files each run's exposure (from what was recorded, also of a run that failed
or was aborted) into the same ledger.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from pydantic import BaseModel, ConfigDict, Field

import numpy as np
from numpy.typing import NDArray

from analysis.exposure import (A8_ACTION_M_S2, A8_LIMIT_M_S2, AXIS_FACTORS, EIGHT_HOURS_S,
                               VDV_ACTION, VDV_LIMIT, Exposure, daily_a8, daily_vdv,
                               wd_gain_rms, wk_gain_rms)
from analysis.lever import STANDARD_GRAVITY_M_S2 as G_M_S2
from icd.platform6 import AXES, SEAT_REFERENCE_M
from protocols.definition import TestDefinition
from protocols.excite import PLAY_DELAY_S, RAMP_DOWN_S

__all__ = ["DailyExposure", "ExposureGuard", "ExposureLedger", "ExposureLimits",
           "ExposurePastLimit", "JsonLinesLedger", "MULTISINE_CREST_FLOOR", "SEAT_AXES_CHANNELS",
           "STOP_OVERSHOOT_S", "check_exposure", "lab_day", "lab_timezone", "moves_seat",
           "predicted_exposure", "recorded_seat_motion", "seat_motion"]

#: The lowest crest factor a multisine reaches here: at equal peak its rms is at most the
#: random test's peak over this.
MULTISINE_CREST_FLOOR = 1.4
#: The acquisition stops at the end of the clock step in which it may: at most one step late.
STOP_OVERSHOOT_S = 0.1


class ExposureLimits(BaseModel):
    """The daily limits no run may take a subject past (2002/44/EC whole body: the action
    values by default, the limit values at the most)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    a8_m_s2: float = Field(A8_ACTION_M_S2, gt=0, le=A8_LIMIT_M_S2,
                           description="daily exposure A(8), m/s² (ISO 2631-1 W_k)")
    vdv_m_s175: float = Field(VDV_ACTION, gt=0, le=VDV_LIMIT,
                              description="daily vibration dose value, m/s^1.75")


@dataclass(frozen=True)
class DailyExposure:
    """A subject's exposure over one day (or what a plan would add to it)."""

    a8_m_s2: float = 0.0
    vdv_m_s175: float = 0.0
    runs: int = 0

    @classmethod
    def of(cls, exposures: Iterable[Exposure | tuple[float, float]]) -> DailyExposure:
        """The day of these runs (each an :class:`Exposure` or ``(a8, vdv)``)."""
        pairs = [(e.a8_m_s2, e.vdv_m_s175) if isinstance(e, Exposure) else e
                 for e in exposures]
        return cls(daily_a8([p[0] for p in pairs]), daily_vdv([p[1] for p in pairs]),
                   len(pairs))

    def plus(self, other: DailyExposure) -> DailyExposure:
        return DailyExposure(daily_a8([self.a8_m_s2, other.a8_m_s2]),
                             daily_vdv([self.vdv_m_s175, other.vdv_m_s175]),
                             self.runs + other.runs)


class ExposurePastLimit(ValueError):
    """The tests would take the subject past a daily limit: nothing may move."""


def _frame_s(d: TestDefinition) -> float:
    """A control frame's length: a multisine's period, else ``control.frame_s``."""
    return d.acquisition.record_s if d.excitation.signal == "multisine" else d.control.frame_s


def _acquisition_s(d: TestDefinition) -> float:
    """The longest the acquisition may run (``averages`` is the ceiling of precision)."""
    acq, second = d.acquisition, d.second
    if second is not None and second.design == "alternating":
        periods = math.ceil(acq.averages * second.block_periods
                            / (second.block_periods - second.settle_periods))
        return (periods + second.block_periods) * acq.record_s
    if d.excitation.signal == "multisine":
        return (acq.averages + acq.max_discarded_periods) * acq.record_s
    return acq.record_s * (1.0 + (acq.averages - 1) * (1.0 - acq.overlap))


def _seat_part(d: TestDefinition):
    """The part of test ``d`` that moves the seat (the platform's), or None."""
    return next((p for p in d.parts if p.excitation.kind == "platform"), None)


def moves_seat(d: TestDefinition) -> bool:
    """Whether test ``d`` moves the seat (and so exposes its subject)."""
    return _seat_part(d) is not None


def _segments(d: TestDefinition) -> list[tuple[float, float]]:
    """The seat's motion as ``(level relative to the target rms, duration s)``."""
    part = _seat_part(d)
    exc, ctl = part.excitation, part.control
    frame_s = _frame_s(d)
    full = 10 ** (ctl.tolerance_db / 20)
    ramp = [10 ** (exc.start_db * (1.0 - i / max(exc.ramp_frames, 1)) / 20)
            for i in range(exc.ramp_frames)]
    return [(ramp[0] if ramp else full, PLAY_DELAY_S), *((g, frame_s) for g in ramp),
            (full, ctl.max_converge_frames * frame_s + _acquisition_s(d) + STOP_OVERSHOOT_S),
            (full, RAMP_DOWN_S)]


def _weighted_gain(axis: str, band_hz: tuple[float, float]) -> float:
    """The weighted rms at the seat per unit rms of a flat spectrum of the axis's FRF input
    over the band: W_k for heave; 1.4·W_d along a horizontal translation; about a rotation,
    1.4·W_d of the seat's horizontal specific force, at most ``(|r| + g/ω²)`` per unit
    angular acceleration (``α × r`` at the seat reference point ``r``, and gravity tilted by
    the angle ``α/ω²``), the seat axis that moves the most taken for both."""
    if axis == "heave":
        return wk_gain_rms(band_hz)
    factor = AXIS_FACTORS[0]
    if AXES.index(axis) < 3:
        return factor * wd_gain_rms(band_hz)
    arm_m = float(np.linalg.norm(SEAT_REFERENCE_M))
    return factor * wd_gain_rms(band_hz, per_hz=lambda f: arm_m + G_M_S2 / (2 * np.pi * f) ** 2)


def predicted_exposure(d: TestDefinition) -> Exposure | None:
    """An upper bound of the seat vibration test ``d`` exposes its subject to (None when it
    does not move the seat); see the module docstring."""
    part = _seat_part(d)
    if part is None:
        return None
    exc = part.excitation
    # several axes play on different lines: their weighted powers add
    target = exc.level_rms * math.sqrt(sum(
        _weighted_gain(p.excitation.axis, exc.band_hz) ** 2
        for p in d.parts if p.excitation.kind == "platform"))
    if exc.signal == "multisine" and exc.match == "peak":
        target *= exc.crest_factor / MULTISINE_CREST_FLOOR
    segments = _segments(d)
    duration = sum(t for _, t in segments)
    energy = sum((g * target) ** 2 * t for g, t in segments)  # ∫ a_w² dt, m²/s³
    dose4 = sum(3.0 * (g * target) ** 4 * t for g, t in segments)  # ∫ a_w⁴ dt (Gaussian)
    return Exposure(duration, math.sqrt(energy / duration),
                    math.sqrt(energy / EIGHT_HOURS_S), dose4 ** 0.25)


def check_exposure(definitions: Iterable[TestDefinition], *, subject: str,
                   today: DailyExposure, limits: ExposureLimits) -> DailyExposure:
    """The subject's day after ``definitions`` at their bound; :class:`ExposurePastLimit`
    (naming the subject, the figures and the limits) if it passes a limit. The one check
    before anything moves a seat."""
    bounds = [e for d in definitions if (e := predicted_exposure(d)) is not None]
    plan = DailyExposure.of(bounds)
    after = today.plus(plan)
    past = [f"{name} {value} past the limit {limit}"
            for name, value, limit in _past_limits(after, limits)]
    if past:
        longest = max((e.duration_s for e in bounds), default=0.0)
        raise ExposurePastLimit(
            f"subject {subject}: {len(bounds)} seat test(s) would take today's exposure to "
            f"{' and '.join(past)} (today so far: A(8) {today.a8_m_s2:.3f} m/s², VDV "
            f"{today.vdv_m_s175:.2f} m/s^1.75 over {today.runs} run(s); these tests: up to "
            f"A(8) {plan.a8_m_s2:.3f} m/s², VDV {plan.vdv_m_s175:.2f} m/s^1.75, the longest "
            f"{longest:.0f} s; ISO 2631-1 W_k)")
    return after


def _past_limits(day: DailyExposure, limits: ExposureLimits) -> list[tuple[str, str, str]]:
    """Each daily figure of ``day`` past its limit: (name, its value, the limit), with units."""
    return [(name, f"{value:.{digits}f} {unit}", f"{limit:.{digits}f} {unit}")
            for name, value, limit, digits, unit in (
                ("A(8)", day.a8_m_s2, limits.a8_m_s2, 3, "m/s²"),
                ("VDV", day.vdv_m_s175, limits.vdv_m_s175, 2, "m/s^1.75"))
            if value > limit]


def lab_day(tz: dt.tzinfo) -> dt.date:
    """Today in the lab's time zone ``tz``: the day a subject's exposures add up over."""
    return dt.datetime.now(tz).date()


def lab_timezone(name: str | None = None) -> dt.tzinfo:
    """The lab's time zone: the IANA ``name`` (``ValueError`` naming it if unknown), or the
    machine's own."""
    if not name:
        return dt.datetime.now().astimezone().tzinfo or dt.timezone.utc
    try:
        return ZoneInfo(name)
    except (ZoneInfoNotFoundError, ValueError) as exc:
        raise ValueError(f"unknown time zone {name!r} (an IANA name, e.g. Europe/Rome)") \
            from exc


class ExposureLedger(Protocol):
    """Where a lab's exposures are filed, by subject and day (the lab's)."""

    def today(self, subject: str) -> DailyExposure: ...

    def file(self, subject: str, run_id: str, exposure: Exposure) -> None: ...


class JsonLinesLedger:
    """Exposures in a JSON-lines file (one filed run per line, appended then flushed to
    disk), for the command line; the service files them in its catalog."""

    def __init__(self, path: str | Path, tz: dt.tzinfo | None = None) -> None:
        self.path = Path(path)
        self.tz = tz or lab_timezone()

    def _day(self) -> str:
        return lab_day(self.tz).isoformat()

    def today(self, subject: str) -> DailyExposure:
        if not self.path.exists():
            return DailyExposure()
        day, pairs = self._day(), []
        for n, line in enumerate(self.path.read_text(encoding="utf-8").splitlines(), 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
                if row["subject"] == subject and row["day"] == day:
                    pairs.append((float(row["a8_m_s2"]), float(row["vdv_m_s175"])))
            except (ValueError, KeyError, TypeError) as exc:
                raise ValueError(f"{self.path}:{n}: not an exposure record ({exc}); the "
                                 "day's exposure cannot be known") from exc
        return DailyExposure.of(pairs)

    def file(self, subject: str, run_id: str, exposure: Exposure) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        row = {"subject": subject, "day": self._day(), "run": run_id,
               "at": dt.datetime.now(self.tz).isoformat(timespec="seconds"),
               "duration_s": exposure.duration_s, "wk_rms_m_s2": exposure.wk_rms_m_s2,
               "a8_m_s2": exposure.a8_m_s2, "vdv_m_s175": exposure.vdv_m_s175}
        with self.path.open("a", encoding="utf-8") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())


class ExposureGuard:
    """One subject's exposure on one rig: :meth:`admit` before a seat moves, :meth:`file`
    after. The runner holds one; so do the commands and the service that plan several."""

    def __init__(self, ledger: ExposureLedger, subject: str,
                 limits: ExposureLimits = ExposureLimits(), *, name: str | None = None) -> None:
        """``subject``: the ledger's key; ``name``: how messages name the subject (default
        the key)."""
        self.ledger, self.subject, self.limits = ledger, subject, limits
        self.name = name or subject

    def admit(self, definitions: Iterable[TestDefinition]) -> DailyExposure:
        """The day after these tests; :class:`ExposurePastLimit` if it would pass a limit."""
        return check_exposure(definitions, subject=self.name,
                              today=self.ledger.today(self.subject), limits=self.limits)

    def today(self) -> DailyExposure:
        """The subject's exposure so far today, from the ledger."""
        return self.ledger.today(self.subject)

    def overrun(self, before: DailyExposure, so_far: Exposure) -> str | None:
        """Why a run must stop now (the day ``before`` it and what it has exposed ``so_far``
        pass a limit: its bound was wrong), or None. The runner asks every clock step."""
        past = _past_limits(before.plus(DailyExposure.of([so_far])), self.limits)
        return next((f"exposure: subject {self.name} reached the daily {name} limit {limit} "
                     f"during the run ({value})" for name, value, limit in past), None)

    def file(self, run_id: str, exposure: Exposure) -> None:
        self.ledger.file(self.subject, run_id, exposure)



#: The channels an exposure meter weighs, in its rows' order where the rig has the seat IMU:
#: fore-aft and lateral specific force, then the seat accelerometer's vertical
SEAT_AXES_CHANNELS = ("imu_fx", "imu_fy", "seat_accel")


def seat_motion(data: dict[str, NDArray[np.float64]], three: bool) -> NDArray[np.float64]:
    """A block's seat motion for the exposure meter: the vertical alone, or (``three``: the
    rig has the seat IMU) the rows of :data:`SEAT_AXES_CHANNELS`."""
    if not three:
        return data["seat_accel"]
    zero = np.zeros_like(data["seat_accel"])
    return np.vstack([data.get(name, zero) for name in SEAT_AXES_CHANNELS])


def recorded_seat_motion(path: str | Path) -> tuple[int, NDArray[np.float64]]:
    """What a recording kept of the seat's motion for its exposure: the first sample's index
    and the seat accelerometer's samples, or — where the rig had the seat IMU — the rows of
    :data:`SEAT_AXES_CHANNELS` (as :func:`seat_motion`), on the samples every channel has.
    ``ValueError`` when it kept no seat acceleration."""
    from protocols.recording import read_channel

    k0, vertical = read_channel(path, "seat_accel")
    try:
        channels = [read_channel(path, name) for name in SEAT_AXES_CHANNELS]
    except ValueError:  # a rig without node 8
        return k0, vertical
    start = max(k for k, _ in channels)
    end = min(k + x.size for k, x in channels)
    if end <= start:
        return k0, vertical
    return start, np.vstack([x[start - k:end - k] for k, x in channels])
