"""The catalog's store: opens (and migrates) the database, and every read and write the
service and the command line make."""

from __future__ import annotations

import datetime as dt
import json
from importlib import resources
from collections.abc import Callable
from typing import Any

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from sqlalchemy import create_engine, func, inspect, select
from sqlalchemy.engine import Engine
from sqlalchemy.exc import ArgumentError, DBAPIError, NoSuchModuleError
from sqlalchemy.orm import Session, sessionmaker

from bench.catalog.schema import (RUN_ROW_TRANSITIONS, AuditRow, ConsentRow, ExposureRow,
                                  PredictionRow, RunRevisionRow, RunRow, RunRowState,
                                  SubjectRow, names_a_row, now_utc)
from bench.catalog.search import RunFilter
from protocols.states import IllegalTransition

__all__ = ["FIRST_REVISION", "Catalog", "CatalogError", "CatalogOutdated", "head_revision",
           "schema_revision"]

#: The schema before the catalog was versioned (what an unversioned catalog is stamped as).
FIRST_REVISION = "0001"


class CatalogError(RuntimeError):
    """The catalog cannot be opened: a URL that names no driver or cannot connect."""


class CatalogOutdated(CatalogError):
    """The catalog's schema is older than this software's: only ``bench catalog migrate``
    (or ``bench serve``, which says so) upgrades it."""


def _alembic(connection) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location",
                        str(resources.files("bench.catalog").joinpath("migrations")))
    cfg.attributes["connection"] = connection
    return cfg


def head_revision() -> str:
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(_alembic(None)).get_current_head()


def _engine(url: str) -> Engine:
    kw: dict[str, Any] = {}
    if url.startswith("sqlite"):
        kw["connect_args"] = {"check_same_thread": False}
    elif url.startswith("postgresql"):
        kw["connect_args"] = {"connect_timeout": 5}
    try:
        return create_engine(url, **kw)
    except (ArgumentError, NoSuchModuleError) as exc:
        raise CatalogError(f"database URL {_safe(url)!r}: {exc}") from None


def _safe(url: str) -> str:
    """The URL without its password."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        return url


def schema_revision(engine: Engine) -> str | None:
    """The catalog's schema revision: ``""`` for an empty database, the first revision for
    an unversioned catalog (tables, no version)."""
    with engine.connect() as conn:
        tables = set(inspect(conn).get_table_names())
        current = MigrationContext.configure(conn).get_current_revision() or ""
    return FIRST_REVISION if not current and "runs" in tables else current


def _migrate(engine: Engine) -> str:
    """Bring the database to the head schema; an unversioned catalog (tables, no version) is
    the first schema. Returns the revision it was at (``""`` for an empty database)."""
    with engine.begin() as conn:
        tables = set(inspect(conn).get_table_names())
        before = MigrationContext.configure(conn).get_current_revision() or ""
        cfg = _alembic(conn)
        if not before and "runs" in tables:
            command.stamp(cfg, FIRST_REVISION)
            before = FIRST_REVISION
        command.upgrade(cfg, "head")
    return before


class Catalog:
    """Subjects, consents, runs, revisions, exposures and the audit trail on one database.

    Opening never changes an existing schema unless asked (``migrate=True``: ``bench catalog
    migrate``, ``bench serve``); a catalog older than this software is refused with
    :class:`CatalogOutdated`, which names the command that upgrades it. An empty database is
    given the schema (a new catalog, nothing to migrate)."""

    def __init__(self, url: str, *, migrate: bool = False) -> None:
        self.engine = _engine(url)
        head = head_revision()
        try:
            found = schema_revision(self.engine)
            if found not in ("", head) and not migrate:
                raise CatalogOutdated(
                    f"the catalog {_safe(url)!r} has schema revision {found}, this software "
                    f"works on {head}: upgrade it first with `bench catalog migrate "
                    f"--database-url {_safe(url)}` (or start `bench serve`, which does)")
            self.migrated_from = _migrate(self.engine) if found != head else head
        except DBAPIError as exc:
            raise CatalogError(f"database {_safe(url)!r} cannot be opened: "
                               f"{str(exc.orig).strip().splitlines()[0]}") from None
        self._session = sessionmaker(self.engine, expire_on_commit=False)

    def session(self) -> Session:
        return self._session()

    # -- subjects ----------------------------------------------------------------------------

    def add_subject(self, **fields) -> SubjectRow:
        with self.session() as s:
            row = SubjectRow(**fields)
            s.add(row)
            s.commit()
            return row

    def subject(self, subject_id: int) -> SubjectRow | None:
        if not names_a_row(subject_id):
            return None
        with self.session() as s:
            return s.get(SubjectRow, subject_id)

    def subject_by_code(self, code: str) -> SubjectRow | None:
        with self.session() as s:
            return s.scalars(select(SubjectRow).where(SubjectRow.code == code)).first()

    def subjects(self) -> list[SubjectRow]:
        with self.session() as s:
            return list(s.scalars(select(SubjectRow).order_by(SubjectRow.id)))

    def add_consent(self, subject_id: int, date: dt.date, protocol_version: str,
                    recorded_by: str) -> ConsentRow:
        with self.session() as s:
            row = ConsentRow(subject_id=subject_id, date=date,
                             protocol_version=protocol_version, recorded_by=recorded_by)
            s.add(row)
            s.commit()
            return row

    def consents(self, subject_id: int) -> list[ConsentRow]:
        if not names_a_row(subject_id):
            return []
        with self.session() as s:
            return list(s.scalars(select(ConsentRow).where(ConsentRow.subject_id == subject_id)
                                  .order_by(ConsentRow.id)))

    # -- runs --------------------------------------------------------------------------------

    def add_run(self, test: str, subject_id: int, params: dict, **context) -> RunRow:
        """A queued run; ``context``: study, session, task, lever_name, lever, calibration,
        software, excitation."""
        with self.session() as s:
            row = RunRow(test=test, subject_id=subject_id, params=params,
                         state=RunRowState.QUEUED, **context)
            s.add(row)
            s.commit()
            return row

    def run(self, run_id: int) -> RunRow | None:
        if not names_a_row(run_id):
            return None
        with self.session() as s:
            return s.get(RunRow, run_id)

    def runs(self, subject_id: int | None = None) -> list[RunRow]:
        if subject_id is not None and not names_a_row(subject_id):
            return []
        with self.session() as s:
            q = select(RunRow).order_by(RunRow.id)
            if subject_id is not None:
                q = q.where(RunRow.subject_id == subject_id)
            return list(s.scalars(q))

    def update_run(self, run_id: int, **fields) -> None:
        """Change a run's columns in one transaction; a state change holds the run's row
        (``SELECT … FOR UPDATE`` where the database has it) from the check to the commit, so
        of two concurrent transitions one wins and the other sees its result."""
        with self.session() as s:
            row = s.get(RunRow, run_id, with_for_update="state" in fields)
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

    def search(self, where: RunFilter, *, limit: int | None = None, offset: int = 0
               ) -> tuple[list[RunRow], int]:
        """The runs ``where`` selects, oldest first, a page of them, and how many in all."""
        q = where.apply(select(RunRow))
        with self.session() as s:
            total = s.scalar(select(func.count()).select_from(q.order_by(None).subquery()))
            q = q.order_by(RunRow.id).offset(offset)
            if limit is not None:
                q = q.limit(limit)
            return list(s.scalars(q)), int(total or 0)

    def set_validity(self, run_id: int, valid: bool, why: str, *, token_id: str,
                     role: str, label: str = "", audit_action: str | None = None
                     ) -> RunRevisionRow:
        """Mark a run valid or not; the state before is kept as a revision (who, when, why),
        and with ``audit_action`` the audit entry is written in the same transaction."""
        with self.session() as s:
            row = s.get(RunRow, run_id, with_for_update=True)
            if row is None:
                raise KeyError(f"no run {run_id}")
            rev = RunRevisionRow(run_id=run_id, token_id=token_id, role=role,
                                 valid_before=row.valid, reason_before=row.valid_reason,
                                 valid_after=valid, why=why)
            row.valid, row.valid_reason = valid, "" if valid else why
            s.add(rev)
            if audit_action is not None:
                s.add(AuditRow(token_id=token_id, role=role, label=label, action=audit_action,
                               subject_id=row.subject_id, run_id=run_id))
            s.commit()
            return rev

    def revisions(self, run_id: int) -> list[RunRevisionRow]:
        if not names_a_row(run_id):
            return []
        with self.session() as s:
            return list(s.scalars(select(RunRevisionRow).where(RunRevisionRow.run_id == run_id)
                                  .order_by(RunRevisionRow.id)))

    # -- exposure ----------------------------------------------------------------------------

    def add_exposure(self, **fields) -> ExposureRow:
        with self.session() as s:
            row = ExposureRow(**fields)
            s.add(row)
            s.commit()
            return row

    def exposures(self, subject_id: int, day: dt.date) -> list[ExposureRow]:
        if not names_a_row(subject_id):
            return []
        with self.session() as s:
            return list(s.scalars(select(ExposureRow).where(
                ExposureRow.subject_id == subject_id, ExposureRow.day == day)
                .order_by(ExposureRow.id)))

    # -- predictions -------------------------------------------------------------------------

    def add_prediction(self, write: Callable[[int, dt.datetime], str], *, subject_id: int,
                       bdft_run: int, fdft_run: int, compare_run: int | None, token_id: str,
                       role: str, label: str = "") -> PredictionRow:
        """File a prediction and its audit entry in one transaction: the row takes its id
        from the database, ``write(id, created)`` writes the document and returns its path
        (if it raises, nothing is filed)."""
        with self.session() as s:
            row = PredictionRow(subject_id=subject_id, bdft_run=bdft_run, fdft_run=fdft_run,
                                compare_run=compare_run, token_id=token_id, path="",
                                created=now_utc())
            s.add(row)
            s.flush()
            row.path = write(row.id, row.created)
            s.add(AuditRow(token_id=token_id, role=role, label=label,
                           action="prediction_made", subject_id=subject_id, run_id=bdft_run))
            s.commit()
            return row

    def prediction(self, prediction_id: int) -> PredictionRow | None:
        if not names_a_row(prediction_id):
            return None
        with self.session() as s:
            return s.get(PredictionRow, prediction_id)

    def predictions(self) -> list[PredictionRow]:
        with self.session() as s:
            return list(s.scalars(select(PredictionRow).order_by(PredictionRow.id)))

    # -- audit -------------------------------------------------------------------------------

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
        if run_id is not None and not names_a_row(run_id):
            return []
        with self.session() as s:
            q = select(AuditRow).order_by(AuditRow.id)
            if run_id is not None:
                q = q.where(AuditRow.run_id == run_id)
            return list(s.scalars(q))
