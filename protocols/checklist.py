"""Printable operator checklists of the test definitions (Markdown and HTML)."""

from __future__ import annotations

import html
from pathlib import Path

from protocols.actuators import actuator_class
from protocols.definition import ALL_TESTS, TASK_INSTRUCTIONS, load_definition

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
    lines += [f"- [ ] {text}" for text in d.checklist_texts]
    if d.needs_task:
        lines += ["", "Instructions, by the run's task:", ""]
        lines += [f"- {task}: {text}" for task, text in TASK_INSTRUCTIONS.items()]
    lines += ["", "## Checked by the service on the SAFETY frame", ""]
    lines += [f"- {name}: {'yes' if want else 'no'}" for name, want in checks]
    a = d.acquisition
    lines += ["", "## Run", ""]
    for e, ctl, frf, name in d.parts:
        unit = actuator_class(e.kind).level_text
        signal = ("band-limited random" if e.signal == "random"
                  else f"periodic multisine ({e.lines} lines)")
        lines += [f"- Excitation ({e.kind}): {signal}, {e.band_hz[0]}–{e.band_hz[1]} Hz, "
                  f"{e.level_rms} {unit}, ramp from {e.start_db} dB",
                  f"- Control: {ctl.channel}, ±{ctl.tolerance_db} dB to start, "
                  f"abort outside ±{ctl.abort_db} dB per line",
                  f"- FRF {name}: {frf.input} → {frf.output}"]
    if d.second is not None and d.second.design == "interleaved":
        lines.append("- Lines: the two actuators on alternate lines of the set, both playing "
                     "all the time (no switch)")
        acquisition = f"{a.averages} periods of {a.record_s} s (whole periods, no window)"
    elif d.second is not None:
        lines.append(f"- Experiments: blocks of {d.second.block_periods} periods, the seat's "
                     f"multisine negated in every second one, {d.second.settle_periods} "
                     "settling after each switch")
        acquisition = f"{a.averages} pairs of experiments, periods of {a.record_s} s"
    elif d.excitation.signal == "multisine":
        acquisition = f"{a.averages} periods of {a.record_s} s (whole periods, no window)"
    else:
        acquisition = (f"{a.averages} averages of {a.record_s} s, overlap {a.overlap}, "
                       f"{a.window} window")
    if a.precision_db is not None:
        acquisition += f", or fewer once every line is within ±{a.precision_db:g} dB (95 %)"
    lines += [f"- Acquisition: {acquisition}",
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
    for test in ALL_TESTS:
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
