"""The catalog on SQLite and on a throw-away PostgreSQL server: searches, validity revisions,
migrations from the unversioned schema, and the schema's agreement with its migrations."""

from __future__ import annotations

import datetime as dt
import itertools
import json
import re

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import (JSON, DateTime, Float, ForeignKey, Integer, String, Text, create_engine,
                        inspect)
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column

from bench.catalog import Catalog, CatalogError, RunRow
from bench.catalog.schema import Base
from bench.catalog.search import RunFilter
from bench.catalog.store import CatalogOutdated, head_revision

UTC = dt.timezone.utc
STUDIES, TASKS, TESTS, LEVERS = ("s-a", "s-b", None), ("position", "relax", "force"), \
    ("fdft", "b2fol", "bdft"), ("paper-table-1", "proto-B")


def _fill(cat: Catalog, n: int = 120) -> list[dict]:
    """``n`` runs of two subjects over every combination; returns what was filed."""
    subjects = [cat.add_subject(code=c, sex="female", age_years=30, mass_kg=60, height_m=1.7)
                for c in ("S01", "S02")]
    combos = itertools.cycle(itertools.product(STUDIES, TASKS, TESTS, LEVERS))
    filed = []
    for i in range(n):
        study, task, test, lever = next(combos)
        subject = subjects[i % 2]
        created = dt.datetime(2027, 5, 1, tzinfo=UTC) + dt.timedelta(days=i)
        row = cat.add_run(test, subject.id, {"task": task}, study=study, session=1 + i % 2,
                          task=task, lever_name=lever, created=created)
        filed.append({"id": row.id, "subject": subject.code, "study": study, "task": task,
                      "test": test, "lever": lever, "created": created, "valid": True})
    for f in filed[::7]:
        cat.set_validity(f["id"], False, "grip slipped", token_id="tok1", role="operator")
        f["valid"] = False
    return filed


def _expected(filed: list[dict], where: RunFilter) -> list[int]:
    def keep(f: dict) -> bool:
        return all([
            where.study is None or f["study"] == where.study,
            where.subject is None or f["subject"] == where.subject,
            where.task is None or f["task"] == where.task,
            where.test is None or f["test"] == where.test,
            where.lever is None or f["lever"] == where.lever,
            where.since is None or f["created"].date() >= where.since,
            where.valid is None or f["valid"] == where.valid])
    return [f["id"] for f in filed if keep(f)]


SEARCHES = [
    RunFilter(),
    RunFilter(study="s-a"),
    RunFilter(task="relax", test="bdft", lever="proto-B", since=dt.date(2027, 6, 1),
              valid=True),
    RunFilter(subject="S02", valid=False),
    RunFilter(study="s-b", task="force", since=dt.date(2027, 8, 15)),
    RunFilter(lever="nobody's"),
]


def test_searches_select_the_same_runs_on_every_engine(database_url):
    cat = Catalog(database_url)
    filed = _fill(cat)
    for where in SEARCHES:
        rows, total = cat.search(where)
        assert [r.id for r in rows] == _expected(filed, where), where
        assert total == len(rows)
    # pages: oldest first, no run twice, none left out
    where = RunFilter(task="relax")
    pages = [cat.search(where, limit=7, offset=o)[0] for o in range(0, 50, 7)]
    assert [r.id for p in pages for r in p] == _expected(filed, where)


def test_invalidating_keeps_the_old_state_as_a_revision(database_url):
    cat = Catalog(database_url)
    s = cat.add_subject(code="S01", sex="male", age_years=40, mass_kg=80, height_m=1.8)
    run = cat.add_run("bdft", s.id, {}, task="relax")
    cat.set_validity(run.id, False, "seat belt loose", token_id="abcd1234", role="operator")
    cat.set_validity(run.id, True, "belt was fine: video checked", token_id="ef567890",
                     role="admin")
    cat.set_validity(run.id, False, "pilot coughed at 4 min", token_id="abcd1234",
                     role="operator")
    revs = [r.to_dict() for r in cat.revisions(run.id)]
    assert [(r["valid_before"], r["valid_after"], r["token_id"]) for r in revs] == [
        (True, False, "abcd1234"), (False, True, "ef567890"), (True, False, "abcd1234")]
    assert revs[1]["reason_before"] == "seat belt loose" and revs[2]["reason_before"] == ""
    row = cat.run(run.id)
    assert (row.valid, row.valid_reason) == (False, "pilot coughed at 4 min")
    assert cat.search(RunFilter(valid=True))[1] == 0
    assert [r.id for r in cat.search(RunFilter(valid=False))[0]] == [run.id]


class _Old(DeclarativeBase):
    """The catalog as the code before migrations wrote it (bench/service/catalog.py at
    fc62f69), tables created by ``create_all`` with no version."""


class _OldSubject(_Old):
    __tablename__ = "subjects"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    code: Mapped[str] = mapped_column(String(32), unique=True)
    sex: Mapped[str] = mapped_column(String(8))
    age_years: Mapped[float] = mapped_column(Float)
    mass_kg: Mapped[float] = mapped_column(Float)
    height_m: Mapped[float] = mapped_column(Float)
    notes: Mapped[str] = mapped_column(Text, default="")
    created: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))


class _OldRun(_Old):
    __tablename__ = "runs"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    test: Mapped[str] = mapped_column(String(8))
    subject_id: Mapped[int] = mapped_column(ForeignKey("subjects.id"))
    state: Mapped[str] = mapped_column(String(16))
    reason: Mapped[str] = mapped_column(Text, default="")
    params: Mapped[dict] = mapped_column(JSON, default=dict)
    progress: Mapped[dict] = mapped_column(JSON, default=dict)
    summary: Mapped[dict] = mapped_column(JSON, default=dict)
    recording: Mapped[str | None] = mapped_column(Text, nullable=True)
    frf_path: Mapped[str | None] = mapped_column(Text, nullable=True)
    created: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    finished: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class _OldAudit(_Old):
    __tablename__ = "audit"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    token_id: Mapped[str] = mapped_column(String(16))
    role: Mapped[str] = mapped_column(String(16))
    label: Mapped[str] = mapped_column(String(64), default="")
    action: Mapped[str] = mapped_column(String(32))
    subject_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    run_id: Mapped[int | None] = mapped_column(Integer, nullable=True)


def test_a_catalog_written_before_migrations_is_migrated_on_demand_with_nothing_lost(
        database_url, tmp_path):
    frf = tmp_path / "run-2-bdft.frf.json"
    frf.write_text(json.dumps({"run": {"task": "force", "software": "0.1.0",
                                       "lever": {"length_m": 0.5}}}))
    engine = create_engine(database_url)
    _Old.metadata.create_all(engine)
    t0 = dt.datetime(2026, 11, 3, 9, 30, tzinfo=UTC)
    with Session(engine) as s:
        s.add(_OldSubject(id=1, code="S01", sex="female", age_years=26, mass_kg=53,
                          height_m=1.72, notes="paper subject", created=t0))
        s.flush()  # the subject before its runs (no ORM relationship orders them)
        s.add_all([
            _OldRun(id=1, test="cd", subject_id=1, state="done", params={"averages": 8},
                    progress={"state": "done"}, summary={"n_averages": 8},
                    recording="/data/run-1-cd.mcap", frf_path="/data/run-1-cd.frf.json",
                    created=t0, finished=t0 + dt.timedelta(minutes=3)),
            _OldRun(id=2, test="bdft", subject_id=1, state="aborted", reason="e-stop",
                    params={}, progress={}, summary={}, recording="/data/run-2-bdft.mcap",
                    frf_path=str(frf), created=t0 + dt.timedelta(hours=1))])
        s.add(_OldAudit(id=1, at=t0, token_id="abcd1234", role="operator", label="lab",
                        action="run_started", subject_id=1, run_id=1))
        s.commit()
    engine.dispose()

    # a read (a search, bench catalog …) never migrates: it says what to run instead
    with pytest.raises(CatalogOutdated, match=r"schema revision 0001, this software works "
                       rf"on {head_revision()}: upgrade it first with `bench catalog migrate"):
        Catalog(database_url)
    with create_engine(database_url).connect() as conn:
        assert MigrationContext.configure(conn).get_current_revision() is None  # untouched
    cat = Catalog(database_url, migrate=True)
    assert cat.migrated_from == "0001"
    with cat.engine.connect() as conn:
        assert MigrationContext.configure(conn).get_current_revision() == head_revision()
    subject = cat.subject(1)
    assert (subject.code, subject.notes, subject.mass_kg) == ("S01", "paper subject", 53)
    r1, r2 = cat.run(1), cat.run(2)
    assert (r1.params, r1.summary, r1.recording, r1.frf_path) == (
        {"averages": 8}, {"n_averages": 8}, "/data/run-1-cd.mcap", "/data/run-1-cd.frf.json")
    assert r1.finished.replace(tzinfo=r1.finished.tzinfo or UTC) == t0 + dt.timedelta(minutes=3)
    assert (r2.state, r2.reason, r2.recording) == ("aborted", "e-stop", "/data/run-2-bdft.mcap")
    assert (r1.valid, r2.valid) == (True, True)
    # what the FRF file still says is filled in; an unreadable one leaves the column empty
    assert (r2.task, r2.software, r2.lever) == ("force", "0.1.0", {"length_m": 0.5})
    assert (r1.task, r1.software) == (None, None)
    assert [a.action for a in cat.audit()] == ["run_started"]
    # the migrated catalog takes new rows, revisions among them
    cat.set_validity(2, False, "aborted", token_id="abcd1234", role="operator")
    assert len(cat.revisions(2)) == 1
    assert Catalog(database_url).migrated_from == head_revision()  # re-opening: nothing to do


def test_the_tables_are_what_the_migrations_build(database_url):
    cat = Catalog(database_url)
    with cat.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == []
    assert {"ix_runs_study", "ix_runs_task", "ix_runs_lever_name", "ix_runs_created",
            "ix_runs_valid"} <= {i["name"] for i in inspect(cat.engine).get_indexes("runs")}


@pytest.mark.parametrize("url, says", [
    ("mysql+nodriver://x", "database URL 'mysql+nodriver://x'"),
    ("not a url", "database URL 'not a url'"),
    ("postgresql+psycopg://bench:secret@127.0.0.1:1/none", "cannot be opened"),
])
def test_a_database_that_cannot_be_opened_is_said_plainly(url, says):
    with pytest.raises(CatalogError, match=re.escape(says)) as err:
        Catalog(url)
    assert "secret" not in str(err.value)


def test_runs_keep_their_context(database_url):
    cat = Catalog(database_url)
    s = cat.add_subject(code="S09", sex="male", age_years=33, mass_kg=77, height_m=1.8)
    row = cat.add_run("b2fol", s.id, {"task": "force"}, study="lab-2027", session=2,
                      task="force", lever_name="proto-B", lever={"name": "proto-B"},
                      calibration={"angle_rad_per_count": 1e-4}, software="0.1.0",
                      excitation={"h_b2fol": {"kind": "platform", "level_rms": 0.5}})
    back = cat.run(row.id)
    assert (back.study, back.session, back.task, back.lever_name, back.software) == (
        "lab-2027", 2, "force", "proto-B", "0.1.0")
    assert back.excitation["h_b2fol"]["level_rms"] == 0.5
    assert back.calibration == {"angle_rad_per_count": 1e-4}
    assert isinstance(back, RunRow)


def test_of_two_concurrent_transitions_of_a_run_one_wins(database_url):
    """A transition holds the run's row from its check to its commit: while another
    transaction holds it (here, marking the run aborted), a transition to done waits, then
    sees the run aborted and is refused (the API's 409), instead of overwriting it."""
    if not database_url.startswith("postgresql"):
        pytest.skip("row locks: SQLite serialises whole transactions instead")
    import threading

    from sqlalchemy import select

    from bench.catalog import RunRowState
    from protocols.states import IllegalTransition

    cat = Catalog(database_url)
    subject = cat.add_subject(code="S1", sex="female", age_years=30, mass_kg=60, height_m=1.7)
    run = cat.add_run("cd", subject.id, {})
    cat.update_run(run.id, state=RunRowState.RUNNING)
    outcome: dict[str, object] = {}

    def finish() -> None:
        try:
            cat.update_run(run.id, state=RunRowState.DONE)
            outcome["done"] = "won"
        except IllegalTransition as exc:
            outcome["done"] = exc

    with cat.session() as s:  # the abort, holding the row
        row = s.scalars(select(RunRow).where(RunRow.id == run.id).with_for_update()).one()
        worker = threading.Thread(target=finish)
        worker.start()
        worker.join(timeout=1.0)
        assert worker.is_alive()  # the other transition waits for the row
        row.state = str(RunRowState.ABORTED)
        s.commit()
    worker.join(timeout=10)
    assert isinstance(outcome["done"], IllegalTransition), outcome
    assert "aborted cannot be followed by done" in str(outcome["done"])
    assert cat.run(run.id).state == "aborted"
