"""What more than one ``bench`` command shares: options (typer) and the end of a batch."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import typer
from rich.console import Console

from analysis.exposure import A8_ACTION_M_S2, A8_LIMIT_M_S2, VDV_ACTION, VDV_LIMIT

__all__ = ["EXPOSURE_LIMIT", "EXPOSURE_LOG", "OUT", "PILOT_DISPLAY", "SCHEDULER", "SIM_LEVER",
           "SUBJECT", "VDV_LIMIT", "WORKERS", "admit", "campaign_option", "campaign_options",
           "display_url", "end_of_batch", "exposure_guard", "open_display"]

OUT = typer.Option("out", "--out", help="output folder")
SIM_LEVER = typer.Option(None, "--sim-lever", help="the simulated rig's lever: a TOML file "
                         "with a [lever] table (a prototype to measure)")
SCHEDULER = typer.Option(None, "--scheduler", help="a dask scheduler, e.g. tcp://HOST:8786 "
                         "[default: DASK_SCHEDULER_ADDRESS, else a LocalCluster]")
WORKERS = typer.Option(None, "--workers", min=1, help="LocalCluster workers [default: the "
                       "cores]")
PILOT_DISPLAY = typer.Option(None, "--pilot-display", help="the lab's lidia display: "
                             "udp://HOST:PORT, where `lidia rpctask` listens (rpctask "
                             "datagrams, 50 per second of rig time)")


EXPOSURE_LIMIT = typer.Option(A8_ACTION_M_S2, "--exposure-limit", min=0.01, max=A8_LIMIT_M_S2,
                              help="the subject's daily A(8) (ISO 2631-1 W_k) no test may take "
                              "them past, counting what they had today, m/s²")
VDV_LIMIT = typer.Option(VDV_ACTION, "--vdv-limit", min=0.1, max=VDV_LIMIT,
                         help="… and their daily vibration dose value, m/s^1.75")
EXPOSURE_LOG = typer.Option(None, "--exposure-log", help="where the seat exposures are filed "
                            "and today's are read, JSON lines [default: exposure.jsonl in the "
                            "output folder]")
SUBJECT = typer.Option(None, "--subject", help="who sits on the seat: exposure is counted per "
                       "subject and day [default: the --pilot spec, or 'unnamed']")


def campaign_option(name: str) -> Any:
    """The option ``--name`` of campaign option ``name`` (``record_s``: ``--record-s``); its
    help and bounds are :class:`~protocols.options.CampaignOptions`' (it checks them)."""
    from protocols.options import CampaignOptions, bounds

    b = bounds(name)
    low = f"{b['ge']:g} ≤ " if "ge" in b else f"{b['gt']:g} < " if "gt" in b else ""
    high = f" ≤ {b['le']:g}" if "le" in b else ""
    step = f", in steps of {b['multiple_of']:g}" if "multiple_of" in b else ""
    rng = f" [{low}x{high}{step}]" if low or high else ""
    return typer.Option(None, "--" + name.replace("_", "-"),
                        help=f"{CampaignOptions.model_fields[name].description}{rng}")


def campaign_options(console: Console, **values: Any) -> Any:
    """The command line's :class:`~protocols.options.CampaignOptions`; a value or a
    combination it refuses stops the command (exit 2) naming the option and the value."""
    from protocols.options import CampaignOptions

    try:
        return CampaignOptions.parse(values, lambda name: "--" + name.replace("_", "-"))
    except ValueError as exc:
        console.print(f"[red]cannot run:[/red] {exc}", highlight=False)
        raise typer.Exit(2) from exc


def exposure_guard(log: str | Path, subject: str, a8_m_s2: float, vdv_m_s175: float) -> Any:
    """The subject's :class:`~protocols.exposure.ExposureGuard` on the ledger file ``log``."""
    from protocols.exposure import ExposureGuard, ExposureLimits, JsonLinesLedger

    return ExposureGuard(JsonLinesLedger(log), subject,
                         ExposureLimits(a8_m_s2=a8_m_s2, vdv_m_s175=vdv_m_s175))


def admit(console: Console, guard: Any, definitions: Iterable[Any]) -> None:
    """Exit 2, before anything moves, if the tests' exposure bound would take the guard's
    subject past a daily limit (or today's exposure cannot be read)."""
    try:
        guard.admit(definitions)
    except ValueError as exc:  # ExposurePastLimit, or a ledger that cannot be read
        console.print(f"[red]cannot run:[/red] {exc}", highlight=False)
        raise typer.Exit(2) from exc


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
