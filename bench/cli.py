"""The ``bench`` command."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from analysis.exposure import A8_ACTION_M_S2, VDV_ACTION
from bench.commands.catalog import catalog_app
from bench.commands.options import (EXPOSURE_LIMIT, EXPOSURE_LOG, PILOT_DISPLAY, SCHEDULER,
                                    SUBJECT, VDV_LIMIT, WORKERS, admit, campaign_option,
                                    campaign_options, display_url, end_of_batch,
                                    exposure_guard, open_display)
from bench.commands.study import study_app
from icd.defaults import (CONTROL_PORT, DEFAULT_CAN_URL, DEFAULT_MAVLINK_URL, FS_HZ,
                          MAVLINK_PORT, SOCKETCAND_PORT)
from protocols.definition import ALL_TESTS
from protocols.version import SOFTWARE_VERSION

app = typer.Typer(
    help="bdft-bench: acquisition service of the collective-lever BDFT test bench.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode=None,  # help texts name TOML tables, [lever]: not rich's markup
)
console = Console(width=120)


@app.callback()
def _main() -> None:
    """bdft-bench command line."""


@app.command()
def version() -> None:
    """Print the software version."""
    console.print(SOFTWARE_VERSION)


@app.command("sim-rig")
def sim_rig(
    realtime: bool = typer.Option(False, "--realtime", help="pace the rig by the wall clock"),
    virtual_time: bool = typer.Option(
        False, "--virtual-time", help="advance only on SIM_GRANT (the default)"
    ),
    can_port: int = typer.Option(SOCKETCAND_PORT, min=0, max=65535, help="socketcand TCP port"),
    mavlink_port: int = typer.Option(MAVLINK_PORT, min=1, max=65535, help="MAVLink UDP port"),
    control_port: int = typer.Option(CONTROL_PORT, min=0, max=65535, help="control HTTP port"),
    pilot: str = typer.Option("", help="e.g. sex=female,age=26,mass_kg=53,height_m=1.72"),
    setup: str = typer.Option("cd", help="initial physical set-up, as a test's: "
                              + ", ".join(ALL_TESTS)),
    seed: int = typer.Option(0, help="random seed of noise and variability"),
    task: str = typer.Option("relax", help="the task the pilot holds until a run's operator "
                             "step (POST /setup with a task) says another"),
) -> None:
    """Run the simulated rig as its own process until SIGINT/SIGTERM."""
    from sim_hw.model.linear import PhysicalSetup
    from sim_hw.model.params import RigPhysics, Subject
    from sim_hw.rig import SimRigConfig
    from sim_hw.standalone import serve

    if realtime and virtual_time:
        raise typer.BadParameter("choose one of --realtime and --virtual-time")
    try:
        subject = Subject.parse_spec(pilot)
        initial = PhysicalSetup.for_test(setup)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from exc
    config = SimRigConfig(physics=RigPhysics(subject=subject, task=_task(task)), seed=seed)
    serve(config, mode="realtime" if realtime else "virtual", can_port=can_port,
          mavlink_port=mavlink_port, control_port=control_port, setup=initial)


rig_app = typer.Typer(help="Talk to the rig (real or simulated) through the drivers.",
                      no_args_is_help=True)
app.add_typer(rig_app, name="rig")


@rig_app.command("check")
def rig_check(
    can_url: str = typer.Option(None, "--can", help=f"CAN URL, e.g. {DEFAULT_CAN_URL}"),
    mavlink: str = typer.Option(None, "--mavlink",
                                help=f"MAVLink URL (default: the configuration's, else {DEFAULT_MAVLINK_URL})"),
    config: str = typer.Option(None, "--config", help="rig configuration TOML"),
    seconds: float = typer.Option(2.0, min=0.1, help="rig seconds to read"),
    sim: bool = typer.Option(False, "--sim", help="start the embedded simulated rig"),
    virtual_time: bool = typer.Option(False, "--virtual-time",
                                      help="the rig at --can is a simulated rig in virtual time"),
    tare: bool = typer.Option(False, "--tare", help="tare the grip load cell on 2 s first"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON document"),
) -> None:
    """Read S seconds of rig time and report channels, nodes, SAFETY bits and platform."""
    from can import CanError

    from analysis import strict_json

    from drivers.can_layer import NODE_FAILED
    from drivers.check import check_rig
    from drivers.clock import ClockStalled
    from drivers.config import RigConfig, RigConfigError, load_rig_config
    from drivers.rig import RigConnection

    try:
        cfg = load_rig_config(config) if config else RigConfig()
        cfg = cfg.with_links(can_url, mavlink)
    except (RigConfigError, ValueError) as exc:
        console.print(f"[red]bad configuration:[/red] {exc}")
        raise typer.Exit(2) from exc
    try:
        if sim:
            from bench.session import open_session

            with open_session(sim="fast") as session:
                report = check_rig(session.rig, seconds, tare=tare)
        else:
            with RigConnection.open(cfg, simulated_time=virtual_time) as rig:
                report = check_rig(rig, seconds, tare=tare)
    except (ClockStalled, CanError, OSError) as exc:
        console.print(f"[red]cannot read the rig at {cfg.can}:[/red] {exc}")
        raise typer.Exit(1) from exc
    bad = [n for n, h in report["nodes"].items() if h["state"] in NODE_FAILED]
    if as_json:
        print(strict_json.dumps(report, indent=2, default=str))
    else:
        _print_report(report)
    if bad:
        if not as_json:
            console.print(f"[red]nodes missing, lost or in fault: {', '.join(bad)}[/red]")
        raise typer.Exit(1)


@rig_app.command("dump")
def rig_dump(
    can_url: str = typer.Option(..., "--can", help=f"CAN URL, e.g. {DEFAULT_CAN_URL}"),
    mavlink: str = typer.Option(None, "--mavlink", help=f"MAVLink URL, e.g. {DEFAULT_MAVLINK_URL}"),
    seconds: float = typer.Option(2.0, min=0.05, max=3600.0, help="wall seconds to listen"),
    ids: str = typer.Option("", "--ids", help="CAN frames to show: names or ids, e.g. CLOCK,0x100"),
    config: str = typer.Option(None, "--config", help="rig configuration TOML (calibration)"),
) -> None:
    """Print every CAN frame (and MAVLink message) decoded per the ICD, for S seconds."""
    from can import CanError

    from drivers.config import RigConfig, RigConfigError, load_rig_config
    from drivers.dump import dump, parse_ids
    from drivers.transport import open_can

    try:
        cfg = load_rig_config(config) if config else RigConfig()
        wanted = parse_ids(ids) if ids else None
    except (RigConfigError, ValueError) as exc:
        console.print(f"[red]bad option:[/red] {exc}")
        raise typer.Exit(2) from exc
    try:
        bus = open_can(can_url)
    except (CanError, OSError, ValueError) as exc:
        console.print(f"[red]cannot open the CAN bus {can_url}:[/red] {exc}")
        raise typer.Exit(1) from exc
    mav = None
    try:
        if mavlink:
            from drivers.platform import open_host_link

            mav = open_host_link(mavlink)
        summary = dump(bus, seconds, print, mav=mav, ids=wanted, cal=cfg.calibration)
    finally:
        bus.shutdown()
        if mav is not None:
            mav.close()
    n_can = sum(summary.can_frames.values())
    console.print(f"{n_can} CAN frames, {sum(summary.mavlink_messages.values())} MAVLink "
                  f"messages in {seconds:g} s")
    if n_can == 0:
        console.print(f"[red]no CAN frame arrived on {can_url} in {seconds:g} s:[/red] is the "
                      "rig powered and the bus up (ip link show can0), or is a simulated rig "
                      "in virtual time waiting for SIM_GRANT?")
        raise typer.Exit(1)
    if mavlink and not summary.mavlink_messages:
        console.print(f"[red]no MAVLink message from {mavlink} in {seconds:g} s:[/red] is the "
                      "platform controller on and its address right?")
        raise typer.Exit(1)


def _print_report(report: dict) -> None:
    table = Table(title=f"channels over {report['rig_seconds']:.1f} s of rig time")
    for col in ("channel", "unit", "rate Hz", "lost", "mean", "std", "min", "max"):
        table.add_column(col, justify="right" if col not in ("channel", "unit") else "left")
    for name, c in report["channels"].items():
        fmt = (lambda v: "-" if v is None else f"{v:.5g}")
        table.add_row(name, c["unit"], f"{c['rate_hz']:.1f}", str(c["lost_samples"]),
                      fmt(c["mean"]), fmt(c["std"]), fmt(c["min"]), fmt(c["max"]))
    console.print(table)
    nodes = Table(title="nodes")
    nodes.add_column("node")
    nodes.add_column("state")
    nodes.add_column("error")
    for name, h in report["nodes"].items():
        nodes.add_row(name, h["state"], h["error"])
    console.print(nodes)
    console.print(f"SAFETY: {report['safety']}")
    console.print(f"platform: {report['platform']}")
    console.print(f"shaker module: {report['shaker']}")
    console.print(f"frame counters: {report['counters']}")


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


def _task(task: str):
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
_SEED = typer.Option(0, "--seed", help="random seed (excitation and simulated rig)")
_REAL = typer.Option("off", "--realism", help="simulated pilot remnant/variability/friction")
_YES = typer.Option(False, "--yes", help="external rig: confirm every operator step")
_OUT = typer.Option("out", "--out", help="output folder")
_SIM_LEVER = typer.Option(None, "--sim-lever", help="the simulated rig's lever: a TOML file "
                          "with a [lever] table (a prototype to measure)")


@app.command("run")
def run_test(test: str = typer.Argument(..., help="cd, fdft, b2fol or bdft"),
             sim: str = _SIM, sim_transport: str = _TRANSPORT, can_url: str = _CAN,
             mavlink: str = _MAV, config: str = _CFG,
             pilot: str = _PILOT, averages: int = _AVG, record_s: float = _REC,
             overlap: float = _OVL, level: float = _LEVEL, signal: str = _SIGNAL,
             lines: str = _LINES, match: str = _MATCH, precision_db: float = _PREC,
             precision_deg: float = _PREC_DEG, seed: int = _SEED, realism: str = _REAL,
             yes: bool = _YES, out: str = _OUT, sim_lever: str = _SIM_LEVER,
             task: str = _TASK, pilot_display: str = PILOT_DISPLAY,
             subject_code: str = SUBJECT, exposure_limit: float = EXPOSURE_LIMIT,
             vdv_limit: float = VDV_LIMIT, exposure_log: str = EXPOSURE_LOG) -> None:
    """Run one test; writes OUT/<run id>.mcap and OUT/<run id>.frf.json (the combined fdbt:
    OUT/<run id>.h_fdft.frf.json and OUT/<run id>.h_bdft.frf.json)."""
    _prestart_rig(sim, sim_transport, can_url, config)
    import time

    from protocols.runner import TestRunner

    if test not in ALL_TESTS:
        raise typer.BadParameter(f"one of {', '.join(ALL_TESTS)}", param_hint="TEST")
    pilot_task = _task(task)
    display_url(pilot_display)
    options = campaign_options(console, averages=averages, record_s=record_s,
                               overlap=overlap, level=level, signal=signal, lines=lines,
                               match=match, precision_db=precision_db,
                               precision_deg=precision_deg)
    definition = _definitions([test], options)[test]
    guard = _guard(out, exposure_log, subject_code, pilot, exposure_limit, vdv_limit)
    admit(console, guard, [definition])
    session, subject = _session(sim, can_url, mavlink, config, pilot, seed, realism, yes,
                                sim_transport, sim_lever)
    run_id = f"{time.strftime('%Y%m%d-%H%M%S')}-{test}"
    with session:
        display = open_display(console, session, pilot_display)
        runner = TestRunner(session.rig, session.operator, out, seed=seed,
                            on_event=_progress_printer(), display=display, exposure=guard)
        result = runner.run(definition, subject.model_dump(), run_id, task=pilot_task)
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
    if result.state != "done":
        raise typer.Exit(1)


@app.command("campaign")
def campaign(sim: str = _SIM, sim_transport: str = _TRANSPORT, can_url: str = _CAN,
             mavlink: str = _MAV, config: str = _CFG,
             pilot: str = _PILOT, averages: int = _AVG, record_s: float = _REC,
             overlap: float = _OVL, level: float = _LEVEL, signal: str = _SIGNAL,
             lines: str = _LINES, match: str = _MATCH, precision_db: float = _PREC,
             precision_deg: float = _PREC_DEG, seed: int = _SEED, realism: str = _REAL,
             yes: bool = _YES, out: str = _OUT, sim_lever: str = _SIM_LEVER,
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
    pilot_task = _task(task)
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


protocol_app = typer.Typer(help="Operator test protocols.", no_args_is_help=True)
app.add_typer(protocol_app, name="protocol")


@protocol_app.command("show")
def protocol_show(test: str) -> None:
    """Print the operator checklist of a test."""
    from protocols.checklist import checklist_markdown

    try:
        console.print(checklist_markdown(test), markup=False, highlight=False)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="TEST") from exc


@protocol_app.command("render")
def protocol_render(out: str = typer.Option("checklists", "--out")) -> None:
    """Write printable checklists (Markdown and HTML) of the four tests."""
    from protocols.checklist import render_all

    for path in render_all(out):
        console.print(str(path))


@app.command("recover")
def recover_cmd(file: str, out: str = typer.Option(None, "--out")) -> None:
    """Rebuild a truncated MCAP recording into a valid one."""
    from protocols.recording import recover

    try:
        path, saved = recover(file, out)
    except (ValueError, OSError) as exc:
        console.print(f"[red]cannot recover {file}:[/red] {exc}")
        raise typer.Exit(1) from exc
    console.print(f"recovered {saved} messages into {path}")


@app.command("serve")
def serve(
    sim: str = typer.Option(None, "--sim", help="embedded simulated rig: fast or realtime "
                            "[default: the service file's, else fast]"),
    sim_transport: str = typer.Option(None, "--sim-transport", help="the embedded rig in a "
                                      "process of its own or a thread: process or thread "
                                      "[default: the service file's, else thread]"),
    config: str = typer.Option(None, "--config", help="rig configuration TOML (external rig)"),
    service_config: str = typer.Option(None, "--service-config", help="service TOML; its "
                                       "values stand unless an option here is given"),
    host: str = typer.Option(None, "--host", help="[default: 127.0.0.1]"),
    port: int = typer.Option(None, "--port", min=0, max=65535, help="[default: 8000]"),
    data: str = typer.Option(None, "--data", help="data directory (recordings, catalog) "
                             "[default: data]"),
    tokens: str = typer.Option(None, "--tokens", help="tokens file [default: tokens.json]"),
    database_url: str = typer.Option(None, "--database-url", help="SQLAlchemy URL"),
    sim_lever: str = _SIM_LEVER,
    study: list[str] = typer.Option(None, "--study", help="a study file runs may be filed "
                                    "under (repeat for several)"),
    pilot_display: str = PILOT_DISPLAY,
) -> None:
    """Serve the REST API (uvicorn) on loopback unless told otherwise."""
    import uvicorn

    from bench.service.api import create_app
    from bench.service.config import ServiceConfig, load_service_config, with_overrides

    try:
        base = load_service_config(service_config) if service_config else ServiceConfig()
        cfg = with_overrides(base, host=host, port=port, data_dir=data, tokens_file=tokens,
                             database_url=database_url, sim=sim, sim_transport=sim_transport,
                             rig_config=config, sim_lever=sim_lever,
                             studies=tuple(study) if study else None,
                             pilot_display=pilot_display)
        if cfg.sim_lever is not None:
            from drivers.config import load_lever

            load_lever(cfg.sim_lever)  # a bad file is said now, not when the service starts
        from bench.study.design import load_studies

        load_studies(cfg.studies)
    except ValueError as exc:
        console.print(f"[red]bad service configuration:[/red] {exc}")
        raise typer.Exit(2) from exc
    from bench.catalog import CatalogError

    try:
        service = create_app(cfg)
    except CatalogError as exc:
        console.print(f"[red]cannot open the catalog:[/red] {exc}")
        raise typer.Exit(2) from exc
    uvicorn.run(service, host=cfg.host, port=cfg.port, log_level="warning")


@app.command("predict")
def predict_cmd(
    campaign: str = typer.Option(None, "--campaign", help="a campaign's folder (its newest "
                                 "H_BDFT, H_FDFT and H_CD files)"),
    bdft: str = typer.Option(None, "--bdft", help="H_BDFT FRF file (instead of --campaign)"),
    fdft: str = typer.Option(None, "--fdft", help="H_FDFT FRF file (instead of --campaign)"),
    lever: str = typer.Option(None, "--lever", help="the new lever: TOML with a [lever] table"),
    d_inertia: float = typer.Option(None, "--delta-inertia-kgm2", help="ΔJ about the pivot"),
    d_damping: float = typer.Option(None, "--delta-damping-nms", help="Δc, N m s/rad"),
    d_stiffness: float = typer.Option(None, "--delta-stiffness-nm",
                                      help="ΔK of the net stiffness, N m/rad"),
    d_static: float = typer.Option(None, "--delta-static-moment-kgm",
                                   help="ΔS, kg m (enters H_CDFT only)"),
    cd: str = typer.Option(None, "--cd", help="the prototype's measured H_CD: ΔJ, Δc, ΔK "
                           "fitted against the campaign's (needs --delta-static-moment-kgm)"),
    compare: str = typer.Option(None, "--compare", help="a direct H_BDFT measurement on the "
                                "new lever, to compare with"),
    out: str = _OUT, name: str = typer.Option("lever", "--name", help="output file stem"),
    draws: int = typer.Option(10_000, "--mc-draws", min=0, help="Monte Carlo draws (0: none)"),
) -> None:
    """Predict H_BDFT and H_FDFT on a new lever for the same pilot, with 95 % bands."""
    from analysis.prediction import LeverChange
    from bench.predict import (PredictionInputs, campaign_inputs, change_from_cd, read_input,
                               run_prediction, write_prediction)
    from drivers.config import RigConfigError, load_lever

    deltas = {"d_inertia_kgm2": d_inertia, "d_damping_nms": d_damping,
              "d_stiffness_nm": d_stiffness, "d_static_moment_kgm": d_static}
    ways = [w for w, given in (("--lever", lever), ("--cd", cd),
                               ("--delta-…", any(v is not None for k, v in deltas.items()
                                                 if k != "d_static_moment_kgm")))
            if given]
    try:
        if (campaign is None) == (bdft is None and fdft is None) or \
                (campaign is None and (bdft is None or fdft is None)):
            raise ValueError("give --campaign DIR, or both --bdft FILE and --fdft FILE")
        if len(ways) > 1 or (not ways and d_static is None):
            raise ValueError("give the lever change one way: --lever FILE, --delta-… options, "
                             "or --cd FILE with --delta-static-moment-kgm")
        found = campaign_inputs(campaign) if campaign else {
            "h_bdft": read_input("h_bdft", bdft), "h_fdft": read_input("h_fdft", fdft)}
        inputs = PredictionInputs(found["h_bdft"], found["h_fdft"])
        old = inputs.bdft.lever
        if lever:
            change = LeverChange.between(old, load_lever(lever))
        elif cd:
            if d_static is None:
                raise ValueError("--cd: a CD test never sees the static moment: give "
                                 "--delta-static-moment-kgm too (0 if unchanged)")
            if "h_cd" not in found:
                raise ValueError("--cd needs the old lever's H_CD: give --campaign")
            change = change_from_cd(found["h_cd"], read_input("h_cd", cd), d_static,
                                    old.theta0_deg)
        else:
            change = LeverChange(**{k: v or 0.0 for k, v in deltas.items()},
                                 theta0_deg=old.theta0_deg)
        direct = read_input("h_bdft", compare).frf if compare else None
        prediction = run_prediction(inputs, change, mc_draws=draws)  # checks the inputs
    except (ValueError, RigConfigError) as exc:
        console.print(f"[red]cannot predict:[/red] {exc}")
        raise typer.Exit(2) from exc
    try:
        doc, page, comparison = write_prediction(prediction, inputs, Path(out), name, direct)
    except ValueError as exc:
        console.print(f"[red]cannot compare:[/red] {exc}")
        raise typer.Exit(2) from exc
    flagged = prediction.freq_hz[prediction.flagged]
    console.print(f"κ = 1/|1 + F₀ΔZ|: max {prediction.kappa.max():.2f}"
                  + (f"; above 10 at {', '.join(f'{x:.1f}' for x in flagged)} Hz"
                     if flagged.size else ""))
    if comparison:
        table = Table(title="predicted against direct H_BDFT on the new lever")
        for col in ("band", "max |Δ| dB", "median dB", "max |Δ| °", "median °",
                    "within 95 % radii"):
            table.add_column(col, justify="right")
        for band, a in comparison.items():
            table.add_row(band, f"{a['max_db']:.2f}", f"{a['median_db']:.2f}",
                          f"{a['max_deg']:.1f}", f"{a['median_deg']:.1f}",
                          f"{100 * a['inside_share']:.0f} %")
        console.print(table)
    console.print(f"prediction: {doc}\nreport: {page}")


@app.command("sweep")
def sweep_cmd(
    target: str = typer.Argument(..., help="a sweep file (TOML), or `report`"),
    folder: str = typer.Argument(None, help="with `report`: the sweep's --out folder"),
    out: str = typer.Option("sweep", "--out", help="where rows and results.parquet go"),
    scheduler: str = SCHEDULER,
    workers: int = WORKERS,
    resume: bool = typer.Option(False, "--resume", help="run only the keys without a row"),
    serial: bool = typer.Option(False, "--serial", help="no cluster: one task after another"),
    dashboard: bool = typer.Option(False, "--dashboard", help="the LocalCluster's dashboard"),
    target_db: float = typer.Option(0.5, "--target-db", help="report: the error (every FRF's "
                                    "p90 dB over the band) 95 % of pilots must stay within"),
) -> None:
    """Plan a study: run a sweep of virtual tests or campaigns on dask.distributed, or
    `bench sweep report DIR` to draw error against pilot time and name the best design."""
    if target == "report":
        from bench.sweep.report import write_report as sweep_report

        try:
            path, best = sweep_report(Path(folder or out), target_db)
        except (ValueError, OSError) as exc:
            console.print(f"[red]cannot report:[/red] {exc}")
            raise typer.Exit(2) from exc
        console.print(best)
        console.print(f"report: {path}")
        return
    _run_sweep(target, Path(out), scheduler, workers, resume, serial, dashboard)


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


@app.command("export")
def export(frf_json: str = typer.Argument(..., help="an FRF JSON file (<run>.frf.json)"),
           uff: str = typer.Option(None, "--uff", help="write a UFF 58 file here "
                                   "[default: beside the JSON, .uff]")) -> None:
    """Export an FRF as a Universal File Format dataset 58 (modal and vibration tools)."""
    import json

    from analysis.frf_io import load_frf
    from bench.export import write_uff

    src = Path(frf_json)
    try:
        frf = load_frf(src.read_text(encoding="utf-8"))
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
        console.print(f"[red]cannot read {src}:[/red] {exc}")
        raise typer.Exit(2) from exc
    dest = Path(uff) if uff else src.with_name(src.name.removesuffix(".frf.json") + ".uff")
    write_uff(frf, dest, src.name.removesuffix(".frf.json"))
    console.print(f"UFF 58: {dest} ({frf.freq_hz.size} lines, {frf.output[0].name} / "
                  f"{frf.input.name})")


token_app = typer.Typer(help="API tokens.", no_args_is_help=True)
app.add_typer(token_app, name="token")
app.add_typer(study_app, name="study")
app.add_typer(catalog_app, name="catalog")


_TOKENS = typer.Option("tokens.json", "--tokens", help="tokens file")


@token_app.command("add")
def token_add(role: str = typer.Option(..., "--role", help="display (the pilot's page "
                                       "only), viewer, operator or admin"),
              label: str = typer.Option("", "--label", help="who holds it, e.g. a name"),
              tokens: str = _TOKENS) -> None:
    """Create a token; it is printed once (alone on the last line) and stored hashed."""
    from bench.service.auth import TokenStore

    store = TokenStore(tokens)
    try:
        token = store.add(role, label)  # type: ignore[arg-type]
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--role/--label") from exc
    token_id = store.id_of(token)
    print(f"new {role} token {token_id} (stored hashed in {tokens}; it cannot be shown again):")
    print(token)


@token_app.command("list")
def token_list(tokens: str = _TOKENS) -> None:
    """Every token: public id, role, label, created, last used."""
    import datetime as dt

    from bench.service.auth import TokenStore

    def when(t: float | None) -> str:
        return "-" if t is None else dt.datetime.fromtimestamp(t, dt.timezone.utc).strftime(
            "%Y-%m-%d %H:%M:%S UTC")

    table = Table(title=f"tokens in {tokens}")
    for col in ("id", "role", "label", "created", "last used"):
        table.add_column(col)
    for t in TokenStore(tokens).list():
        table.add_row(t["id"], str(t["role"]), t["label"], when(t["created"]),
                      when(t["last_used"]))
    console.print(table)


@token_app.command("revoke")
def token_revoke(token_id: str = typer.Argument(..., help="public id from `bench token list`"),
                 tokens: str = _TOKENS) -> None:
    """End a token at once: its next request gets 401."""
    from bench.service.auth import TokenStore

    if not TokenStore(tokens).revoke(token_id):
        console.print(f"[red]no token {token_id} in {tokens}[/red]")
        raise typer.Exit(1)
    console.print(f"revoked {token_id}")


@app.command()
def demo(out: str = _OUT) -> None:
    """The main job, as ``make demo`` runs it: the default campaign on the embedded simulated
    rig (its own process, virtual time), written to OUT."""
    campaign(sim="fast", sim_transport="process", can_url=None, mavlink=None, config=None,
             pilot="", averages=None, record_s=None, overlap=None, level=None, signal=None,
             lines=None, match=None, precision_db=None, precision_deg=None, seed=0,
             realism="off", yes=False, out=out, sim_lever=None, task="relax",
             pilot_display=None, subject_code=None, exposure_limit=A8_ACTION_M_S2,
             vdv_limit=VDV_ACTION, exposure_log=None, combined=False)  # every option, by name


if __name__ == "__main__":
    app()

