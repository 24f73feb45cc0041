"""``bench recover`` (a truncated recording made readable) and ``bench export`` (an FRF as
UFF 58)."""

from __future__ import annotations

from pathlib import Path

import typer

from bench.commands.console import console

__all__ = ["export", "recover_cmd"]


def recover_cmd(file: str, out: str = typer.Option(None, "--out")) -> None:
    """Rebuild a truncated MCAP recording into a valid one."""
    from protocols.recording import recover

    try:
        path, saved = recover(file, out)
    except (ValueError, OSError) as exc:
        console.print(f"[red]cannot recover {file}:[/red] {exc}")
        raise typer.Exit(1) from exc
    console.print(f"recovered {saved} messages into {path}")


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
