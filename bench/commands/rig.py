"""``bench sim-rig`` (the simulated rig as its own process) and ``bench rig``: check and
dump a rig through the drivers."""

from __future__ import annotations

import typer
from rich.table import Table

from bench.commands.console import console
from bench.commands.runs import task_option_value
from icd.defaults import (CONTROL_PORT, DEFAULT_CAN_URL, DEFAULT_MAVLINK_URL, MAVLINK_PORT,
                          SOCKETCAND_PORT)
from protocols.definition import ALL_TESTS

__all__ = ["rig_app", "sim_rig"]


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
    config = SimRigConfig(physics=RigPhysics(subject=subject, task=task_option_value(task)),
                          seed=seed)
    serve(config, mode="realtime" if realtime else "virtual", can_port=can_port,
          mavlink_port=mavlink_port, control_port=control_port, setup=initial)


rig_app = typer.Typer(help="Talk to the rig (real or simulated) through the drivers.",
                      no_args_is_help=True)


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
