"""What more than one ``bench`` command shares: options (typer) and the end of a batch."""

from __future__ import annotations

from typing import Any

import typer
from rich.console import Console

__all__ = ["PILOT_DISPLAY", "SCHEDULER", "WORKERS", "display_url", "end_of_batch",
           "open_display"]

SCHEDULER = typer.Option(None, "--scheduler", help="a dask scheduler, e.g. tcp://HOST:8786 "
                         "[default: DASK_SCHEDULER_ADDRESS, else a LocalCluster]")
WORKERS = typer.Option(None, "--workers", min=1, help="LocalCluster workers [default: the "
                       "cores]")
PILOT_DISPLAY = typer.Option(None, "--pilot-display", help="the lab's lidia display: "
                             "udp://HOST:PORT, where `lidia rpctask` listens (rpctask "
                             "datagrams, 50 per second of rig time)")


def display_url(url: str | None) -> None:
    """A ``--pilot-display`` that is no ``udp://HOST:PORT`` is refused before anything
    moves (exit 2, naming it)."""
    if url is None:
        return
    from drivers.rpctask import parse_udp_url

    try:
        parse_udp_url(url)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--pilot-display") from None


def open_display(console: Console, session: Any, url: str | None) -> Any:
    """The pilot's display of a command's session (:meth:`bench.session.Session.open_display`):
    the UDP display ``url`` names, else the rig configuration's; none if neither names one (a
    command serves no page). Its losses are said on ``console``."""
    if url is None and session.rig.config.pilot_display.udp is None:
        return None
    try:
        return session.open_display(url, page_required=False, notify=lambda m: console.print(
            f"[yellow]pilot display:[/yellow] {m}", highlight=False))
    except ValueError as exc:
        console.print(f"[red]cannot run:[/red] {exc}")
        raise typer.Exit(2) from exc


def end_of_batch(console: Console, outcome: Any, ran: str, more: str = "") -> None:
    """Say how many of a batch's tasks (a sweep's runs, a study's sessions) ran (of those,
    how many again, filed before by another software version or protocol), were filed before
    and failed, then ``more``; exit 1 if any failed."""
    again = f" ({len(outcome.stale)} of them again: filed by another software version or " \
        "protocol)" if outcome.stale else ""
    console.print(f"{len(outcome.done)} {ran}{again}, {len(outcome.skipped)} filed before, "
                  f"{len(outcome.failed)} failed{more}")
    if outcome.failed:
        raise typer.Exit(1)
