"""``bench predict``: the FRFs a pilot would give on a lever not yet built, from the FRF files
of a campaign on the lever that exists (science.md §7, :mod:`analysis.prediction`).

The inputs are checked before anything is written: each file must hold the FRF its role needs
(H_BDFT: seat acceleration → lever angle; H_FDFT and H_CD: stinger torque → lever angle), all
on one grid, each with the lever its run recorded. The outputs are
``<name>.prediction.json`` (``h_bdft`` and ``h_fdft`` in the FRF JSON layout, estimator
``"prediction"``, readable by :func:`analysis.frf_io.load_frf`; κ, the Monte Carlo intervals,
the lever change and every input's file and run) and ``<name>.prediction.html``.
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis import strict_json
from analysis.decomposition import DEFAULT_BANDS_HZ
from analysis.frf_base import frf_document
from analysis.frf_io import AnyFRF, load_frf
from analysis.lever import LeverParams
from analysis.line_errors import joint_pair_covariance, line_errors
from analysis.mimo import TWO_INPUT_ESTIMATORS
from analysis.prediction import KAPPA_FLAG, LeverChange, Prediction, fit_impedance, monte_carlo, \
    predict
from bench.report_page import write_report_page
from protocols.together import first_apart

__all__ = ["PredictionInputs", "agreement", "campaign_inputs", "change_from_cd",
           "input_from_document", "prediction_document", "read_input", "run_prediction",
           "write_prediction"]

#: the FRF each role needs: (input channel, output channel)
ROLES = {"h_bdft": ("seat_accel", "theta_cd"), "h_fdft": ("stinger_torque", "theta_cd"),
         "h_cd": ("stinger_torque", "theta_cd")}


@dataclass(frozen=True)
class Input:
    """One FRF file read for a role, with the lever its run recorded."""

    role: str
    path: Path
    frf: AnyFRF
    run: dict[str, Any]

    @property
    def lever(self) -> LeverParams:
        doc = self.run.get("lever")
        if not isinstance(doc, dict):
            raise ValueError(f"{self.path}: its run recorded no lever (written before runs "
                             "recorded theirs): the old lever is unknown")
        return LeverParams.model_validate(doc)


def read_input(role: str, path: str | Path) -> Input:
    """The FRF in ``path`` for ``role`` (h_bdft, h_fdft, h_cd); ``ValueError`` names the file
    and what is wrong with it."""
    p = Path(path)
    try:
        doc = frf_document(p.read_bytes())
    except OSError as exc:
        raise ValueError(f"{p}: {exc.strerror or exc}") from None
    return input_from_document(role, doc, p)


def input_from_document(role: str, doc: dict[str, Any], where: Path) -> Input:
    """The FRF document ``doc`` (read from ``where``) for ``role``, checked like a file."""
    try:
        frf = load_frf(json.dumps(doc))
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    p = where
    want = ROLES[role]
    got = (frf.input.name, frf.output[0].name)
    if got != want:
        raise ValueError(f"{p}: holds {got[1]} / {got[0]} ({doc.get('name', '?')}), not "
                         f"the {want[1]} / {want[0]} of {role}")
    return Input(role, p, frf, doc.get("run") or {})


#: The FRF a prediction takes for each role, from a separate campaign's runs or the
#: combined one's.
_CAMPAIGN_FRFS = {"h_bdft": (("bdft", "h_bdft"), ("fdbt", "h_bdft")),
                  "h_fdft": (("fdft", "h_fdft"), ("fdbt", "h_fdft")),
                  "h_cd": (("cd", "h_cd"),)}


def campaign_inputs(folder: str | Path) -> dict[str, Input]:
    """H_BDFT, H_FDFT and H_CD of the newest campaign in ``folder`` (separate tests, or the
    combined test's two FRFs), paired by what each FRF file says of its run — the campaign
    it was filed under, or, written before runs said so, its run's id less the test — never
    by the files' names. ``ValueError`` when the newest campaign lacks one, or when its runs
    do not belong together (:func:`protocols.together.first_apart`), naming both."""
    d = Path(folder)
    if not d.is_dir():
        raise ValueError(f"{d}: no such campaign folder")
    campaigns: dict[str, dict[tuple[str, str], tuple[Path, dict[str, Any]]]] = {}
    for path in sorted(d.glob("*.frf.json")):
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: not an FRF file ({exc})") from None
        run = doc.get("run") or {}
        test, name = run.get("test"), doc.get("name") or f"h_{run.get('test')}"
        if not test or not run.get("id"):
            continue  # not a run's FRF (a prediction, an export)
        key = (run.get("context") or {}).get("campaign") or \
            str(run["id"]).removesuffix(f"-{test}")
        campaigns.setdefault(key, {})[(test, name)] = (path, doc)
    ready = {key: files for key, files in campaigns.items()
             if all(any(f in files for f in _CAMPAIGN_FRFS[r]) for r in ("h_bdft", "h_fdft"))}
    if not ready:
        raise ValueError(f"{d}: no campaign with both an H_BDFT and an H_FDFT (a campaign's "
                         "BDFT and FDFT runs, or the combined test's)")
    files = ready[max(ready, key=lambda k: max(doc["run"].get("started_at") or ""
                                               for _, doc in ready[k].values()))]
    chosen = {role: next(files[f] for f in want if f in files)
              for role, want in _CAMPAIGN_FRFS.items() if any(f in files for f in want)}
    _check_one_campaign(chosen)
    return {role: input_from_document(role, doc, path) for role, (path, doc) in chosen.items()}


def _check_one_campaign(chosen: dict[str, tuple[Path, dict[str, Any]]]) -> None:
    apart = first_apart([(path.name, {**(doc["run"].get("context") or {}), **doc["run"]})
                         for path, doc in chosen.values()])
    if apart is not None:
        raise ValueError(f"{apart.first} and {apart.other} are not of one campaign: "
                         f"{apart.why()}")


def change_from_cd(old_cd: Input, new_cd: Input, d_static_moment_kgm: float,
                   theta0_deg: float) -> LeverChange:
    """ΔJ, Δc, ΔK from the impedance fits of the old and the new lever's H_CD (a CD run of
    the prototype), with their covariance; ΔS is given (a CD test never sees it)."""
    fits = [fit_impedance(line_errors(x.frf), x.frf.freq_hz) for x in (old_cd, new_cd)]
    (t_old, c_old), (t_new, c_new) = fits
    d = t_new - t_old
    return LeverChange(float(d[0]), float(d[1]), float(d[2]), d_static_moment_kgm, theta0_deg,
                       cov=c_old + c_new)


@dataclass(frozen=True)
class PredictionInputs:
    bdft: Input
    fdft: Input

    def check(self) -> np.ndarray:
        f_b, f_f = self.bdft.frf.freq_hz, self.fdft.frf.freq_hz
        if f_b.shape != f_f.shape or not np.allclose(f_b, f_f, rtol=1e-9, atol=1e-9):
            raise ValueError(f"{self.bdft.path} and {self.fdft.path} are on different "
                             f"frequency grids ({f_b.size} and {f_f.size} lines)")
        old_b, old_f = self.bdft.lever, self.fdft.lever
        if old_b != old_f:
            raise ValueError(f"{self.bdft.path} and {self.fdft.path} were measured on "
                             "different levers")
        return f_b


def _joint(inputs: PredictionInputs) -> np.ndarray | None:
    """The cross-covariance of H_BDFT and H_FDFT when one combined run measured both."""
    b, f = inputs.bdft.frf, inputs.fdft.frf
    same_run = inputs.bdft.run.get("id") is not None and \
        inputs.bdft.run.get("id") == inputs.fdft.run.get("id")
    if same_run and b.estimator == f.estimator in TWO_INPUT_ESTIMATORS and \
            b.h_pairs.shape == f.h_pairs.shape:
        return joint_pair_covariance(b.h_pairs, f.h_pairs)[:, :2, 2:]
    return None


def run_prediction(inputs: PredictionInputs, change: LeverChange, *, mc_draws: int = 10_000,
                   seed: int = 0) -> Prediction:
    """Check the inputs and the change, then predict with first-order errors and Monte Carlo."""
    freq = inputs.check()
    change.check_stable(inputs.bdft.lever)
    g0, f0 = line_errors(inputs.bdft.frf), line_errors(inputs.fdft.frf)
    joint = _joint(inputs)
    p = predict(g0, f0, change, freq, joint_g0_f0=joint)
    mc = monte_carlo(g0, f0, change, freq, n=mc_draws, seed=seed,
                     joint_g0_f0=joint) if mc_draws else {}
    return Prediction(p.freq_hz, p.h_bdft, p.h_fdft, p.kappa, p.change, p.route, mc)


def agreement(p: Prediction, direct: AnyFRF) -> dict[str, Any]:
    """Per band: max and median |Δ| of gain (dB) and phase (°) between the predicted and a
    directly measured H_BDFT, and the share of lines where |predicted − direct| is within
    √(r₁² + r₂²) of the two 95 % radii (two independent errors; their sum would be looser)."""
    if direct.freq_hz.shape != p.freq_hz.shape or not np.allclose(direct.freq_hz, p.freq_hz):
        raise ValueError("the direct measurement is on another frequency grid")
    pred, meas = p.h_bdft.hv, direct.hv
    d_db = 20 * np.log10(np.abs(pred) / np.abs(meas))
    d_deg = np.degrees(np.angle(pred / meas))
    inside = np.abs(pred - meas) <= np.hypot(p.h_bdft.ci95_radius(), direct.ci95_radius())
    out = {}
    for name, lo, hi in DEFAULT_BANDS_HZ:
        m = (p.freq_hz >= lo - 1e-9) & (p.freq_hz <= hi + 1e-9)
        out[name] = {"max_db": float(np.max(np.abs(d_db[m]))),
                     "median_db": float(np.median(np.abs(d_db[m]))),
                     "max_deg": float(np.max(np.abs(d_deg[m]))),
                     "median_deg": float(np.median(np.abs(d_deg[m]))),
                     "inside_share": float(np.mean(inside[m])), "n_lines": int(m.sum())}
    return out


def prediction_document(p: Prediction, inputs: PredictionInputs,
                        comparison: dict[str, Any] | None) -> dict[str, Any]:
    return {
        "estimator": "prediction", "route": p.route, "freq_hz": p.freq_hz.tolist(),
        "h_bdft": p.h_bdft.to_dict(), "h_fdft": p.h_fdft.to_dict(),
        "kappa": p.kappa.tolist(), "kappa_flag": KAPPA_FLAG,
        "flagged_hz": p.freq_hz[p.flagged].tolist(),
        "mc": {name: mc.to_dict() for name, mc in p.mc.items()},
        "change": p.change.to_dict(), "old_lever": inputs.bdft.lever.model_dump(),
        "inputs": {x.role: {"file": str(x.path), "run": x.run.get("id"),
                            "estimator": x.frf.estimator}
                   for x in (inputs.bdft, inputs.fdft)},
        "comparison": comparison,
    }


def write_prediction(p: Prediction, inputs: PredictionInputs, out: Path, name: str,
                     direct: AnyFRF | None = None) -> tuple[Path, Path, dict[str, Any] | None]:
    """``<name>.prediction.json`` and ``<name>.prediction.html`` in ``out``."""
    from bench.report import bode_png

    comparison = agreement(p, direct) if direct is not None else None
    out.mkdir(parents=True, exist_ok=True)
    doc_path = out / f"{name}.prediction.json"
    doc_path.write_text(strict_json.dumps(prediction_document(p, inputs, comparison)))
    old = inputs.bdft.frf
    lo, hi = old.gain_ci95
    curves = [{"label": "old lever, measured", "h": old.hv, "lo": lo, "hi": hi,
               "phase_hw_deg": old.phase_ci95_deg, "coherence": old.coherence}]
    lo1, hi1 = p.h_bdft.gain_ci95
    curves.append({"label": "new lever, predicted", "h": p.h_bdft.hv, "lo": lo1, "hi": hi1,
                   "phase_hw_deg": p.h_bdft.phase_ci95_deg, "style": "--"})
    if direct is not None:
        curves.append({"label": "new lever, measured", "h": direct.hv, "style": ":",
                       "coherence": direct.coherence})
    png = bode_png("H_BDFT — old lever, new lever predicted", p.freq_hz, curves, "rad/(m/s²)")
    rows = "".join(f"<tr><td>{html.escape(b)}</td><td>{a['max_db']:.2f}</td>"
                   f"<td>{a['median_db']:.2f}</td><td>{a['max_deg']:.1f}</td>"
                   f"<td>{a['median_deg']:.1f}</td><td>{100 * a['inside_share']:.0f} %</td></tr>"
                   for b, a in (comparison or {}).items())
    table = ("<h2>Predicted against measured on the new lever</h2><table><tr><th>band</th>"
             "<th>max |Δ| dB</th><th>median dB</th><th>max |Δ| °</th><th>median °</th>"
             "<th>within √(r₁² + r₂²) of the 95 % radii</th></tr>"
             f"{rows}</table>") if rows else ""
    flagged = p.freq_hz[p.flagged]
    kappa = (f"<p>κ = 1/|1 + F₀ΔZ| above {KAPPA_FLAG:g} (errors amplified there, at the new "
             f"coupled resonance): {', '.join(f'{x:.1f}' for x in flagged)} Hz.</p>"
             if flagged.size else f"<p>κ stays below {KAPPA_FLAG:g} on every line "
             f"(largest {p.kappa.max():.2f}).</p>")
    change = ", ".join(f"{k} = {v:.4g}" for k, v in p.change.to_dict().items()
                       if isinstance(v, float))
    html_path = out / f"{name}.prediction.html"
    write_report_page(html_path, title=f"Lever prediction {name}",
                      heading="What the new lever does to this pilot", body=f"""
<p>Lever change: {html.escape(change)}. From {html.escape(str(inputs.bdft.path.name))} and
{html.escape(str(inputs.fdft.path.name))} ({p.route} route; 95 % bands first order).</p>
{kappa}{table}
<img alt="H_BDFT prediction" src="data:image/png;base64,{png}">""")
    return doc_path, html_path, comparison

