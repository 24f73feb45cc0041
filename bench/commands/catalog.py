"""``bench catalog``: search the catalog, export what a search selects, mark runs invalid,
and upgrade its schema (the only command besides ``bench serve`` that changes it)."""

from __future__ import annotations

import getpass
from pathlib import Path

import typer
from pydantic import ValidationError
from rich.table import Table

from bench.catalog.search import EXPORT_COLUMNS, RunFilter, export_csv, export_parquet, table_rows
from bench.catalog.store import Catalog, CatalogError, head_revision
from bench.commands.console import console

__all__ = ["catalog_app"]

catalog_app = typer.Typer(help="The catalog: search, export, validity, migrate.",
                          no_args_is_help=True)

_URL = typer.Option(None, "--database-url", help="SQLAlchemy URL, e.g. postgresql+psycopg://"
                    "USER@HOST/DB [default: the service's: DATA/catalog.sqlite]")
_DATA = typer.Option("data", "--data", help="the service's data directory (its SQLite catalog)")
_SERVICE = typer.Option(None, "--service-config", help="service TOML: its database_url and data")
#: the command line's options, by the filter field each sets
_OPTION = {"study": "--study", "subject": "--subject", "task": "--task", "test": "--test",
           "lever": "--lever", "since": "--since", "valid": "--valid"}


def _open(url: str | None, data: str, service_config: str | None, *,
          migrate: bool = False) -> Catalog:
    try:
        if url is None and service_config is not None:
            from bench.service.config import load_service_config

            cfg = load_service_config(service_config)
            url = cfg.db_url
        if url is None:
            db = Path(data) / "catalog.sqlite"
            if not db.exists():
                raise CatalogError(f"no catalog at {db} (give --data, --database-url or "
                                   "--service-config)")
            url = f"sqlite:///{db.resolve()}"
        return Catalog(url, migrate=migrate)
    except (CatalogError, ValueError) as exc:
        console.print(f"[red]cannot open the catalog:[/red] {exc}")
        raise typer.Exit(2) from exc


@catalog_app.command("search")
def search(
    study: str = typer.Option(None, "--study"), subject: str = typer.Option(None, "--subject",
                                                                           help="subject code"),
    task: str = typer.Option(None, "--task", help="position, relax or force"),
    test: str = typer.Option(None, "--test"),
    lever: str = typer.Option(None, "--lever", help="the lever's name"),
    since: str = typer.Option(None, "--since", help="created on or after, YYYY-MM-DD (UTC)"),
    valid: bool = typer.Option(False, "--valid", help="valid runs only"),
    limit: int = typer.Option(None, "--limit", min=1, help="at most this many rows"),
    csv_path: str = typer.Option(None, "--csv", help="write the rows to this CSV file"),
    parquet_path: str = typer.Option(None, "--parquet", help="… and/or this Parquet file"),
    database_url: str = _URL, data: str = _DATA, service_config: str = _SERVICE,
) -> None:
    """The runs the filters select, oldest first, as a table (and CSV or Parquet)."""
    try:
        where = RunFilter(study=study, subject=subject, task=task, test=test, lever=lever,
                          since=since, valid=True if valid else None)
    except ValidationError as exc:
        for e in exc.errors(include_url=False):
            field = str(e["loc"][0]) if e["loc"] else ""
            console.print(f"[red]bad filter[/red] {_OPTION.get(field, field)}: "
                          f"{e['msg'].removeprefix('Value error, ')}")
        raise typer.Exit(2) from exc
    cat = _open(database_url, data, service_config)
    runs, total = cat.search(where, limit=limit)
    rows = table_rows(runs, {s.id: s.code for s in cat.subjects()})
    table = Table(title=f"{len(rows)} of {total} runs")
    shown = [c for c in EXPORT_COLUMNS if c not in ("recording", "frf_path", "finished")]
    for col in shown:
        table.add_column(col)
    for r in rows:
        table.add_row(*("" if r[c] is None else str(r[c])[:19] if c == "created" else str(r[c])
                        for c in shown))
    console.print(table)
    if csv_path:
        export_csv(rows, Path(csv_path))
        console.print(f"CSV: {csv_path}")
    if parquet_path:
        export_parquet(rows, Path(parquet_path))
        console.print(f"Parquet: {parquet_path}")


def _set_validity(run: int, valid: bool, reason: str, database_url, data, service_config) -> None:
    if len(reason.strip()) < 3:
        console.print("[red]--reason[/red]: say why, in three characters or more")
        raise typer.Exit(2)
    cat = _open(database_url, data, service_config)
    row = cat.run(run)
    if row is None:
        console.print(f"[red]no run {run}[/red] in the catalog")
        raise typer.Exit(2)
    if row.state in ("queued", "running"):
        console.print(f"[red]run {run} is {row.state}[/red]: its validity is set once it ends")
        raise typer.Exit(2)
    who = f"cli:{getpass.getuser()}"[:16]
    cat.set_validity(run, valid, reason, token_id=who, role="cli", label="bench catalog",
                     audit_action="validity_changed")  # one transaction
    console.print(f"run {run}: {'valid' if valid else 'invalid'} ({reason}); the state before "
                  f"is kept as revision {len(cat.revisions(run))}")


_REASON = typer.Option(..., "--reason", help="why (kept with the revision)")


@catalog_app.command("migrate")
def migrate(database_url: str = _URL, data: str = _DATA, service_config: str = _SERVICE
            ) -> None:
    """Upgrade the catalog's schema to this software's (every other command but bench serve
    refuses an older one)."""
    cat = _open(database_url, data, service_config, migrate=True)
    head = head_revision()
    if cat.migrated_from == head:
        console.print(f"the catalog is at schema revision {head}: nothing to do")
    else:
        console.print(f"the catalog was migrated from schema revision "
                      f"{cat.migrated_from or '(empty)'} to {head}")


@catalog_app.command("invalidate")
def invalidate(run: int = typer.Argument(..., help="the run's id"), reason: str = _REASON,
               database_url: str = _URL, data: str = _DATA, service_config: str = _SERVICE
               ) -> None:
    """Mark a run invalid; searches with --valid leave it out, its old state is kept."""
    _set_validity(run, False, reason, database_url, data, service_config)


@catalog_app.command("validate")
def validate(run: int = typer.Argument(..., help="the run's id"), reason: str = _REASON,
             database_url: str = _URL, data: str = _DATA, service_config: str = _SERVICE
             ) -> None:
    """Mark a run valid again, saying why."""
    _set_validity(run, True, reason, database_url, data, service_config)
