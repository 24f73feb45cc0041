"""The catalog's tables (SQLAlchemy ORM). The schema they describe is the head of the Alembic
migrations (:mod:`bench.catalog.migrations`); a test checks that the two agree."""

from __future__ import annotations

import datetime as dt
from enum import StrEnum
from types import MappingProxyType
from typing import Any

from sqlalchemy import (JSON, Boolean, Date, DateTime, Float, ForeignKey, Index, Integer, String,
                        Text)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

__all__ = ["MAX_ROW_ID", "RUN_ROW_TRANSITIONS", "STORABLE_TEXT", "AuditRow", "Base", "ConsentRow",
           "ExposureRow", "PredictionRow", "RunRevisionRow", "RunRow", "RunRowState", "SubjectRow",
           "names_a_row"]


#: Text every engine stores: PostgreSQL's text columns cannot hold NUL (a JSON Schema pattern)
STORABLE_TEXT = r"^[^\x00]*$"
#: The largest id an INTEGER key holds on every engine (PostgreSQL's is 32-bit): a larger one
#: names no row
MAX_ROW_ID = 2**31 - 1


def names_a_row(row_id: int) -> bool:
    """Whether ``row_id`` can be a row's id on every engine (a larger one is not looked up)."""
    return 0 < row_id <= MAX_ROW_ID


class RunRowState(StrEnum):
    """A run as the catalog (and the API) knows it: queued, running, then its outcome — or
    interrupted when the service stopped before the run ended."""

    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    ABORTED = "aborted"
    FAILED = "failed"
    INTERRUPTED = "interrupted"


_R = RunRowState
#: The states each catalog state may be followed by.
RUN_ROW_TRANSITIONS = MappingProxyType({
    _R.QUEUED: frozenset({_R.RUNNING, _R.FAILED, _R.INTERRUPTED}),
    _R.RUNNING: frozenset({_R.DONE, _R.ABORTED, _R.FAILED, _R.INTERRUPTED}),
    _R.DONE: frozenset(), _R.ABORTED: frozenset(), _R.FAILED: frozenset(),
    _R.INTERRUPTED: frozenset(),
})


def now_utc() -> dt.datetime:
    return dt.datetime.now(dt.timezone.utc)


def _iso(t: dt.datetime | None) -> str | None:
    if t is None:
        return None
    return (t if t.tzinfo else t.replace(tzinfo=dt.timezone.utc)).isoformat()


class Base(DeclarativeBase):
    pass


class SubjectRow(Base):
    __tablename__ = "subjects"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    code: Mapped[str] = mapped_column(String(32), unique=True)
    sex: Mapped[str] = mapped_column(String(8))
    age_years: Mapped[float] = mapped_column(Float)
    mass_kg: Mapped[float] = mapped_column(Float)
    height_m: Mapped[float] = mapped_column(Float)
    notes: Mapped[str] = mapped_column(Text, default="")
    created: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now_utc)

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "code": self.code, "sex": self.sex, "age_years": self.age_years,
                "mass_kg": self.mass_kg, "height_m": self.height_m, "notes": self.notes,
                "created": _iso(self.created)}


class RunRow(Base):
    """One run and its context: who, which study, task and session, on which lever, with
    which calibration, software and excitation; whether it is valid, and why not."""

    __tablename__ = "runs"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    test: Mapped[str] = mapped_column(String(8), index=True)
    subject_id: Mapped[int] = mapped_column(ForeignKey("subjects.id"), index=True)
    state: Mapped[str] = mapped_column(String(16), default=RunRowState.QUEUED)
    reason: Mapped[str] = mapped_column(Text, default="")
    params: Mapped[dict] = mapped_column(JSON, default=dict)
    progress: Mapped[dict] = mapped_column(JSON, default=dict)
    summary: Mapped[dict] = mapped_column(JSON, default=dict)
    recording: Mapped[str | None] = mapped_column(Text, nullable=True)
    frf_path: Mapped[str | None] = mapped_column(Text, nullable=True)
    created: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now_utc,
                                                 index=True)
    finished: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    study: Mapped[str | None] = mapped_column(String(80), nullable=True, index=True)
    session: Mapped[int | None] = mapped_column(Integer, nullable=True)
    task: Mapped[str | None] = mapped_column(String(16), nullable=True, index=True)
    lever_name: Mapped[str | None] = mapped_column(String(80), nullable=True, index=True)
    lever: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    calibration: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    software: Mapped[str | None] = mapped_column(String(40), nullable=True)
    excitation: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    valid: Mapped[bool] = mapped_column(Boolean, default=True, index=True)
    valid_reason: Mapped[str] = mapped_column(Text, default="")

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "test": self.test, "subject_id": self.subject_id,
                "state": self.state, "reason": self.reason, "params": self.params,
                "progress": self.progress, "summary": self.summary,
                "recording": self.recording is not None,
                "created": _iso(self.created), "finished": _iso(self.finished),
                "study": self.study, "session": self.session, "task": self.task,
                "lever_name": self.lever_name, "software": self.software,
                "valid": self.valid, "valid_reason": self.valid_reason}


class RunRevisionRow(Base):
    """A run's validity before a change, and who changed it, when and why."""

    __tablename__ = "run_revisions"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), index=True)
    at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now_utc)
    token_id: Mapped[str] = mapped_column(String(64))
    role: Mapped[str] = mapped_column(String(16))
    valid_before: Mapped[bool] = mapped_column(Boolean)
    reason_before: Mapped[str] = mapped_column(Text, default="")
    valid_after: Mapped[bool] = mapped_column(Boolean)
    why: Mapped[str] = mapped_column(Text)

    def to_dict(self) -> dict[str, Any]:
        return {"at": _iso(self.at), "token_id": self.token_id, "role": self.role,
                "valid_before": self.valid_before, "reason_before": self.reason_before,
                "valid_after": self.valid_after, "why": self.why}


class ConsentRow(Base):
    """A subject's consent to an ethics protocol (version), and who recorded it."""

    __tablename__ = "consents"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    subject_id: Mapped[int] = mapped_column(ForeignKey("subjects.id"), index=True)
    date: Mapped[dt.date] = mapped_column(Date)
    protocol_version: Mapped[str] = mapped_column(String(80))
    recorded_by: Mapped[str] = mapped_column(String(64))
    recorded_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now_utc)

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "subject_id": self.subject_id, "date": self.date.isoformat(),
                "protocol_version": self.protocol_version, "recorded_by": self.recorded_by,
                "recorded_at": _iso(self.recorded_at)}


class ExposureRow(Base):
    """The seat vibration a pilot test exposed its subject to (ISO 2631-1, W_k, vertical)."""

    __tablename__ = "exposures"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), unique=True)
    subject_id: Mapped[int] = mapped_column(ForeignKey("subjects.id"))
    day: Mapped[dt.date] = mapped_column(Date)
    duration_s: Mapped[float] = mapped_column(Float)
    wk_rms_m_s2: Mapped[float] = mapped_column(Float)
    a8_m_s2: Mapped[float] = mapped_column(Float, doc="this run's contribution to A(8)")
    vdv_m_s175: Mapped[float] = mapped_column(Float)

    __table_args__ = (Index("ix_exposures_subject_day", "subject_id", "day"),)

    def to_dict(self) -> dict[str, Any]:
        return {"run_id": self.run_id, "subject_id": self.subject_id,
                "day": self.day.isoformat(), "duration_s": self.duration_s,
                "wk_rms_m_s2": self.wk_rms_m_s2, "a8_m_s2": self.a8_m_s2,
                "vdv_m_s175": self.vdv_m_s175}


class PredictionRow(Base):
    """A prediction the service made on a new lever: its id, the runs it started from, who
    asked, and its document's file (arrays and bands, the layout ``bench predict`` writes)."""

    __tablename__ = "predictions"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    created: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now_utc)
    subject_id: Mapped[int] = mapped_column(ForeignKey("subjects.id"), index=True)
    bdft_run: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    fdft_run: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    compare_run: Mapped[int | None] = mapped_column(ForeignKey("runs.id"), nullable=True)
    token_id: Mapped[str] = mapped_column(String(16))
    path: Mapped[str] = mapped_column(Text)


class AuditRow(Base):
    """One action that changed something, and who did it (the token's public id and role)."""

    __tablename__ = "audit"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=now_utc)
    token_id: Mapped[str] = mapped_column(String(16))
    role: Mapped[str] = mapped_column(String(16))
    label: Mapped[str] = mapped_column(String(64), default="")
    action: Mapped[str] = mapped_column(String(32))
    subject_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    run_id: Mapped[int | None] = mapped_column(Integer, nullable=True)

    def to_dict(self) -> dict[str, Any]:
        return {"at": _iso(self.at), "token_id": self.token_id, "role": self.role,
                "label": self.label, "action": self.action, "subject_id": self.subject_id,
                "run_id": self.run_id}
