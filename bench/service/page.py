"""The control-room page's fragments, rendered on the server (Jinja2) from the manager's and
the catalog's state: the rig, the run, the list of runs, the subjects; and the server-sent
event framing the page's live stream uses."""

from __future__ import annotations

from typing import Any

from jinja2 import Environment, PackageLoader, select_autoescape

from bench.service.auth import Principal, may
from bench.catalog import Catalog
from bench.service.manager import RunManager
from drivers.can_layer import NODE_FAILED

__all__ = ["PageViews", "can_act", "faults", "sse"]

env = Environment(loader=PackageLoader("bench.service", "templates"),
                  autoescape=select_autoescape(["html"]))


def can_act(who: Principal) -> bool:
    """Whether the page offers ``who`` the operator's actions (the server checks anyway)."""
    return may(who.role, "operator")


def faults(rig: dict[str, Any]) -> list[str]:
    """Every fault the rig reports, named, for the red banner."""
    out = []
    s = rig.get("safety")
    if s is None:
        out.append("no SAFETY frame")
    elif s["estop"]:
        out.append("e-stop pressed")
    for name, n in rig["nodes"].items():
        if n["state"] in NODE_FAILED:
            out.append(f"{name.replace('_', ' ')} {n['state']}"
                       + (f" ({n['error']})" if n["error"] not in ("none", "") else ""))
    if rig["shaker"]["state"] == "fault":
        out.append("shaker module fault: " + (", ".join(rig["shaker"]["interlocks"])
                                              or "amplifier"))
    if rig["platform"]["state"] == "fault":
        out.append("platform fault")
    return out


def sse(event: str, data: str) -> str:
    """One server-sent event named ``event`` carrying ``data`` (one ``data:`` line a line)."""
    lines = "".join(f"data: {line}\n" for line in data.splitlines() or [""])
    return f"event: {event}\n{lines}\n"


def render(name: str, **ctx: Any) -> str:
    return env.get_template(name).render(**ctx)


class PageViews:
    """The page's fragments for one service."""

    def __init__(self, mgr: RunManager, catalog: Catalog) -> None:
        self.mgr, self.catalog = mgr, catalog

    def rig(self) -> str:
        rig = self.mgr.rig_status()
        return render("_rig.html", rig=rig, faults=faults(rig))

    def run(self, who: Principal) -> str:
        live, cur = self.mgr.live, None
        if live.run_id is not None:
            row = self.catalog.run(live.run_id)
            cur = row.to_dict() if row is not None else None
        return render("_run.html", run=cur, pending=self.mgr.pending_step(),
                      busy=self.mgr.busy, can_act=can_act(who))

    def runs(self) -> str:
        subjects = {s.id: s.code for s in self.catalog.subjects()}
        runs = [r.to_dict() for r in reversed(self.catalog.runs()[-50:])]
        return render("_runs.html", runs=runs, subjects=subjects)

    def predictions(self, store) -> str:
        return render("_predictions.html", predictions=list(reversed(store.all()))[:50])

    def subjects(self, who: Principal) -> str:
        subjects = [s.to_dict() for s in self.catalog.subjects()]
        done = {s["id"]: self.mgr.decomposition_ready(s["id"]) for s in subjects}
        exposure = {s["id"]: self.mgr.exposure_today(s["id"]) for s in subjects}
        return render("_subjects.html", subjects=subjects, can_act=can_act(who), done=done,
                      exposure=exposure, limit=self.mgr.config.exposure_limit_a8_m_s2)
