"""``bench sweep report DIR``: error against pilot time per design, the Pareto front, and the
design that meets a target at the least pilot time.

A design is one combination of the options (and test); its pilot time is the mean over its
virtual pilots, its error the 95th percentile over them of each row's largest p90 error over
the whole band among the FRFs it measured (H_BDFT, and H_ADM for a campaign, …): "every FRF
within ±X dB for 95 % of the pilots".
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import numpy as np

from bench.report_page import write_report_page
from bench.sweep.design import OPTIONS

__all__ = ["designs", "pareto", "write_report"]

_WHOLE_BAND_P90 = "_0.5-7.5_p90_db"


def designs(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per design: its options, N pilots, mean pilot time and 95 % error."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple((k, r.get(k)) for k in (*OPTIONS, "test", "realism")),
                          []).append(r)
    out = []
    for key, members in groups.items():
        errs = [max(v for c, v in r.items() if c.endswith(_WHOLE_BAND_P90) and v is not None)
                for r in members]
        out.append({"design": {k: v for k, v in key if v is not None},
                    "n": len(members), "pilot_s": float(np.mean([r["pilot_s"] for r in members])),
                    "error_db": float(np.percentile(errs, 95)) if errs else float("nan")})
    return sorted(out, key=lambda d: d["pilot_s"])


def pareto(ds: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The designs no other beats on both pilot time and error."""
    front, best = [], np.inf
    for d in sorted(ds, key=lambda d: (d["pilot_s"], d["error_db"])):
        if d["error_db"] < best:
            front.append(d)
            best = d["error_db"]
    return front


def _label(d: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in d["design"].items())


def write_report(folder: Path, target_db: float) -> tuple[Path, str]:
    """``DIR/report.html`` from ``DIR/results.parquet``; returns it and the verdict."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pyarrow.parquet as pq

    from bench.report import png_base64

    path = folder / "results.parquet"
    if not path.exists():
        raise ValueError(f"{path}: no such file (run the sweep first)")
    ds = designs(pq.read_table(path).to_pylist())
    front = pareto(ds)
    meeting = [d for d in ds if d["error_db"] <= target_db]
    verdict = (f"least pilot time within ±{target_db:g} dB for 95 % of pilots: "
               f"{_label(meeting[0])} ({meeting[0]['pilot_s']:.0f} s, "
               f"{meeting[0]['error_db']:.2f} dB, N = {meeting[0]['n']})" if meeting else
               f"no design stays within ±{target_db:g} dB for 95 % of pilots "
               f"(best {min(d['error_db'] for d in ds):.2f} dB)")
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.scatter([d["pilot_s"] for d in ds], [d["error_db"] for d in ds], label="design")
    ax.plot([d["pilot_s"] for d in front], [d["error_db"] for d in front], "r-o",
            label="Pareto front")
    ax.axhline(target_db, color="k", ls="--", lw=1, label=f"target ±{target_db:g} dB")
    for d in ds:
        ax.annotate(_label(d), (d["pilot_s"], d["error_db"]), fontsize=6)
    ax.set_xlabel("pilot time per campaign or test (s)")
    ax.set_ylabel("95 % of pilots: p90 |error| (dB)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    png = png_base64(fig)
    rows = "".join(f"<tr><td>{html.escape(_label(d))}</td><td>{d['n']}</td>"
                   f"<td>{d['pilot_s']:.0f}</td><td>{d['error_db']:.3f}</td>"
                   f"<td>{'yes' if d in front else ''}</td></tr>" for d in ds)
    out = folder / "report.html"
    write_report_page(out, title="Sweep report", heading="Sweep: error against pilot time",
                      body=f"""<p>{html.escape(verdict)}.</p>
<img alt="error against pilot time" src="data:image/png;base64,{png}">
<table><tr><th>design</th><th>N pilots</th><th>pilot time (s)</th><th>95 % error (dB)</th>
<th>Pareto</th></tr>{rows}</table>""")
    return out, verdict
