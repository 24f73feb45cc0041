"""What more than one ``bench`` command shares: options (typer) and the end of a batch."""

from __future__ import annotations

from typing import Any

import typer
from rich.console import Console

__all__ = ["SCHEDULER", "WORKERS", "end_of_batch"]

SCHEDULER = typer.Option(None, "--scheduler", help="a dask scheduler, e.g. tcp://HOST:8786 "
                         "[default: DASK_SCHEDULER_ADDRESS, else a LocalCluster]")
WORKERS = typer.Option(None, "--workers", min=1, help="LocalCluster workers [default: the "
                       "cores]")


def end_of_batch(console: Console, outcome: Any, ran: str, more: str = "") -> None:
    """Say how many of a batch's tasks (a sweep's runs, a study's sessions) ran, were filed
    before and failed, then ``more``; exit 1 if any failed."""
    console.print(f"{len(outcome.done)} {ran}, {len(outcome.skipped)} filed before, "
                  f"{len(outcome.failed)} failed{more}")
    if outcome.failed:
        raise typer.Exit(1)
