"""Printable operator checklists of the test definitions (Markdown and HTML)."""

from __future__ import annotations

import html
from pathlib import Path

from protocols.definition import TEST_NAMES, load_definition

__all__ = ["checklist_markdown", "render_all"]


def checklist_markdown(test: str) -> str:
    d = load_definition(test)
    p = d.preconditions
    checks = [("E-stop released", p.estop_released)]
    for name, value in (("Lever lock pin engaged", p.lever_locked),
                        ("Shaker stinger attached", p.shaker_attached),
                        ("Hand on the grip", p.grip_contact)):
        if value is not None:
            checks.append((name, value))
    lines = [f"# {d.test.title}", "", "## Operator steps", ""]
    lines += [f"- [ ] {s.text}" for s in d.steps]
    lines += ["", "## Checked by the service on the SAFETY frame", ""]
    lines += [f"- {name}: {'yes' if want else 'no'}" for name, want in checks]
    e, a = d.excitation, d.acquisition
    unit = "N rms stinger force" if e.kind == "shaker" else "m/s² rms seat acceleration"
    lines += ["", "## Run", "",
              f"- Excitation: band-limited random, {e.band_hz[0]}–{e.band_hz[1]} Hz, "
              f"{e.level_rms} {unit}, ramp from {e.start_db} dB",
              f"- Control: {d.control.channel}, ±{d.control.tolerance_db} dB to start, "
              f"abort outside ±{d.control.abort_db} dB per line",
              f"- Acquisition: {a.averages} averages of {a.record_s} s, overlap {a.overlap}, "
              f"{a.window} window",
              f"- FRF: {d.frf.input} → {d.frf.output}",
              f"- Limits: lever ±{d.limits.lever_angle_deg}°"
              + (f", stinger ±{d.limits.stinger_force_n} N" if d.limits.stinger_force_n else "")
              + (f", seat ±{d.limits.seat_accel_m_s2} m/s²" if d.limits.seat_accel_m_s2
                 else ""),
              ""]
    return "\n".join(lines)


def render_all(out_dir: str | Path) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for test in TEST_NAMES:
        md = checklist_markdown(test)
        (out / f"{test}.md").write_text(md, encoding="utf-8")
        body = []
        for line in md.splitlines():
            if line.startswith("# "):
                body.append(f"<h1>{html.escape(line[2:])}</h1>")
            elif line.startswith("## "):
                body.append(f"<h2>{html.escape(line[3:])}</h2>")
            elif line.startswith("- [ ] "):
                body.append(f"<p>&#9744; {html.escape(line[6:])}</p>")
            elif line.startswith("- "):
                body.append(f"<p>• {html.escape(line[2:])}</p>")
        (out / f"{test}.html").write_text(
            "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{test.upper()} checklist</title></head><body>{''.join(body)}</body></html>",
            encoding="utf-8")
        paths += [out / f"{test}.md", out / f"{test}.html"]
    return paths
