"""Command-line options more than one ``bench`` command takes (typer)."""

from __future__ import annotations

import typer

__all__ = ["SCHEDULER", "WORKERS"]

SCHEDULER = typer.Option(None, "--scheduler", help="a dask scheduler, e.g. tcp://HOST:8786 "
                         "[default: DASK_SCHEDULER_ADDRESS, else a LocalCluster]")
WORKERS = typer.Option(None, "--workers", min=1, help="LocalCluster workers [default: the "
                       "cores]")
