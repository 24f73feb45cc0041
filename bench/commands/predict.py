"""``bench predict``: H_BDFT and H_FDFT on a new lever from a campaign's FRFs."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from bench.commands.console import console
from bench.commands.options import OUT

__all__ = ["predict_cmd"]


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
    out: str = OUT, name: str = typer.Option("lever", "--name", help="output file stem"),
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
                    "within √(r₁² + r₂²)"):
            table.add_column(col, justify="right")
        for band, a in comparison.items():
            table.add_row(band, f"{a['max_db']:.2f}", f"{a['median_db']:.2f}",
                          f"{a['max_deg']:.1f}", f"{a['median_deg']:.1f}",
                          f"{100 * a['inside_share']:.0f} %")
        console.print(table)
    console.print(f"prediction: {doc}\nreport: {page}")
