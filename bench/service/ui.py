"""The control-room page, served by ``bench serve`` at ``/``: server-rendered HTML (Jinja2),
live parts over server-sent events with htmx's SSE extension, Bode plots with uPlot.

Sign-in takes a token once and keeps it in an HttpOnly, SameSite=Strict session cookie (never
in a URL); every fragment and action goes through the API's own role checks, so a viewer's
actions are refused (403) whatever the page shows. ``/ui/stream`` starts every connection with
a full snapshot (rig, run, runs, current FRF), then sends the rig state at 2 Hz, the run panel
on each run event, and the running FRF as the manager publishes it (≤ 2 per second).
"""

from __future__ import annotations

import asyncio
import json
import queue
from importlib import resources
from typing import Any

from fastapi import FastAPI, Form, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse, StreamingResponse
from fastapi.staticfiles import StaticFiles
from jinja2 import Environment, PackageLoader, select_autoescape
from pydantic import BaseModel, ValidationError

from bench.service.actions import Actions
from bench.service.auth import ROLES, Principal, TokenStore
from bench.service.catalog import Catalog
from bench.service.manager import DROP, RunManager
from bench.service.schemas import RunIn, SubjectIn
from drivers.can_layer import NODE_FAILED
from protocols.definition import ALL_TESTS, load_definition

__all__ = ["mount_ui"]

_RIG_PERIOD_S = 0.5
_RUN_PERIOD_S = 0.25
_env = Environment(loader=PackageLoader("bench.service", "templates"),
                   autoescape=select_autoescape(["html"]))


def _faults(rig: dict[str, Any]) -> list[str]:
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


def _sse(event: str, data: str) -> str:
    lines = "".join(f"data: {line}\n" for line in data.splitlines() or [""])
    return f"event: {event}\n{lines}\n"


def mount_ui(app: FastAPI, mgr: RunManager, catalog: Catalog, tokens: TokenStore,
             actions: Actions, *, viewer: Any, operator: Any) -> None:
    from bench.service.api import SESSION_COOKIE

    static = resources.files("bench.service") / "static"
    app.mount("/static", StaticFiles(directory=str(static)), name="static")

    def who_or_none(request: Request) -> Principal | None:
        token = request.cookies.get(SESSION_COOKIE)
        return tokens.authenticate(token) if token else None

    def render(name: str, **ctx: Any) -> str:
        return _env.get_template(name).render(**ctx)

    def rig_html() -> str:
        rig = mgr.rig_status()
        return render("_rig.html", rig=rig, faults=_faults(rig))

    def run_ctx() -> dict[str, Any]:
        live, cur = mgr.live, None
        if live.run_id is not None:
            row = catalog.run(live.run_id)
            cur = row.to_dict() if row is not None else None
        pending = mgr.pending_step()
        return {"run": cur, "pending": pending, "busy": mgr.busy}

    def run_html(who: Principal) -> str:
        return render("_run.html", **run_ctx(), can_act=_can_act(who))

    def runs_html(who: Principal) -> str:
        subjects = {s.id: s.code for s in catalog.subjects()}
        runs = [r.to_dict() for r in reversed(catalog.runs()[-50:])]
        return render("_runs.html", runs=runs, subjects=subjects)

    def subjects_html(who: Principal) -> str:
        subjects = [s.to_dict() for s in catalog.subjects()]
        done = {s["id"]: mgr.decomposition_ready(s["id"]) for s in subjects}
        return render("_subjects.html", subjects=subjects, can_act=_can_act(who), done=done)

    @app.get("/", include_in_schema=False, response_class=HTMLResponse)
    def page(request: Request) -> HTMLResponse:
        who = who_or_none(request)
        if who is None:
            return HTMLResponse(render("signin.html", error=request.query_params.get("e")))
        subjects = [s.to_dict() for s in catalog.subjects()]
        return HTMLResponse(render(
            "index.html", who=who, can_act=_can_act(who), tests=ALL_TESTS,
            subjects=subjects, rig=rig_html(), run=run_html(who), runs=runs_html(who),
            subject_panel=subjects_html(who), simulated=mgr.session.sim is not None))

    @app.post("/ui/signin", include_in_schema=False)
    def signin(token: str = Form(..., max_length=200)) -> RedirectResponse:
        if tokens.authenticate(token.strip()) is None:
            return RedirectResponse("/?e=unknown+token", status_code=303)
        resp = RedirectResponse("/", status_code=303)
        resp.set_cookie(SESSION_COOKIE, token.strip(), httponly=True, samesite="strict",
                        path="/")
        return resp

    @app.post("/ui/signout", include_in_schema=False)
    def signout() -> RedirectResponse:
        resp = RedirectResponse("/", status_code=303)
        resp.delete_cookie(SESSION_COOKIE, path="/")
        return resp

    @app.get("/ui/checklist/{test}", include_in_schema=False, response_class=HTMLResponse)
    def checklist(test: str, who: Principal = viewer) -> HTMLResponse:
        if test not in ALL_TESTS:
            raise HTTPException(404, f"no test {test!r}")
        return HTMLResponse(render("_checklist.html", d=load_definition(test)))

    @app.post("/ui/subjects", include_in_schema=False, response_class=HTMLResponse)
    def ui_add_subject(code: str = Form(...), sex: str = Form(...),
                       age_years: float = Form(...), mass_kg: float = Form(...),
                       height_m: float = Form(...), who: Principal = operator) -> HTMLResponse:
        body = _form(SubjectIn, {"code": code, "sex": sex, "age_years": age_years,
                                 "mass_kg": mass_kg, "height_m": height_m})
        actions.add_subject(body, who)
        return HTMLResponse(subjects_html(who))

    @app.get("/ui/subject-options", include_in_schema=False, response_class=HTMLResponse)
    def subject_options(who: Principal = viewer) -> HTMLResponse:
        return HTMLResponse("".join(
            f'<option value="{s.id}">{_env.filters["e"](s.code)}</option>'
            for s in catalog.subjects()))

    @app.post("/ui/runs", include_in_schema=False, response_class=HTMLResponse)
    def ui_start_run(test: str = Form(...), subject_id: int = Form(...),
                     averages: int = Form(...), record_s: float = Form(...),
                     signal: str = Form("random"), precision_db: str = Form(""),
                     who: Principal = operator) -> HTMLResponse:
        fields = {"test": test, "subject_id": subject_id, "averages": averages,
                  "record_s": record_s}
        if signal == "random-odd":
            fields["lines"] = "random-odd"
        elif signal:
            fields["signal"] = signal
        if precision_db.strip():  # blank: every average; else validated like the API's
            fields["precision_db"] = precision_db
        actions.start_run(_form(RunIn, fields), who)
        return HTMLResponse(run_html(who))

    @app.post("/ui/abort", include_in_schema=False, response_class=HTMLResponse)
    def ui_abort(who: Principal = operator) -> HTMLResponse:
        run_id = mgr.current_run()
        if run_id is None:
            raise HTTPException(409, "no run is in progress")
        actions.abort(run_id, who)
        return HTMLResponse(run_html(who))

    @app.post("/ui/runs/{run_id}/confirm", include_in_schema=False,
              response_class=HTMLResponse)
    def ui_confirm(run_id: int, who: Principal = operator) -> HTMLResponse:
        actions.confirm(run_id, who)
        return HTMLResponse(run_html(who))

    @app.post("/ui/estop", include_in_schema=False, response_class=HTMLResponse)
    def ui_estop(who: Principal = viewer) -> HTMLResponse:
        actions.estop(who)
        return HTMLResponse(run_html(who))

    @app.get("/ui/subjects/{subject_id}/decomposition", include_in_schema=False)
    def ui_decomposition(subject_id: int, who: Principal = viewer) -> dict[str, Any]:
        doc = mgr.decomposition_document(subject_id)
        if doc is None:
            raise HTTPException(409, "the subject does not have all four tests done")
        return {**doc, "exact": mgr.exact_decomposition(doc["freq_hz"])}

    @app.get("/ui/stream", include_in_schema=False)
    async def stream(request: Request, who: Principal = viewer) -> StreamingResponse:
        q = mgr.hub.subscribe()

        async def events():
            loop = asyncio.get_running_loop()
            try:
                # a full snapshot first: nothing on screen stays stale after a reconnect
                yield "retry: 1000\n\n"
                yield _sse("rig", rig_html())
                yield _sse("run", run_html(who))
                yield _sse("runs", runs_html(who))
                live = mgr.live
                yield _sse("estimate", json.dumps(live.estimate or {}))
                for control in list(live.controls.values()) or [{}]:
                    yield _sse("control", json.dumps(control))
                last_rig = last_run = loop.time()
                while True:
                    if loop.time() - last_rig >= _RIG_PERIOD_S:
                        last_rig = loop.time()
                        yield _sse("rig", rig_html())
                    try:
                        batch = [await asyncio.to_thread(q.get, True, 0.2)]
                    except queue.Empty:
                        continue
                    while True:  # everything waiting, in one hop: a fast run outpaces one a hop
                        try:
                            batch.append(q.get_nowait())
                        except queue.Empty:
                            break
                    if any(e is DROP or e.get("type") == "drop" for e in batch):
                        return
                    # the newest estimate and the newest control frame of each part are drawn
                    # over the older ones: only they are sent
                    newest: dict[tuple[str, int], dict] = {}
                    changed = progressed = False
                    for e in batch:
                        kind = e.get("type")
                        if kind in ("estimate", "control"):
                            newest[(kind, e.get("part", 0))] = e
                        changed |= kind in ("run", "state")
                        progressed |= kind == "progress"
                    for (kind, _), e in newest.items():
                        yield _sse(kind, json.dumps(e))
                    if changed or (progressed and loop.time() - last_run >= _RUN_PERIOD_S):
                        last_run = loop.time()  # averages: a few redraws a second suffice
                        yield _sse("run", run_html(who))
                        if changed:  # with the rig as the run leaves it (actuators off)
                            yield _sse("runs", runs_html(who))
                            last_rig = loop.time()
                            yield _sse("rig", rig_html())
            finally:
                mgr.hub.unsubscribe(q)

        return StreamingResponse(events(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store"})


def _form(model: type[BaseModel], data: dict[str, Any]) -> Any:
    """A form validated by the API's own body model; 422 names the fields."""
    try:
        return model.model_validate(data, strict=False)
    except ValidationError as exc:
        raise HTTPException(422, [{"loc": ["form", *map(str, e["loc"])], "msg": e["msg"]}
                                  for e in exc.errors(include_url=False)]) from exc


def _can_act(who: Principal) -> bool:
    return ROLES.get(who.role, -1) >= ROLES["operator"]
