"""A study's summary: ``DIR/study.json`` and ``DIR/report.html`` from its filed sessions.

Per task and FRF (H_BDFT as measured directly, H_ADM from CD and FDFT, H_B2FOL), across
subjects (each subject's sessions averaged first, so N counts subjects):

- per line the median and 5/25/75/95 % bands of the gain (dB) and phase, with N;
- the min–max envelope, with the Wilks note while N < 46;
- the response mean (the complex mean of the subjects' FRFs) beside the property-based mean
  (the pilot model at the mean fitted parameters);
- per band the Bland–Altman repeatability coefficient of the band's mean gain (dB) over the
  sessions, with its 95 % interval;
- the pilot-model fit of every subject × task × session, and per task the fitted parameters'
  mean and covariance (exported for later use) — scored against the simulator's truth when
  the sessions carry it.
"""

from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from analysis import strict_json
from analysis.decomposition import DEFAULT_BANDS_HZ, decompose
from analysis.frf_io import AnyFRF, load_frf
from analysis.lever import LeverParams
from analysis.line_errors import LineErrors, line_errors, propagate
from analysis.pilot_fit import FIT_PARAMETERS, PilotFit, fit_pilot
from analysis.pilot_model import PilotParams, PilotTask, pilot_frfs
from analysis.population_stats import (
    PERCENTILES,
    gain_phase_percentiles,
    min_max_confidence,
    min_n_for_min_max,
    repeatability,
)
from analysis.subject import Anthropometry
from bench.report_page import write_report_page
from bench.study.design import StudyError
from bench.study.runner import SESSION_FILE

__all__ = ["FRFS", "MEASUREMENT_ERROR_REL", "SessionData", "load_sessions", "study_document",
           "write_study_report"]

#: The measured FRFs' error the estimators' scatter does not show, relative: added to every
#: line's variance before H_ADM is derived and the pilot fitted. On the simulated rig without
#: realism the mean of 24 sessions' H_CD and H_FDFT departs from its continuous model by up to
#: 0.34 % and 0.45 % at 7.5 Hz (its discrete-time integration), 3–7 standard errors: without
#: it, the position task's fits held the truth in 83–92 % of their 95 % intervals, with it in
#: 92–96 %. On a real rig, the calibration's uncertainty belongs here.
MEASUREMENT_ERROR_REL = 0.005

#: The FRFs summarised, in the report's order.
FRFS = ("h_bdft", "h_adm", "h_b2fol")
_BANDS = tuple((name.removesuffix(" Hz"), lo, hi) for name, lo, hi in DEFAULT_BANDS_HZ)


@dataclass
class SessionData:
    """One filed session: per task each FRF on the common grid with its variance."""

    code: str
    session: int
    anthropometry: Anthropometry
    lever: LeverParams
    freq_hz: np.ndarray
    frfs: dict[PilotTask, dict[str, tuple[np.ndarray, np.ndarray]]] = field(default_factory=dict)
    truth: dict[PilotTask, PilotParams] | None = None


def _errors(frf: AnyFRF, error_rel: float) -> LineErrors:
    """The estimate's per-line errors (:func:`~analysis.line_errors.line_errors`) with a
    circular ``(error_rel·|H|)²`` added to their covariance."""
    e = line_errors(frf)
    floor = 0.5 * (error_rel * np.abs(e.value)) ** 2
    return LineErrors(e.value, e.cov + floor[:, None, None] * np.eye(2), e.dof)


def _load(folder: Path, name: str) -> AnyFRF:
    path = folder / name
    try:
        return load_frf(path)
    except (OSError, ValueError) as exc:
        raise StudyError(f"{path}: {exc}") from None


def load_sessions(out: Path, error_rel: float = MEASUREMENT_ERROR_REL) -> list[SessionData]:
    """Every ``*/session-*/session.json`` under ``out``, its FRFs loaded; ``error_rel`` is
    added to their variances (:data:`MEASUREMENT_ERROR_REL`)."""
    paths = sorted(out.glob(f"*/session-*/{SESSION_FILE}"))
    if not paths:
        raise StudyError(f"{out}: no filed session (*/session-*/{SESSION_FILE})")
    sessions = []
    for path in paths:
        try:
            doc = json.loads(path.read_text())
            folder = path.parent
            lever = LeverParams.model_validate(doc["lever"])
            anthro = Anthropometry.model_validate(
                {k: doc["subject"][k] for k in Anthropometry.model_fields})
            cd = _load(folder, doc["runs"]["cd"]["frf"])
            data = SessionData(doc["subject"]["code"], int(doc["session"]), anthro, lever,
                               np.asarray(cd.freq_hz, dtype=float))
            for task_name, tests in doc["runs"].items():
                if task_name == "cd":
                    continue
                task = PilotTask(task_name)
                fdft, b2fol, bdft = (_load(folder, tests[t]["frf"])
                                     for t in ("fdft", "b2fol", "bdft"))
                for frf in (fdft, b2fol, bdft):
                    if not np.allclose(frf.freq_hz, data.freq_hz):
                        raise StudyError(f"{folder}: the runs of {task} are not on CD's lines")
                dec = decompose(cd, fdft, b2fol, lever.h_cdft)
                e_cd, e_fdft = _errors(cd, error_rel), _errors(fdft, error_rel)
                # H_ADM = 1/(1/H_CD − 1/H_FDFT):
                # ∂/∂H_CD = H_ADM²/H_CD², ∂/∂H_FDFT = −H_ADM²/H_FDFT²
                cov_adm, _ = propagate([dec.h_adm**2 / e_cd.value**2,
                                        -(dec.h_adm**2) / e_fdft.value**2], [e_cd, e_fdft])
                data.frfs[task] = {
                    "h_adm": (dec.h_adm, np.trace(cov_adm, axis1=1, axis2=2)),
                    "h_b2fol": (b2fol.hv, _errors(b2fol, error_rel).variance),
                    "h_bdft": (bdft.hv, _errors(bdft, error_rel).variance)}
            if doc.get("truth"):
                data.truth = {PilotTask(t): PilotParams.model_validate(p)
                              for t, p in doc["truth"].items()}
        except StudyError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise StudyError(f"{path}: not a session document: {type(exc).__name__}: {exc}") \
                from None
        sessions.append(data)
    levers = {s.lever.model_dump_json() for s in sessions}
    if len(levers) > 1:
        raise StudyError(f"{out}: the sessions were measured on different levers")
    return sessions


def _percentile_doc(values: np.ndarray) -> dict[str, list[float]]:
    return {f"p{q}": v.tolist() for q, v in zip(PERCENTILES, values)}


def _gain_phase(h: np.ndarray) -> dict[str, list[float]]:
    return {"gain_db": (20 * np.log10(np.abs(h))).tolist(),
            "phase_deg": np.degrees(np.unwrap(np.angle(h))).tolist()}


def study_document(sessions: list[SessionData], name: str = "",
                   error_rel: float = MEASUREMENT_ERROR_REL) -> dict[str, Any]:
    """Everything ``study.json`` holds (see the module docstring)."""
    f = sessions[0].freq_hz
    lever = sessions[0].lever
    codes = sorted({s.code for s in sessions})
    tasks = [t for t in PilotTask if any(t in s.frfs for s in sessions)]
    n_sessions = max(s.session for s in sessions)
    wilks_n = min_n_for_min_max()
    doc: dict[str, Any] = {
        "name": name, "subjects": codes, "tasks": [str(t) for t in tasks],
        "sessions": n_sessions, "freq_hz": f.tolist(), "percentiles": list(PERCENTILES),
        "bands": {}, "repeatability": {}, "fits": {}, "lever": lever.model_dump(),
        "wilks": {"n_for_90_95": wilks_n}, "measurement_error_rel": error_rel}
    for task in tasks:
        fits = []
        for s in sessions:
            if task in s.frfs:
                (adm, v_adm), (b2, v_b2) = s.frfs[task]["h_adm"], s.frfs[task]["h_b2fol"]
                fit = fit_pilot(f, adm, v_adm, b2, v_b2, s.lever.grip_arm_m,
                                PilotParams.reference(s.anthropometry, task), bands=_BANDS)
                fits.append((s, fit))
        fit_doc, mean_pilot = _fit_summary(fits, task)
        doc["fits"][str(task)] = fit_doc
        prop = pilot_frfs(f, mean_pilot, lever)
        doc["bands"][str(task)], doc["repeatability"][str(task)] = {}, {}
        measured = [c for c in codes if any(s.code == c and task in s.frfs for s in sessions)]
        for frf in FRFS:
            per_subject = np.array([np.mean([s.frfs[task][frf][0] for s in sessions
                                             if s.code == c and task in s.frfs], axis=0)
                                    for c in measured])
            n = len(per_subject)
            gain, phase = gain_phase_percentiles(per_subject)
            g_all = 20 * np.log10(np.abs(per_subject))
            conf = min_max_confidence(n)
            doc["bands"][str(task)][frf] = {
                "N": n, "gain_db": _percentile_doc(gain), "phase_deg": _percentile_doc(phase),
                "min_db": g_all.min(axis=0).tolist(), "max_db": g_all.max(axis=0).tolist(),
                "min_max_note": "" if n >= wilks_n else (
                    f"N = {n} < {wilks_n}: the min–max of {n} subjects covers 90 % of the "
                    f"population with {100 * conf:.0f} % confidence only (Wilks), not 95 %"),
                "response_mean": _gain_phase(per_subject.mean(axis=0)),
                "property_mean": _gain_phase(prop[frf])}
            doc["repeatability"][str(task)][frf] = _repeatability(sessions, task, frf, codes)
    return doc


def _fit_summary(fits: list[tuple[SessionData, PilotFit]], task: PilotTask
                 ) -> tuple[dict[str, Any], PilotParams]:
    """The fits of one task: each one, the parameters' mean and covariance, how often each
    was identified and (simulated rig) how often the truth lay inside its interval; and the
    mean pilot (its torso mass the subjects' mean) for the property-based mean."""
    values = np.array([[fit.parameters[n].value for n in FIT_PARAMETERS] for _, fit in fits])
    mean = values.mean(axis=0)
    cov = np.cov(values, rowvar=False) if len(fits) > 1 else np.zeros((len(mean),) * 2)
    m_t = float(np.mean([fit.pilot.m_t_kg for _, fit in fits]))
    pilot = fits[0][1].pilot.model_copy(update={"m_t_kg": m_t,
                                                **dict(zip(FIT_PARAMETERS, map(float, mean)))})
    summary: dict[str, Any] = {
        "N": len(fits), "names": list(FIT_PARAMETERS), "mean": mean.tolist(),
        "covariance": cov.tolist(), "pilot": pilot.model_dump(),
        "identified_fraction": {n: float(np.mean([fit.parameters[n].identified
                                                  for _, fit in fits]))
                                for n in FIT_PARAMETERS},
        "per_session": [{"subject": s.code, "session": s.session, **fit.to_dict()}
                        for s, fit in fits]}
    scored = [(s, fit) for s, fit in fits if s.truth and task in s.truth]
    if scored:
        summary["truth_coverage"] = {
            n: float(np.mean([fit.parameters[n].ci95[0] <= getattr(s.truth[task], n)
                              <= fit.parameters[n].ci95[1] for s, fit in scored]))
            for n in FIT_PARAMETERS}
    return summary, pilot


def _repeatability(sessions: list[SessionData], task: PilotTask, frf: str, codes: list[str]
                   ) -> dict[str, Any]:
    by_subject = {c: {s.session: s for s in sessions if s.code == c and task in s.frfs}
                  for c in codes}
    ks = sorted({k for v in by_subject.values() for k in v})
    complete = [c for c in codes if len(by_subject[c]) == len(ks)]
    if len(ks) < 2 or not complete:
        return {"note": "needs every subject in two sessions or more"}
    f = sessions[0].freq_hz
    out = {}
    for band, lo, hi in _BANDS:
        m = (f >= lo - 1e-9) & (f <= hi + 1e-9)
        x = np.array([[np.mean(20 * np.log10(np.abs(by_subject[c][k].frfs[task][frf][0][m])))
                       for k in ks] for c in complete])
        r = repeatability(x)
        out[band] = {"coefficient_db": r.coefficient, "ci95_db": list(r.ci95),
                     "s_w_db": r.s_w, "dof": r.dof, "N": r.n_subjects}
    return out


# -- the page --------------------------------------------------------------------------------

_TITLES = {"h_bdft": "H_BDFT (direct), rad/(m/s²)", "h_adm": "H_ADM, rad/(N m)",
           "h_b2fol": "H_B2FOL, N m/(m/s²)"}
_COLOURS = {"position": "tab:red", "relax": "tab:blue", "force": "tab:green"}


def _band_figure(doc: dict[str, Any], frf: str) -> str:
    import matplotlib.pyplot as plt

    from bench.report import png_base64

    f = np.asarray(doc["freq_hz"])
    fig, (ax_g, ax_p) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for task in doc["tasks"]:
        b, c = doc["bands"][task][frf], _COLOURS.get(task, "k")
        g, p = b["gain_db"], b["phase_deg"]
        ax_g.fill_between(f, g["p5"], g["p95"], color=c, alpha=0.12, lw=0)
        ax_g.fill_between(f, g["p25"], g["p75"], color=c, alpha=0.3, lw=0)
        ax_g.plot(f, g["p50"], color=c, lw=1.8, label=f"{task}: median, N = {b['N']}")
        ax_g.plot(f, b["min_db"], color=c, lw=0.7, ls=":")
        ax_g.plot(f, b["max_db"], color=c, lw=0.7, ls=":")
        ax_g.plot(f, b["response_mean"]["gain_db"], color=c, lw=1.0, ls="--")
        ax_g.plot(f, b["property_mean"]["gain_db"], color=c, lw=1.0, ls="-.")
        ax_p.fill_between(f, p["p5"], p["p95"], color=c, alpha=0.12, lw=0)
        ax_p.fill_between(f, p["p25"], p["p75"], color=c, alpha=0.3, lw=0)
        ax_p.plot(f, p["p50"], color=c, lw=1.8)
    ax_g.set_ylabel("gain, dB")
    ax_g.set_title(_TITLES[frf], fontsize=10)
    ax_g.legend(fontsize=8)
    ax_g.grid(alpha=0.3)
    ax_p.set_ylabel("phase, ° (about the median)")
    ax_p.set_xlabel("frequency, Hz")
    ax_p.grid(alpha=0.3)
    return png_base64(fig)


def _parameter_figure(doc: dict[str, Any]) -> str:
    import matplotlib.pyplot as plt

    from bench.report import png_base64

    fig, axes = plt.subplots(1, len(FIT_PARAMETERS), figsize=(14, 3.2))
    for ax, name in zip(axes, FIT_PARAMETERS):
        for i, task in enumerate(doc["tasks"]):
            vals = [s["parameters"][name]["value"] for s in doc["fits"][task]["per_session"]]
            ok = [s["parameters"][name]["identified"]
                  for s in doc["fits"][task]["per_session"]]
            x = i + np.linspace(-0.15, 0.15, len(vals))
            c = _COLOURS.get(task, "k")
            ax.scatter(x, vals, s=14, edgecolors=c, linewidths=0.8,
                       facecolors=[c if o else "none" for o in ok])
        ax.set_xticks(range(len(doc["tasks"])), doc["tasks"], fontsize=7)
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle("fitted parameters per subject × session (hollow: not identified)", fontsize=9)
    return png_base64(fig)


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def _body(doc: dict[str, Any]) -> str:
    """The report's body (the page around it: :func:`bench.report_page.write_report_page`)."""
    e = html.escape
    parts = [f"<p>{len(doc['subjects'])} subjects, tasks {', '.join(doc['tasks'])}, "
             f"{doc['sessions']} session(s). Bands count subjects (N); each subject's sessions "
             "are averaged first.</p>"]
    for frf in FRFS:
        parts.append(f"<h2>{e(_TITLES[frf])}</h2>")
        notes = {doc["bands"][t][frf]["min_max_note"] for t in doc["tasks"]} - {""}
        parts += [f"<p><em>{e(n)}</em></p>" for n in sorted(notes)]
        parts.append(f"<img src='data:image/png;base64,{_band_figure(doc, frf)}'>"
                     "<p>Solid: median; shaded: 25–75 % and 5–95 % of the subjects; dotted: "
                     "min–max; dashed: response mean; dash-dot: property-based mean.</p>")
    parts.append("<h2>Repeatability (Bland–Altman, 2.77 s_w of the band's mean gain)</h2>"
                 "<table><tr><th>task</th><th>FRF</th><th>band, Hz</th><th>coefficient, dB"
                 "</th><th>95 % interval, dB</th><th>N</th></tr>")
    for task in doc["tasks"]:
        for frf in FRFS:
            rep = doc["repeatability"][task][frf]
            if "note" in rep:
                parts.append(f"<tr><td>{task}</td><td>{frf}</td><td colspan=4>"
                             f"{e(rep['note'])}</td></tr>")
                continue
            for band, r in rep.items():
                parts.append(f"<tr><td>{task}</td><td>{frf}</td><td>{band}</td>"
                             f"<td>{r['coefficient_db']:.2f}</td><td>{r['ci95_db'][0]:.2f}–"
                             f"{r['ci95_db'][1]:.2f}</td><td>{r['N']}</td></tr>")
    parts.append("</table><h2>Fitted pilot model (science.md §5)</h2>"
                 f"<img src='data:image/png;base64,{_parameter_figure(doc)}'>"
                 "<table><tr><th>task</th><th>parameter</th><th>mean</th><th>sd</th>"
                 "<th>identified</th><th>truth inside 95 %</th></tr>")
    for task in doc["tasks"]:
        fit = doc["fits"][task]
        for i, name in enumerate(fit["names"]):
            cover = fit.get("truth_coverage", {}).get(name)
            parts.append(f"<tr><td>{task}</td><td>{name}</td><td>{_fmt(fit['mean'][i])}</td>"
                         f"<td>{_fmt(math.sqrt(max(fit['covariance'][i][i], 0)))}</td>"
                         f"<td>{100 * fit['identified_fraction'][name]:.0f} %</td>"
                         f"<td>{'-' if cover is None else f'{100 * cover:.0f} %'}</td></tr>")
    parts.append("</table><p>Fixed in every fit: torso mass (anthropometry), reflex delay and "
                 "lag (reference model). A parameter whose 95 % interval is wider than its "
                 "value is counted as not identified. Every measured line's variance includes "
                 f"a {100 * doc['measurement_error_rel']:g} % measurement error the "
                 "estimators' scatter does not show.</p>")
    return "\n".join(parts)


def write_study_report(out: Path, name: str = "",
                       error_rel: float = MEASUREMENT_ERROR_REL) -> tuple[Path, Path]:
    """Summarise the sessions filed under ``out``: ``study.json`` and ``report.html``."""
    sessions = load_sessions(out, error_rel)
    doc = study_document(sessions, name or out.name, error_rel)
    js, page = out / "study.json", out / "report.html"
    js.write_text(strict_json.dumps(doc))
    write_report_page(page, title=f"study {doc['name']}", heading=f"Study {doc['name']}",
                      body=_body(doc), wide=True)
    return js, page

