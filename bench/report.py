"""The campaign report: Bode plots (magnitude, phase, coherence, 95 % bands) as PNG images
in one self-contained HTML page, like the source paper's figures 4, 6, 8, 10 and 16."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from analysis.frf_base import RESOLVED_SHARE_MIN, is_noise_floor, resolved_share  # noqa: E402
from bench.report_page import write_report_page  # noqa: E402

__all__ = ["bode_png", "distortion_png", "png_base64", "write_axes_report", "write_report"]


def png_base64(fig) -> str:
    """``fig`` laid out, as a base64 PNG for an ``<img>`` of a self-contained page; closed."""
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def bode_png(title: str, freq_hz: np.ndarray, curves: list[dict[str, Any]], unit: str) -> str:
    """A magnitude/phase/coherence figure as a base64 PNG.

    ``curves``: dicts with ``label``, ``h`` (complex), optional ``coherence``, ``lo``/``hi``
    (gain band), ``phase_hw_deg`` (phase band half-width), ``interpolated`` (lines it was not
    measured on, drawn as open circles) and ``style``; a dict without ``h`` draws only its
    ``coherence`` (the coherences an estimate without one of its own comes from).
    """
    fig, (ax_m, ax_p, ax_c) = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True,
                                           gridspec_kw={"height_ratios": [3, 2, 1.2]})
    for c in curves:
        style = c.get("style", "-")  # a format without a colour: the colour is shared
        if "floor" in c:  # a bound on |H| alone: no phase to draw
            ax_m.semilogy(freq_hz, c["floor"], style, lw=1.4, label=c["label"],
                          **({"color": c["color"]} if "color" in c else {}))
            if "coherence" in c:
                ax_c.plot(freq_hz, c["coherence"], style, lw=1.2)
            continue
        if "h" not in c:
            ax_c.plot(freq_hz, c["coherence"], style, lw=1.2, label=c["label"])
            ax_c.legend(fontsize=7, loc="lower right")
            continue
        mag = np.abs(c["h"])
        (line,) = ax_m.semilogy(freq_hz, mag, style, label=c["label"], lw=1.4,
                                **({"color": c["color"]} if "color" in c else {}))
        color = line.get_color()
        if "lo" in c:
            ax_m.fill_between(freq_hz, np.maximum(c["lo"], 1e-12), c["hi"],
                              color=line.get_color(), alpha=0.2, lw=0,
                              label=f"{c['label']}: 95 % bounds")
        phase = np.degrees(np.unwrap(np.angle(c["h"])))
        ax_p.plot(freq_hz, phase, style, color=color, lw=1.4)
        if np.any(c.get("interpolated", False)):
            at = np.asarray(c["interpolated"], dtype=bool)
            ax_m.plot(freq_hz[at], mag[at], "o", mfc="none", ms=3.5, color=color,
                      label=f"{c['label']}: between its {c.get('own', 'actuator')}'s lines")
            ax_p.plot(freq_hz[at], phase[at], "o", mfc="none", ms=3.5, color=color)
        if "phase_hw_deg" in c:
            hw = np.asarray(c["phase_hw_deg"], dtype=float)
            ax_p.fill_between(freq_hz, phase - hw, phase + hw, color=color, alpha=0.2, lw=0)
        if "coherence" in c:
            ax_c.plot(freq_hz, c["coherence"], style, color=color, lw=1.2)
    if all("floor" in c or "h" not in c for c in curves):
        ax_p.text(0.5, 0.5, "no phase: a noise floor bounds |H| only", ha="center",
                  va="center", transform=ax_p.transAxes, color="0.4")
    ax_m.set_title(title)
    ax_m.set_ylabel(f"|H| [{unit}]")
    ax_m.grid(True, which="both", alpha=0.3)
    ax_m.legend(fontsize=8)
    ax_p.set_ylabel("phase [°]")
    ax_p.grid(True, alpha=0.3)
    ax_c.set_ylabel("γ²")
    ax_c.set_ylim(0, 1.05)
    ax_c.set_xlabel("frequency [Hz]")
    ax_c.grid(True, alpha=0.3)
    return png_base64(fig)


def distortion_png(runs: dict[str, Any]) -> str | None:
    """Output level per line of each random-odd multisine run, excited and unexcited lines,
    dB against the excited lines' rms; None when no run has unexcited lines."""
    frfs = {t: r.frf for t, r in runs.items() if getattr(r.frf, "y_unexcited", np.zeros(0)).size}
    if not frfs:
        return None
    fig, axes = plt.subplots(len(frfs), 1, figsize=(7.5, 1.9 * len(frfs) + 0.6), sharex=True,
                             squeeze=False)
    for ax, (test, frf) in zip(axes[:, 0], frfs.items()):
        ref = np.sqrt(np.mean(np.abs(frf.y_mean) ** 2))
        ax.plot(frf.freq_hz, 20 * np.log10(np.abs(frf.y_mean) / ref), "o", ms=3,
                label="excited lines")
        ax.plot(frf.distortion_freq_hz, frf.distortion_db, "x", ms=4, color="tab:red",
                label=f"unexcited lines (level {frf.distortion_level_db:.0f} dB)")
        ax.set_ylabel(f"{test.upper()}: {frf.output[0].name}\n[dB]", fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    axes[0, 0].set_title("Output per line: nonlinear distortion and noise on unexcited lines")
    axes[-1, 0].set_xlabel("frequency [Hz]")
    return png_base64(fig)


def _runs_table(runs: dict[str, Any]) -> str:
    def cell(v: Any, fmt: str = "{}") -> str:
        return "–" if v is None else html.escape(fmt.format(v))

    rows = "".join(
        f"<tr><td>{t.upper()}</td><td>{html.escape(r.run_id)}</td><td>{r.state}</td>"
        f"<td>{r.frf.estimator}</td><td>{r.frf.n_averages}</td>"
        f"<td>{getattr(r.frf, 'periods_discarded', 0)}</td>"
        f"<td>{cell(r.stop_reason)}</td>"
        f"<td>{html.escape(', '.join(f'{ch} {c:.2f}' for ch, c in r.crest_factors.items() if c is not None)) or '–'}</td>"
        f"<td>{cell(getattr(r.frf, 'distortion_level_db', None), '{:.1f}')}</td></tr>"
        for t, r in runs.items())
    return ("<table><tr><th>test</th><th>run</th><th>outcome</th><th>estimator</th>"
            "<th>averages</th><th>periods discarded</th><th>stopped on</th>"
            "<th>crest factor (controlled)</th><th>distortion dB</th></tr>" + rows + "</table>")


def _measured(label: str, frf) -> dict[str, Any]:
    lo, hi = frf.gain_ci95
    return {"label": label, "h": frf.hv, "coherence": frf.coherence, "lo": lo, "hi": hi,
            "phase_hw_deg": frf.phase_ci95_deg,
            "interpolated": getattr(frf, "interpolated", np.zeros(frf.hv.shape, bool))}


def _interleaved_note(frfs: dict[str, Any]) -> str:
    """What the report says of FRFs measured on interleaved lines (empty for any other)."""
    counts = {name: int(np.sum(frfs[t].interpolated)) for t, name in
              (("fdft", "H_FDFT"), ("bdft", "H_BDFT")) if hasattr(frfs[t], "interpolated")}
    if not counts:
        return ""
    said = " and ".join(f"{name} on {n} of {frfs['bdft'].freq_hz.size} lines"
                        for name, n in counts.items())
    return (f"Note: the combined test played the shaker and the seat on alternate lines; each "
            f"FRF is measured on its own actuator's lines, and {said} come from a cubic spline "
            f"of 1/H between them (open circles in the plots).")


def write_report(result, subject: dict[str, Any], path: Path,
                 exact: dict[str, np.ndarray] | None = None) -> Path:
    """Write the HTML report of a complete campaign."""
    runs, d, cmp = result.runs, result.decomposition, result.comparison
    frfs, ids = result.frfs, result.run_ids
    f = d.freq_hz
    figures = []
    specs = [("cd", "H_CD — lever, pilot off (θ / stinger torque)", "rad/(N m)", "h_cd"),
             ("fdft", "H_FDFT — pilot holding the lever (θ / stinger torque)", "rad/(N m)",
              "h_fdft"),
             ("b2fol", "H_B2FOL — locked lever (grip torque / seat acceleration)",
              "N m/(m/s²)", "h_b2fol")]
    for test, title, unit, key in specs:
        curves = [_measured(f"measured ({ids[test]})", frfs[test])]
        if exact is not None:
            curves.append({"label": "model, exact", "h": exact[key], "style": "--", "color": "k"})
        figures.append((title, bode_png(title, f, curves, unit)))
    adm = [{"label": "H_ADM from CD and FDFT (eq. 4)", "h": d.h_adm},
           {"label": "γ² of CD", "coherence": frfs["cd"].coherence, "style": ":"},
           {"label": "γ² of FDFT", "coherence": frfs["fdft"].coherence, "style": "--"}]
    if exact is not None:
        adm.append({"label": "model, exact", "h": exact["h_adm"], "style": "--", "color": "k"})
    figures.append(("H_ADM — pilot admittance", bode_png("H_ADM — pilot admittance", f, adm,
                                                         "rad/(N m)")))
    direct = "direct (fdbt, the same run as H_FDFT)" if result.protocol == "combined" \
        else "direct (BDFT test)"
    bdft = [_measured(direct, frfs["bdft"]),
            {"label": "reconstructed (eq. 2)", "h": d.h_bdft, "style": "-."}]
    if exact is not None:
        bdft.append({"label": "model, exact", "h": exact["h_bdft"], "style": "--", "color": "k"})
    figures.append(("H_BDFT — direct and reconstructed",
                    bode_png("H_BDFT — direct and reconstructed", f, bdft, "rad/(m/s²)")))
    rows = "".join(
        f"<tr><td>{html.escape(name)}</td><td>{b.max_abs_mag_db:.2f}</td>"
        f"<td>{b.rms_mag_db:.2f}</td><td>{b.max_abs_phase_deg:.1f}</td>"
        f"<td>{b.rms_phase_deg:.1f}</td><td>{b.n_flagged}/{b.n_lines}</td></tr>"
        for name, b in cmp.bands.items())
    subj = ", ".join(f"{html.escape(str(k))}={html.escape(str(v))}" for k, v in subject.items())
    runs_html = _runs_table(runs)
    notes = "".join(f'<p class="note">Note: {html.escape(n)}.</p>'
                    for n in getattr(result, "notes", ()))
    if interleaved := _interleaved_note(frfs):
        notes += f'<p class="note">{html.escape(interleaved)}</p>'
    distortion = distortion_png(runs)
    if distortion is not None:
        figures.append(("Nonlinear distortion (random-odd multisine)", distortion))
    imgs = "".join(f'<h2>{html.escape(t)}</h2><img alt="{html.escape(t)}" '
                   f'src="data:image/png;base64,{png}">' for t, png in figures)
    return write_report_page(path, title="BDFT campaign report",
                             heading="Biodynamic feedthrough campaign", body=f"""
<p>Subject: {subj}. Protocol: {result.protocol}
({", ".join(t.upper() for t in runs)}).</p>{notes}{runs_html}
<h2>Reconstructed against direct H_BDFT</h2>
<table><tr><th>band</th><th>max |Δ| dB</th><th>rms dB</th><th>max |Δ| °</th><th>rms °</th>
<th>low-coherence lines</th></tr>{rows}</table>
{imgs}""")


_ORDINALS = {2: "second", 3: "third", 4: "fourth", 5: "fifth", 6: "sixth"}


def _axis_curves(axis: str, frf, exact: np.ndarray | None) -> tuple[list[dict[str, Any]], str]:
    """The curves of one axis's FRF (a noise floor where it resolves nothing) and how it is
    shown."""
    if is_noise_floor(frf):
        curves = [{"label": f"noise floor along {axis}: |H| + 95 % radius",
                   "floor": frf.gain_ci95[1], "coherence": frf.coherence, "style": ":"}]
        shown = "noise floor"
    else:
        curves = [_measured(f"measured along {axis}", frf) | {"own": "axis"}]
        shown = "FRF"
    if exact is not None and np.any(np.abs(exact) > 0):
        curves.append({"label": "model, exact", "h": exact, "style": "--", "color": "k"})
    return curves, shown


def _design_note(result) -> str:
    """How a run in several axes shared the band among them, for people."""
    if result.frf.estimator == "mimo-welch":
        return ("Each axis had its own random drive on the whole band; the FRFs are the "
                "multi-input estimate H = G_yx·G_xx⁻¹, each axis's own path with the other "
                "inputs held at zero, and their coherence is each input's partial coherence "
                "with the output.")
    return (f"Each axis played its own multisine lines, every {_ORDINALS[len(result.axes)]} "
            f"line of the set (the first axis, {html.escape(result.axes[0])}, with the set's "
            "ends); each FRF is measured on its axis's lines and the others come from a cubic "
            "spline of 1/H between them (open circles).")


def write_axes_report(result, subject: dict[str, Any], path: Path,
                      exact: dict[str, np.ndarray] | None = None) -> Path:
    """Write the HTML report of a run in several axes: one Bode plot per axis (a noise floor
    where the axis's FRF tells nothing from zero), each against the model's exact FRF when
    ``exact`` (axis → H on the FRF's lines) is given."""
    figures, rows = [], []
    test = result.test.upper()
    for name, frf in result.frfs.items():
        axis = name.rsplit("_", 1)[1]
        truth = None if exact is None else exact.get(axis)
        curves, shown = _axis_curves(axis, frf, truth)
        unit = f"{frf.output[0].unit}/({frf.input.unit})"
        title = f"H_{test} along {axis} — {frf.output[0].name} / {frf.input.name}"
        figures.append((title, bode_png(title, frf.freq_hz, curves, unit)))
        error = "–"
        if truth is not None and shown == "FRF":
            ratio = frf.hv / truth
            error = (f"{np.median(np.abs(20 * np.log10(np.abs(ratio)))):.3f} dB, "
                     f"{np.median(np.abs(np.degrees(np.angle(ratio)))):.2f}°")
        rows.append(f"<tr><td>{html.escape(axis)}</td><td>{html.escape(frf.input.name)}</td>"
                    f"<td>{frf.n_averages}</td><td>{resolved_share(frf):.0%}</td>"
                    f"<td>{shown}</td><td>{int(np.sum(getattr(frf, 'interpolated', 0)))} of "
                    f"{frf.freq_hz.size}</td><td>{error}</td></tr>")
    subj = ", ".join(f"{html.escape(str(k))}={html.escape(str(v))}" for k, v in subject.items())
    axes = ", ".join(result.axes)
    imgs = "".join(f'<h2>{html.escape(t)}</h2><img alt="{html.escape(t)}" '
                   f'src="data:image/png;base64,{png}">' for t, png in figures)
    crests = ", ".join(f"{ch} {c:.2f}" for ch, c in result.crest_factors.items() if c is not None)
    return write_report_page(path, title=f"{test} in several axes", heading=(
        f"{test} along {axes} in one run"), body=f"""
<p>Subject: {subj}. Run {html.escape(result.run_id)}: {result.state}
{html.escape(result.reason)}; stopped on {html.escape(result.stop_reason or "–")}; crest
factors {html.escape(crests or "–")}.</p>
<p class="note">{_design_note(result)} An axis whose 95 % circle leaves out zero on fewer than
{RESOLVED_SHARE_MIN:.0%} of its lines is shown as a noise floor, not as an FRF. The
simulated pilot's torso moves only vertically (science.md §9): a cross-axis FRF measured on a
real pilot is a finding about the pilot, not the model.</p>
<table><tr><th>axis</th><th>input</th><th>averages</th><th>lines resolved</th><th>shown as</th>
<th>interpolated</th><th>median error against the model's nominal pilot</th></tr>{"".join(rows)}</table>
{imgs}""")
