"""``bench study``: run a study on the simulated rig, one session on a rig, and the report."""

from __future__ import annotations

from pathlib import Path

import typer

from analysis.subject import Anthropometry
from bench.commands.console import console
from bench.commands.options import (EXPOSURE_LIMIT, EXPOSURE_LOG, PILOT_DISPLAY, SCHEDULER,
                                    VDV_LIMIT, WORKERS, admit, display_url, end_of_batch,
                                    exposure_guard, open_display)
from bench.study.design import StudyError, StudyFile, check_protocol, load_study, task_order

__all__ = ["study_app"]

study_app = typer.Typer(help="Studies: many pilots, tasks and sessions.", no_args_is_help=True)


def _load(file: str) -> StudyFile:
    try:
        return load_study(file)
    except StudyError as exc:
        console.print(f"[red]cannot run the study:[/red] {exc}")
        raise typer.Exit(2) from exc


@study_app.command("run")
def study_run(
    file: str = typer.Argument(..., help="the study file (TOML)"),
    out: str = typer.Option(..., "--out", help="where the sessions are filed"),
    scheduler: str = SCHEDULER,
    workers: int = WORKERS,
    serial: bool = typer.Option(False, "--serial", help="no cluster: one session after another"),
    resume: bool = typer.Option(False, "--resume", help="skip the sessions already filed"),
) -> None:
    """Every virtual pilot's every session on the simulated rig, then the report."""
    from bench.study.report import write_study_report
    from bench.study.runner import run_study
    from bench.sweep.design import SweepError
    from bench.sweep.engine import connect, disconnect

    study = _load(file)
    if study.population is None:
        console.print(f"[red]cannot run the study:[/red] {file}: population: the simulated rig "
                      "runs virtual pilots; a study of listed subjects runs one session at a "
                      "time (bench study session)")
        raise typer.Exit(2)
    try:
        client = None if serial else connect(scheduler, n_workers=workers)
    except SweepError as exc:
        console.print(f"[red]cannot run the study:[/red] {exc}")
        raise typer.Exit(2) from exc
    try:
        outcome = run_study(study, Path(out), client=client, resume=resume,
                            on_done=lambda name, err: console.print(
                                f"{name}: {'done' if err is None else f'[red]failed[/red] {err}'}"))
    finally:
        disconnect(client)
    end_of_batch(console, outcome, "sessions run")
    js, page = write_study_report(Path(out), study.name)
    console.print(f"study: {js}\nreport: {page}")


@study_app.command("session")
def study_session(
    file: str = typer.Argument(..., help="the study file (TOML)"),
    subject: str = typer.Option(..., "--subject", help="the subject's code, as the study lists it"),
    session: int = typer.Option(..., "--session", min=1, help="the session's number"),
    out: str = typer.Option(..., "--out", help="the study's folder"),
    can_url: str = typer.Option(None, "--can", help="external rig: CAN URL"),
    mavlink: str = typer.Option(None, "--mavlink", help="external rig: MAVLink URL"),
    config: str = typer.Option(None, "--config", help="external rig: configuration TOML"),
    yes: bool = typer.Option(False, "--yes", help="external rig: confirm every operator step"),
    signal: str = typer.Option(None, "--signal", help="must be the study's"),
    averages: int = typer.Option(None, "--averages", help="must be the study's"),
    precision_db: float = typer.Option(None, "--precision-db", help="must be the study's"),
    pilot_display: str = PILOT_DISPLAY,
    exposure_limit: float = EXPOSURE_LIMIT,
    vdv_limit: float = VDV_LIMIT,
    exposure_log: str = EXPOSURE_LOG,
) -> None:
    """One session of a listed subject on a rig: CD, then the pilot tests of every task in
    the subject's counterbalanced order, filed under the study."""
    from bench.session import open_session
    from bench.study.runner import SessionFailed, run_session, session_definitions

    display_url(pilot_display)
    study = _load(file)
    try:
        check_protocol(study, {"signal": signal, "averages": averages,
                               "precision_db": precision_db}, file)
        codes = [s.code for s in study.subjects]
        if subject not in codes:
            raise StudyError(f"{file}: subjects: no subject {subject!r} (listed: "
                             f"{', '.join(codes) or 'none'})")
        if session > study.design.sessions:
            raise StudyError(f"{file}: design.sessions is {study.design.sessions}: no session "
                             f"{session}")
    except StudyError as exc:
        console.print(f"[red]cannot run the session:[/red] {exc}")
        raise typer.Exit(2) from exc
    listed = study.subjects[codes.index(subject)]
    order = task_order(codes.index(subject), session, study.design.tasks)
    console.print(f"task order: {', '.join(order)}")
    guard = exposure_guard(exposure_log or Path(out) / "exposure.jsonl", subject,
                           exposure_limit, vdv_limit)
    admit(console, guard, session_definitions(study, order))
    external = can_url is not None or config is not None
    with open_session(sim=None if external else "fast", can_url=can_url, mavlink_url=mavlink,
                      config_path=config, yes=yes) as rig_session:
        open_display(console, rig_session, pilot_display)
        try:
            doc = run_session(study, rig_session, subject,
                              Anthropometry(**listed.model_dump(exclude={"code"})), session,
                              order, Path(out),
                              on_test=lambda r: console.print(f"[bold cyan]{r}[/]"),
                              exposure=guard)
        except SessionFailed as exc:
            console.print(f"[red]session stopped:[/red] {exc}")
            raise typer.Exit(1) from exc
    console.print(f"filed: {Path(out) / subject / f'session-{session}'} "
                  f"({doc['pilot_s']:.0f} s of pilot time)")


@study_app.command("report")
def study_report(folder: str = typer.Argument(..., help="the study's --out folder"),
                 name: str = typer.Option("", "--name", help="[default: the folder's name]"),
                 error_pct: float = typer.Option(
                     None, "--measurement-error-pct", min=0.0, max=20.0,
                     help="measured FRFs' error the scatter does not show, % of |H| "
                     "[default: 0.5, the simulated rig's]")) -> None:
    """DIR/study.json and DIR/report.html from the sessions filed in DIR."""
    from bench.study.report import MEASUREMENT_ERROR_REL, write_study_report

    rel = MEASUREMENT_ERROR_REL if error_pct is None else error_pct / 100
    try:
        js, page = write_study_report(Path(folder), name, rel)
    except StudyError as exc:
        console.print(f"[red]cannot report:[/red] {exc}")
        raise typer.Exit(2) from exc
    console.print(f"study: {js}\nreport: {page}")
