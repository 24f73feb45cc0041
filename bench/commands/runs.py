"""``bench run``, ``bench campaign`` and ``bench demo``: tests and campaigns on a rig, the
embedded simulated one by default."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from analysis.exposure import A8_ACTION_M_S2, VDV_ACTION
from bench.commands.console import console
from bench.commands.options import (EXPOSURE_LIMIT, EXPOSURE_LOG, OUT, PILOT_DISPLAY, SIM_LEVER,
                                    SUBJECT, VDV_LIMIT, admit, campaign_option,
                                    campaign_options, display_url, exposure_guard,
                                    open_display)
from icd.defaults import FS_HZ
from protocols.definition import ALL_TESTS

__all__ = ["campaign", "demo", "run_test", "task_option_value"]


def _external(can_url: str | None, config: str | None) -> bool:
    """An external rig was named: no embedded simulated rig."""
    return can_url is not None or config is not None


def _prestart_rig(sim: str, transport: str, can_url: str | None, config: str | None) -> None:
    """Start the embedded rig's process now, if it will be one, so that it imports while this
    process imports the service (≈ 0.5 s less before the first sample)."""
    if not _external(can_url, config) and sim in ("fast", "realtime") \
            and transport == "process":
        from sim_hw import spawn

        spawn.prestart()


def _session(sim, can_url, mavlink, config, pilot, seed, realism, yes, transport="thread",
             sim_lever=None):
    from bench.session import open_session
    from drivers.config import RigConfigError, load_lever
    from sim_hw.model.params import Subject

    try:
        subject = Subject.parse_spec(pilot)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--pilot") from exc
    if sim not in ("fast", "realtime"):
        raise typer.BadParameter("--sim is fast or realtime", param_hint="--sim")
    if realism not in ("on", "off"):
        raise typer.BadParameter("--realism is on or off", param_hint="--realism")
    if transport not in ("thread", "process"):
        raise typer.BadParameter("--sim-transport is thread or process",
                                 param_hint="--sim-transport")
    external = _external(can_url, config)
    if sim_lever and external:
        raise typer.BadParameter("the lever of an external rig is its configuration's "
                                 "[rig.lever]", param_hint="--sim-lever")
    try:
        lever = load_lever(sim_lever) if sim_lever else None
    except RigConfigError as exc:
        console.print(f"[red]bad --sim-lever:[/red] {exc}")
        raise typer.Exit(2) from exc
    return open_session(sim=None if external else sim, can_url=can_url,
                        mavlink_url=mavlink, config_path=config, subject=subject, seed=seed,
                        realism=realism == "on", yes=yes, transport=transport,
                        lever=lever), subject


def _guard(out: str, log: str | None, subject: str | None, pilot: str, a8: float,
           vdv: float):
    """The exposure guard of ``bench run`` and ``bench campaign``."""
    return exposure_guard(log or Path(out) / "exposure.jsonl", subject or pilot or "unnamed",
                          a8, vdv)


def task_option_value(task: str):
    from analysis.pilot_model import PilotTask

    try:
        return PilotTask(task)
    except ValueError:
        raise typer.BadParameter(f"unknown task {task!r}: one of {', '.join(PilotTask)}",
                                 param_hint="--task") from None


def _definitions(tests, options, protocol: str | None = None, fs_hz: float = FS_HZ,
                 notes: list[str] | None = None):
    """The tests' definitions with the command line's options (a campaign's ``protocol``
    applies its rules, and ``notes`` says what they changed); what cannot run is refused
    here, before any rig is touched (exit 2)."""
    try:
        return options.definitions(tests, protocol=protocol, fs_hz=fs_hz, notes=notes)
    except ValueError as exc:
        console.print(f"[red]cannot run:[/red] {exc}", highlight=False)
        raise typer.Exit(2) from exc


def _progress_printer():
    """Run events on the console: states and control frames as lines, averages as a bar."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    bar: dict = {"progress": None, "task": None}

    def close_bar() -> None:
        if bar["progress"] is not None:
            bar["progress"].stop()
            bar["progress"] = None

    def on_event(e: dict) -> None:
        if e["type"] == "display":
            return  # the display says its losses itself (notify), once
        if e["type"] == "state":
            close_bar()
            console.print(f"  [bold]{e['state']}[/bold] {e.get('detail', '')}")
        elif e["type"] == "control" and bar["progress"] is None:
            console.print(f"  control frame {e['frame']:>3}: level {e['level_db']:+5.1f} dB, "
                          f"max line error {e['max_error_db']:5.2f} dB", highlight=False)
        elif e["type"] == "progress":
            if bar["progress"] is None:
                bar["progress"] = Progress(TextColumn("  averages"), BarColumn(),
                                           MofNCompleteColumn(), TextColumn("{task.fields[coh]}"),
                                           console=console, transient=False)
                bar["task"] = bar["progress"].add_task("acquire", total=e["of"], coh="")
                bar["progress"].start()
            coh = e.get("coherence")
            bar["progress"].update(bar["task"], completed=e["averages"],
                                   coh=f"median γ² {coh:.3f}" if coh is not None else "")
    return on_event


_SIM = typer.Option("fast", "--sim", help="embedded simulated rig: fast (virtual time) or realtime")
_TRANSPORT = typer.Option("process", "--sim-transport",
                          help="embedded simulated rig: process (a process of its own, frames "
                          "over shared-memory rings) or thread (in this process)")
_CAN = typer.Option(None, "--can", help="external rig: CAN URL")
_MAV = typer.Option(None, "--mavlink", help="external rig: MAVLink URL")
_CFG = typer.Option(None, "--config", help="external rig: configuration TOML")
_PILOT = typer.Option("", "--pilot", help="simulated pilot, e.g. sex=female,mass_kg=53")
_TASK = typer.Option("relax", "--task", help="what the pilot is told to do in the pilot tests: "
                     "position (resist), relax or force (yield)")
_AVG = campaign_option("averages")
_REC = campaign_option("record_s")
_OVL = campaign_option("overlap")
_LEVEL = campaign_option("level")
_SIGNAL = campaign_option("signal")
_LINES = campaign_option("lines")
_MATCH = campaign_option("match")
_PREC = campaign_option("precision_db")
_PREC_DEG = campaign_option("precision_deg")
_AXIS = campaign_option("axis")
_AXES = campaign_option("axes")
_SEED = typer.Option(0, "--seed", help="random seed (excitation and simulated rig)")
_REAL = typer.Option("off", "--realism", help="simulated pilot remnant/variability/friction")
_YES = typer.Option(False, "--yes", help="external rig: confirm every operator step")


def run_test(test: str = typer.Argument(..., help="cd, fdft, b2fol or bdft"),
             sim: str = _SIM, sim_transport: str = _TRANSPORT, can_url: str = _CAN,
             mavlink: str = _MAV, config: str = _CFG,
             pilot: str = _PILOT, averages: int = _AVG, record_s: float = _REC,
             overlap: float = _OVL, level: float = _LEVEL, signal: str = _SIGNAL,
             lines: str = _LINES, match: str = _MATCH, precision_db: float = _PREC,
             precision_deg: float = _PREC_DEG, seed: int = _SEED, realism: str = _REAL,
             yes: bool = _YES, out: str = OUT, sim_lever: str = SIM_LEVER,
             task: str = _TASK, pilot_display: str = PILOT_DISPLAY,
             subject_code: str = SUBJECT, exposure_limit: float = EXPOSURE_LIMIT,
             vdv_limit: float = VDV_LIMIT, exposure_log: str = EXPOSURE_LOG,
             axis: str = _AXIS, axes: str = _AXES) -> None:
    """Run one test; writes OUT/<run id>.mcap and OUT/<run id>.frf.json (the combined fdbt:
    OUT/<run id>.h_fdft.frf.json and OUT/<run id>.h_bdft.frf.json; several axes: one
    OUT/<run id>.h_bdft_<axis>.frf.json per axis)."""
    _prestart_rig(sim, sim_transport, can_url, config)
    import time

    from protocols.runner import TestRunner

    if test not in ALL_TESTS:
        raise typer.BadParameter(f"one of {', '.join(ALL_TESTS)}", param_hint="TEST")
    pilot_task = task_option_value(task)
    display_url(pilot_display)
    options = campaign_options(console, averages=averages, record_s=record_s,
                               overlap=overlap, level=level, signal=signal, lines=lines,
                               match=match, precision_db=precision_db,
                               precision_deg=precision_deg, axis=axis, axes=axes)
    definition = _definitions([test], options)[test]
    guard = _guard(out, exposure_log, subject_code, pilot, exposure_limit, vdv_limit)
    admit(console, guard, [definition])
    session, subject = _session(sim, can_url, mavlink, config, pilot, seed, realism, yes,
                                sim_transport, sim_lever)
    along = "-".join(definition.axes) if definition.moves_along else "heave"
    run_id = (f"{time.strftime('%Y%m%d-%H%M%S')}-{test}"
              + (f"-{along}" if along != "heave" else ""))
    with session:
        display = open_display(console, session, pilot_display)
        runner = TestRunner(session.rig, session.operator, out, seed=seed,
                            on_event=_progress_printer(), display=display, exposure=guard)
        result = runner.run(definition, subject.model_dump(), run_id, task=pilot_task)

        def exact_axes(freq_hz):
            return session.exact_axes(test, result.axes, freq_hz, pilot_task)
    console.print(f"{test}: {result.state} {result.reason}".rstrip())
    if result.frf is not None:
        crests = ", ".join(f"{ch} {'-' if c is None else f'{c:.2f}'}"
                           for ch, c in result.crest_factors.items())
        console.print(f"estimator {result.frf.estimator}, {result.frf.n_averages} averages "
                      f"(stopped on {result.stop_reason}), crest factor of {crests}")
    console.print(f"recording: {result.recording}")
    if result.exposure is not None:
        e = result.exposure
        console.print(f"seat exposure: A(8) {e.a8_m_s2:.3f} m/s², VDV {e.vdv_m_s175:.2f} "
                      f"m/s^1.75 over {e.duration_s:.0f} s (filed in {guard.ledger.path})",
                      highlight=False)
    for name, path in result.frf_paths.items():
        console.print(f"FRF {name}: {path}")
    if len(result.axes) > 1 and result.state == "done":
        from bench.report import write_axes_report

        f = result.frf.freq_hz
        report = write_axes_report(result, subject.model_dump(),
                                   Path(out) / f"{result.run_id}.report.html",
                                   exact=exact_axes(f))
        console.print(f"report: {report}")
    if result.state != "done":
        raise typer.Exit(1)


def campaign(sim: str = _SIM, sim_transport: str = _TRANSPORT, can_url: str = _CAN,
             mavlink: str = _MAV, config: str = _CFG,
             pilot: str = _PILOT, averages: int = _AVG, record_s: float = _REC,
             overlap: float = _OVL, level: float = _LEVEL, signal: str = _SIGNAL,
             lines: str = _LINES, match: str = _MATCH, precision_db: float = _PREC,
             precision_deg: float = _PREC_DEG, seed: int = _SEED, realism: str = _REAL,
             yes: bool = _YES, out: str = OUT, sim_lever: str = SIM_LEVER,
             task: str = _TASK, pilot_display: str = PILOT_DISPLAY,
             subject_code: str = SUBJECT, exposure_limit: float = EXPOSURE_LIMIT,
             vdv_limit: float = VDV_LIMIT, exposure_log: str = EXPOSURE_LOG,
             combined: bool = typer.Option(False, "--combined", help="CD, B2FOL and fdbt (FDFT "
                                           "and BDFT in one run, multisines) instead of the "
                                           "four separate tests")) -> None:
    """Run CD, FDFT, B2FOL and BDFT (or, --combined, CD, B2FOL and fdbt), decompose H_BDFT,
    write decomposition.json and report.html."""
    _prestart_rig(sim, sim_transport, can_url, config)
    import time

    from bench.report import write_report
    from protocols.campaign import PROTOCOLS, run_campaign
    from protocols.drives import frf_lines_hz
    from protocols.runner import TestRunner

    protocol = "combined" if combined else "separate"
    pilot_task = task_option_value(task)
    display_url(pilot_display)
    options = campaign_options(console, averages=averages, record_s=record_s,
                               overlap=overlap, level=level, signal=signal, lines=lines,
                               match=match, precision_db=precision_db,
                               precision_deg=precision_deg)
    notes: list[str] = []
    definitions = _definitions(PROTOCOLS[protocol], options, protocol, notes=notes)
    for note in notes:
        console.print(f"[yellow]note:[/yellow] {note}")
    guard = _guard(out, exposure_log, subject_code, pilot, exposure_limit, vdv_limit)
    admit(console, guard, definitions.values())
    session, subject = _session(sim, can_url, mavlink, config, pilot, seed, realism, yes,
                                sim_transport, sim_lever)
    t0 = time.perf_counter()
    with session:
        display = open_display(console, session, pilot_display)
        runner = TestRunner(session.rig, session.operator, out, seed=seed,
                            on_event=_progress_printer(), display=display, exposure=guard)
        grid = frf_lines_hz(definitions["cd"], session.rig.config.fs_hz)
        result = run_campaign(runner, definitions, subject.model_dump(),
                              run_prefix=time.strftime("%Y%m%d-%H%M%S"),
                              on_test=lambda t: console.print(f"[bold cyan]{t.upper()}[/]"),
                              protocol=protocol, notes=notes, task=pilot_task)
        rig_s = session.rig.clock.k / session.rig.clock.fs_hz
        exact = session.exact(grid, pilot_task)
    for t, r in result.runs.items():
        console.print(f"{t}: {r.state} {r.reason}".rstrip())
    if not result.complete:
        raise typer.Exit(1)
    table = Table(title="reconstructed against direct H_BDFT")
    for col in ("band", "max |Δ| dB", "rms dB", "max |Δ| °", "rms °"):
        table.add_column(col, justify="right")
    for name, b in result.comparison.bands.items():
        table.add_row(name, f"{b.max_abs_mag_db:.2f}", f"{b.rms_mag_db:.2f}",
                      f"{b.max_abs_phase_deg:.1f}", f"{b.rms_phase_deg:.1f}")
    console.print(table)
    report = write_report(result, subject.model_dump(), Path(out) / "report.html", exact=exact)
    console.print(f"decomposition: {result.decomposition_path}\nreport: {report}")
    console.print(f"{rig_s:.0f} s of rig time in {time.perf_counter() - t0:.1f} s wall")


def demo(out: str = OUT) -> None:
    """The main job, as ``make demo`` runs it: the default campaign on the embedded simulated
    rig (its own process, virtual time), written to OUT."""
    campaign(sim="fast", sim_transport="process", can_url=None, mavlink=None, config=None,
             pilot="", averages=None, record_s=None, overlap=None, level=None, signal=None,
             lines=None, match=None, precision_db=None, precision_deg=None, seed=0,
             realism="off", yes=False, out=out, sim_lever=None, task="relax",
             pilot_display=None, subject_code=None, exposure_limit=A8_ACTION_M_S2,
             vdv_limit=VDV_ACTION, exposure_log=None, combined=False)  # every option, by name
