"""The ``bench`` command."""

from __future__ import annotations

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from bench import __version__

app = typer.Typer(
    help="bdft-bench: acquisition service of the collective-lever BDFT test bench.",
    no_args_is_help=True,
    add_completion=False,
)
console = Console(width=120)


@app.callback()
def _main() -> None:
    """bdft-bench command line."""


@app.command()
def version() -> None:
    """Print the software version."""
    console.print(__version__)


@app.command()
def demo(
    averages: int = typer.Option(60, min=1, help="Welch averages"),
    record_s: float = typer.Option(10.0, min=0.1, help="segment length, s"),
    seed: int = typer.Option(1, help="random seed"),
    every: int = typer.Option(5, min=1, help="print every N-th line"),
) -> None:
    """Estimate the model lever's H_CD from a synthetic random-torque test."""
    from bench.demo import run_lever_demo

    result = run_lever_demo(averages=averages, record_s=record_s, seed=seed)
    frf, exact = result.frf, result.exact
    lo, hi = frf.gain_ci95
    table = Table(title=f"H_CD of the model lever: Hv from {frf.n_averages} averages vs exact")
    for col in ("f Hz", "|Hv| rad/(N m)", "|H| exact", "gain err %", "phase err °", "γ²",
                "95 % gain bounds", "inside"):
        table.add_column(col, justify="right")
    err = np.abs(frf.hv) / np.abs(exact) - 1.0
    phase_err = np.degrees(np.angle(frf.hv / exact))
    inside = np.abs(frf.hv - exact) <= frf.ci95_radius()
    for i in range(0, frf.freq_hz.size, every):
        table.add_row(
            f"{frf.freq_hz[i]:.1f}", f"{abs(frf.hv[i]):.4g}", f"{abs(exact[i]):.4g}",
            f"{100 * err[i]:+.2f}", f"{phase_err[i]:+.2f}", f"{frf.coherence[i]:.4f}",
            f"{lo[i]:.4g} … {hi[i]:.4g}", "yes" if inside[i] else "no",
        )
    console.print(table)
    console.print(
        f"max |gain error| {100 * np.max(np.abs(err)):.2f} %, max |phase error| "
        f"{np.max(np.abs(phase_err)):.2f}°, exact FRF inside the 95 % region on "
        f"{100 * np.mean(inside):.0f} % of {frf.freq_hz.size} lines"
    )


@app.command("sim-rig")
def sim_rig(
    realtime: bool = typer.Option(False, "--realtime", help="pace the rig by the wall clock"),
    virtual_time: bool = typer.Option(
        False, "--virtual-time", help="advance only on SIM_GRANT (the default)"
    ),
    can_port: int = typer.Option(29536, min=0, max=65535, help="socketcand TCP port"),
    mavlink_port: int = typer.Option(14560, min=1, max=65535, help="MAVLink UDP port"),
    control_port: int = typer.Option(29537, min=0, max=65535, help="control HTTP port"),
    pilot: str = typer.Option("", help="e.g. sex=female,age=26,mass_kg=53,height_m=1.72,task=relaxed"),
    setup: str = typer.Option("cd", help="initial physical set-up: cd, fdft, b2fol or bdft"),
    seed: int = typer.Option(0, help="random seed of noise and variability"),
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
    config = SimRigConfig(physics=RigPhysics(subject=subject), seed=seed)
    serve(config, mode="realtime" if realtime else "virtual", can_port=can_port,
          mavlink_port=mavlink_port, control_port=control_port, setup=initial)


rig_app = typer.Typer(help="Talk to the rig (real or simulated) through the drivers.",
                      no_args_is_help=True)
app.add_typer(rig_app, name="rig")


@rig_app.command("check")
def rig_check(
    can_url: str = typer.Option(None, "--can", help="CAN URL, e.g. socketcand://127.0.0.1:29536/can0"),
    mavlink: str = typer.Option("udpout:127.0.0.1:14560", "--mavlink", help="MAVLink URL"),
    config: str = typer.Option(None, "--config", help="rig configuration TOML"),
    seconds: float = typer.Option(2.0, min=0.1, help="rig seconds to read"),
    sim: bool = typer.Option(False, "--sim", help="start the embedded simulated rig"),
    virtual_time: bool = typer.Option(False, "--virtual-time",
                                      help="the rig at --can is a simulated rig in virtual time"),
    tare: bool = typer.Option(False, "--tare", help="tare the grip load cell on 2 s first"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON document"),
) -> None:
    """Read S seconds of rig time and report channels, nodes, SAFETY bits and platform."""
    import json

    from drivers.check import check_rig
    from drivers.config import RigConfig, RigConfigError, load_rig_config
    from drivers.rig import RigConnection

    try:
        cfg = load_rig_config(config) if config else RigConfig()
        if sim:
            cfg = cfg.model_copy(update={"can": "inproc://bench-rig-check"})
        elif can_url:
            cfg = RigConfig.model_validate({**cfg.model_dump(), "can": can_url,
                                            "mavlink": mavlink})
    except (RigConfigError, ValueError) as exc:
        console.print(f"[red]bad configuration:[/red] {exc}")
        raise typer.Exit(2) from exc
    embedded = None
    if sim:
        import socket

        from sim_hw.runner import EmbeddedSimRig

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        embedded = EmbeddedSimRig(channel="bench-rig-check", mavlink_port=port,
                                  interface="bdft_inproc").__enter__()
        cfg = cfg.model_copy(update={"mavlink": f"udpout:127.0.0.1:{port}"})
    from can import CanError

    from drivers.clock import ClockStalled

    try:
        with RigConnection.open(cfg, simulated_time=sim or virtual_time) as rig:
            report = check_rig(rig, seconds, tare=tare)
    except (ClockStalled, CanError, OSError) as exc:
        console.print(f"[red]cannot read the rig at {cfg.can}:[/red] {exc}")
        raise typer.Exit(1) from exc
    finally:
        if embedded is not None:
            embedded.close()
    bad = [n for n, h in report["nodes"].items() if h["state"] in ("missing", "lost", "fault")]
    if as_json:
        print(json.dumps(report, indent=2, default=str))
    else:
        _print_report(report)
    if bad:
        if not as_json:
            console.print(f"[red]nodes missing, lost or in fault: {', '.join(bad)}[/red]")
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


if __name__ == "__main__":
    app()
