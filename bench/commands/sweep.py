"""``bench sweep run FILE`` (a design of virtual tests or campaigns on dask.distributed) and
``bench sweep report DIR`` (error against pilot time, the best design)."""

from __future__ import annotations

from pathlib import Path

import typer

from bench.commands.console import console
from bench.commands.options import SCHEDULER, WORKERS, end_of_batch

__all__ = ["sweep_app"]


sweep_app = typer.Typer(help="Sweeps: designs of virtual tests or campaigns, to plan a study.",
                        no_args_is_help=True)


@sweep_app.command("run")
def sweep_run(
    file: str = typer.Argument(..., help="the sweep file (TOML)"),
    out: str = typer.Option("sweep", "--out", help="where rows and results.parquet go"),
    scheduler: str = SCHEDULER,
    workers: int = WORKERS,
    resume: bool = typer.Option(False, "--resume", help="run only the keys without a row"),
    serial: bool = typer.Option(False, "--serial", help="no cluster: one task after another"),
    dashboard: bool = typer.Option(False, "--dashboard", help="the LocalCluster's dashboard"),
) -> None:
    """Run every task of the sweep's design on dask.distributed (or one after another)."""
    _run_sweep(file, Path(out), scheduler, workers, resume, serial, dashboard)


@sweep_app.command("report")
def sweep_report(
    folder: str = typer.Argument(..., help="the sweep's --out folder"),
    target_db: float = typer.Option(0.5, "--target-db", help="the error (every FRF's p90 dB "
                                    "over the band) 95 % of pilots must stay within"),
) -> None:
    """Draw error against pilot time per design and name the best (DIR/report.html)."""
    from bench.sweep.report import write_report

    try:
        path, best = write_report(Path(folder), target_db)
    except (ValueError, OSError) as exc:
        console.print(f"[red]cannot report:[/red] {exc}")
        raise typer.Exit(2) from exc
    console.print(best)
    console.print(f"report: {path}")


def _run_sweep(file: str, out: Path, scheduler, workers, resume, serial, dashboard) -> None:
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeRemainingColumn)

    from bench.sweep.design import SweepError, design, load_sweep
    from bench.sweep.engine import connect, disconnect, run_serially, run_sweep

    try:
        sweep = load_sweep(file)
        tasks = design(sweep, file)
        client = None if serial else connect(scheduler, n_workers=workers,
                                             dashboard=dashboard)
    except SweepError as exc:
        console.print(f"[red]cannot sweep:[/red] {exc}")
        raise typer.Exit(2) from exc
    counts = {"failed": 0}
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("running {task.fields[running]}"),
               TextColumn("failed {task.fields[failed]}"), TimeRemainingColumn())

    def running() -> int:
        if client is None:
            return 1
        return sum(len(tasks) for tasks in client.processing().values())
    try:
        if client is not None and client.dashboard_link and dashboard:
            console.print(f"dashboard: {client.dashboard_link}")
        with Progress(*columns, console=console) as progress:
            bar = progress.add_task(sweep.name, total=len(tasks), failed=0, running=0)

            def on_event(event, task, detail):
                if event == "failed":
                    counts["failed"] += 1
                    console.print(f"[red]failed[/red] {task.key} {task.params()}: {detail}")
                progress.update(bar, advance=1, failed=counts["failed"], running=running())

            run = (lambda **kw: run_serially(sweep, tasks, out, **kw)) if client is None else \
                (lambda **kw: run_sweep(sweep, tasks, out, client, **kw))
            try:
                outcome = run(resume=resume, on_event=on_event)
            except SweepError as exc:
                console.print(f"[red]cannot sweep:[/red] {exc}")
                raise typer.Exit(2) from exc
            progress.update(bar, completed=len(outcome.done) + len(outcome.skipped)
                            + len(outcome.failed))
    finally:
        disconnect(client)
    end_of_batch(console, outcome, "run", f"; results: {outcome.results}")
