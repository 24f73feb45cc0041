"""The catalog: subjects, runs, states, reasons, result summaries and file paths (SQLAlchemy)."""

from __future__ import annotations

import datetime as dt
import json
from enum import StrEnum
from types import MappingProxyType
from typing import Any

from sqlalchemy import (JSON, DateTime, Float, ForeignKey, Integer, String, Text, create_engine,
                        select)
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, sessionmaker

from protocols.states import IllegalTransition

__all__ = ["RUN_ROW_TRANSITIONS", "AuditRow", "Catalog", "RunRow", "RunRowState", "SubjectRow"]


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


def _now() -> dt.datetime:
    return dt.datetime.now(dt.timezone.utc)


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
    created: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "code": self.code, "sex": self.sex, "age_years": self.age_years,
                "mass_kg": self.mass_kg, "height_m": self.height_m, "notes": self.notes,
                "created": self.created.isoformat()}


class RunRow(Base):
    __tablename__ = "runs"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    test: Mapped[str] = mapped_column(String(8))
    subject_id: Mapped[int] = mapped_column(ForeignKey("subjects.id"))
    state: Mapped[str] = mapped_column(String(16), default=RunRowState.QUEUED)
    reason: Mapped[str] = mapped_column(Text, default="")
    params: Mapped[dict] = mapped_column(JSON, default=dict)
    progress: Mapped[dict] = mapped_column(JSON, default=dict)
    summary: Mapped[dict] = mapped_column(JSON, default=dict)
    recording: Mapped[str | None] = mapped_column(Text, nullable=True)
    frf_path: Mapped[str | None] = mapped_column(Text, nullable=True)
    created: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)
    finished: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "test": self.test, "subject_id": self.subject_id,
                "state": self.state, "reason": self.reason, "params": self.params,
                "progress": self.progress, "summary": self.summary,
                "recording": self.recording is not None,
                "created": self.created.isoformat(),
                "finished": self.finished.isoformat() if self.finished else None}


class AuditRow(Base):
    """One action that changed something, and who did it (the token's public id and role)."""

    __tablename__ = "audit"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)
    token_id: Mapped[str] = mapped_column(String(16))
    role: Mapped[str] = mapped_column(String(16))
    label: Mapped[str] = mapped_column(String(64), default="")
    action: Mapped[str] = mapped_column(String(32))
    subject_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    run_id: Mapped[int | None] = mapped_column(Integer, nullable=True)

    def to_dict(self) -> dict[str, Any]:
        return {"at": self.at.isoformat(), "token_id": self.token_id, "role": self.role,
                "label": self.label, "action": self.action, "subject_id": self.subject_id,
                "run_id": self.run_id}


class Catalog:
    def __init__(self, url: str) -> None:
        kw = {"connect_args": {"check_same_thread": False}} if url.startswith("sqlite") else {}
        self.engine = create_engine(url, **kw)
        Base.metadata.create_all(self.engine)
        self._session = sessionmaker(self.engine, expire_on_commit=False)

    def session(self) -> Session:
        return self._session()

    def add_subject(self, **fields) -> SubjectRow:
        with self.session() as s:
            row = SubjectRow(**fields)
            s.add(row)
            s.commit()
            return row

    def subject(self, subject_id: int) -> SubjectRow | None:
        with self.session() as s:
            return s.get(SubjectRow, subject_id)

    def subject_by_code(self, code: str) -> SubjectRow | None:
        with self.session() as s:
            return s.scalars(select(SubjectRow).where(SubjectRow.code == code)).first()

    def subjects(self) -> list[SubjectRow]:
        with self.session() as s:
            return list(s.scalars(select(SubjectRow).order_by(SubjectRow.id)))

    def add_run(self, test: str, subject_id: int, params: dict) -> RunRow:
        with self.session() as s:
            row = RunRow(test=test, subject_id=subject_id, params=params,
                         state=RunRowState.QUEUED)
            s.add(row)
            s.commit()
            return row

    def run(self, run_id: int) -> RunRow | None:
        with self.session() as s:
            return s.get(RunRow, run_id)

    def runs(self, subject_id: int | None = None) -> list[RunRow]:
        with self.session() as s:
            q = select(RunRow).order_by(RunRow.id)
            if subject_id is not None:
                q = q.where(RunRow.subject_id == subject_id)
            return list(s.scalars(q))

    def update_run(self, run_id: int, **fields) -> None:
        with self.session() as s:
            row = s.get(RunRow, run_id)
            if row is None:
                return
            if "state" in fields:  # refused unless the table allows it
                old, new = RunRowState(row.state), RunRowState(fields["state"])
                if new != old and new not in RUN_ROW_TRANSITIONS[old]:
                    raise IllegalTransition(f"run {run_id}: catalog state {old} cannot be "
                                            f"followed by {new}")
                fields = {**fields, "state": str(new)}
            for k, v in fields.items():
                setattr(row, k, json.loads(json.dumps(v)) if isinstance(v, dict) else v)
            s.commit()

    def add_audit(self, *, token_id: str, role: str, label: str, action: str,
                  subject_id: int | None = None, run_id: int | None = None) -> AuditRow:
        with self.session() as s:
            row = AuditRow(token_id=token_id, role=role, label=label, action=action,
                           subject_id=subject_id, run_id=run_id)
            s.add(row)
            s.commit()
            return row

    def audit(self, run_id: int | None = None) -> list[AuditRow]:
        """The trail, oldest first; of one run if ``run_id`` is given."""
        with self.session() as s:
            q = select(AuditRow).order_by(AuditRow.id)
            if run_id is not None:
                q = q.where(AuditRow.run_id == run_id)
            return list(s.scalars(q))
