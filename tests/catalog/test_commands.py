"""``bench catalog``: search with filters, exports read back by their standard readers,
invalidation with a revision, and bad input said plainly (exit 2)."""

from __future__ import annotations

import csv
import datetime as dt

import pyarrow.parquet as pq
from typer.testing import CliRunner

from bench.catalog import Catalog
from bench.cli import app


def _catalog(url: str) -> Catalog:
    cat = Catalog(url)
    s1 = cat.add_subject(code="S01", sex="female", age_years=26, mass_kg=53, height_m=1.72)
    s2 = cat.add_subject(code="S02", sex="male", age_years=41, mass_kg=82, height_m=1.81)
    when = dt.datetime(2027, 6, 1, tzinfo=dt.timezone.utc)
    for i, (subject, task, lever) in enumerate([(s1, "relax", "proto-B"), (s1, "force", "proto-B"),
                                                (s2, "relax", "proto-B"), (s2, "relax", "paper")]):
        row = cat.add_run("bdft", subject.id, {}, study="lab-2027", session=1, task=task,
                          lever_name=lever, created=when + dt.timedelta(days=i),
                          recording=f"/data/run-{i + 1}.mcap")
        cat.update_run(row.id, state="running")
        cat.update_run(row.id, state="done")
    return cat


def test_search_exports_and_invalidate(database_url, tmp_path):
    _catalog(database_url)
    cli = CliRunner()
    base = ["--database-url", database_url]
    out = cli.invoke(app, ["catalog", "invalidate", "3", "--reason", "pilot sneezed", *base])
    assert out.exit_code == 0, out.output
    assert "revision 1" in out.output
    csv_path, pq_path = tmp_path / "runs.csv", tmp_path / "runs.parquet"
    out = cli.invoke(app, ["catalog", "search", "--task", "relax", "--lever", "proto-B",
                           "--since", "2027-06-01", "--valid", "--csv", str(csv_path),
                           "--parquet", str(pq_path), *base])
    assert out.exit_code == 0, out.output
    assert "1 of 1 runs" in out.output
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["id"], r["subject"], r["task"], r["valid"]) for r in rows] == [
        ("1", "S01", "relax", "True")]
    table = pq.read_table(pq_path).to_pylist()
    assert [(r["id"], r["subject"], r["recording"]) for r in table] == [(1, "S01",
                                                                          "/data/run-1.mcap")]
    out = cli.invoke(app, ["catalog", "search", "--task", "relax", *base])
    assert "3 of 3 runs" in out.output  # the invalid run is there without --valid


def test_bad_input_is_said_plainly(tmp_path):
    url = f"sqlite:///{tmp_path / 'c.sqlite'}"
    _catalog(url)
    cli = CliRunner()
    for args, says in [
        (["catalog", "search", "--since", "2027-02-30"], "--since"),
        (["catalog", "search", "--since", "yesterday"], "--since"),
        (["catalog", "search", "--task", "resist"], "--task"),
        (["catalog", "search", "--colour", "red"], "No such option"),
        (["catalog", "invalidate", "99", "--reason", "typo"], "no run 99"),
        (["catalog", "invalidate", "1", "--reason", "x"], "--reason"),
    ]:
        out = cli.invoke(app, [*args, "--database-url", url])
        assert out.exit_code == 2, (args, out.output)
        assert says in " ".join(out.output.split()), (args, out.output)
        assert out.exception is None or isinstance(out.exception, SystemExit)
    out = cli.invoke(app, ["catalog", "search", "--database-url",
                           "postgresql+psycopg://u:pw@127.0.0.1:1/none"])
    assert out.exit_code == 2 and "cannot be opened" in out.output and "pw" not in out.output
    out = cli.invoke(app, ["catalog", "search", "--data", str(tmp_path / "none")])
    assert out.exit_code == 2 and "no catalog at" in " ".join(out.output.split())


def test_only_migrate_upgrades_an_older_catalog(tmp_path):
    """A catalog of the first schema: a search refuses it (exit 2, naming the command to
    run) and leaves it as it was; ``bench catalog migrate`` upgrades it; a search then works."""
    from alembic import command

    from bench.catalog.store import _alembic, head_revision, schema_revision

    url = f"sqlite:///{tmp_path / 'old.sqlite'}"
    cat = _catalog(url)
    with cat.engine.begin() as conn:  # back to the first schema, runs and all
        command.downgrade(_alembic(conn), "0001")
    cli = CliRunner()
    out = cli.invoke(app, ["catalog", "search", "--database-url", url])
    assert out.exit_code == 2
    said = " ".join(out.output.split())
    assert "schema revision 0001" in said and "bench catalog migrate --database-url" in said
    assert schema_revision(cat.engine) == "0001"  # a read changed nothing
    out = cli.invoke(app, ["catalog", "migrate", "--database-url", url])
    assert out.exit_code == 0, out.output
    assert f"migrated from schema revision 0001 to {head_revision()}" in out.output
    out = cli.invoke(app, ["catalog", "search", "--database-url", url])
    assert out.exit_code == 0, out.output
    assert "nothing to do" in cli.invoke(app, ["catalog", "migrate", "--database-url",
                                               url]).output


def test_the_service_upgrades_an_older_catalog_at_start_and_says_so(tmp_path, caplog):
    from alembic import command

    from bench.catalog.store import _alembic, head_revision, schema_revision
    from bench.service.api import create_app
    from bench.service.config import ServiceConfig

    url = f"sqlite:///{tmp_path / 'old.sqlite'}"
    cat = _catalog(url)
    with cat.engine.begin() as conn:
        command.downgrade(_alembic(conn), "0001")
    with caplog.at_level("WARNING", logger="bench.service.api"):
        create_app(ServiceConfig(data_dir=tmp_path / "data", database_url=url,
                                 tokens_file=tmp_path / "tokens.json"))
    assert schema_revision(cat.engine) == head_revision()
    assert f"schema migrated from revision 0001 to {head_revision()}" in caplog.text
