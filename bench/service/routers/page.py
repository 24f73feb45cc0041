"""The control-room page, served at ``/``: server-rendered HTML, live parts over server-sent
events with htmx's SSE extension, Bode plots with uPlot.

Sign-in takes a token once and keeps it in an HttpOnly, SameSite=Strict session cookie (never
in a URL); every fragment and action goes through the API's own role checks and actions, so a
viewer's actions are refused (403) whatever the page shows. ``/ui/stream`` starts every
connection with a full snapshot (rig, run, runs, current FRF), then sends the rig state at
2 Hz, the run panel on each run event, and the running FRF as the manager publishes it (≤ 2
per second). None of these routes is part of the API's OpenAPI document.
"""

from __future__ import annotations

import asyncio
import queue
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Form, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse, StreamingResponse
from pydantic import BaseModel, ValidationError

from analysis import strict_json
from analysis.pilot_model import PilotTask
from bench.service.auth import SESSION_COOKIE, Principal, may
from bench.service.deps import ActionsDep, CatalogDep, ManagerDep, Operator, TokensDep, Viewer
from bench.service.manager import DROP
from bench.service.page import PageViews, can_act, env, render, sse
from bench.service.responses import StrictJSONResponse
from bench.service.schemas import RunIn, SubjectIn
from protocols.definition import ALL_TESTS, TASK_INSTRUCTIONS, load_definition

__all__ = ["router"]

router = APIRouter(include_in_schema=False, default_response_class=HTMLResponse)

_RIG_PERIOD_S = 0.5
_RUN_PERIOD_S = 0.25


def _views(mgr: ManagerDep, catalog: CatalogDep) -> PageViews:
    return PageViews(mgr, catalog)


Views = Annotated[PageViews, Depends(_views)]


def _form(model: type[BaseModel], data: dict[str, Any]) -> Any:
    """A form validated by the API's own body model; 422 names the fields."""
    try:
        return model.model_validate(data, strict=False)
    except ValidationError as exc:
        raise HTTPException(422, [{"loc": ["form", *map(str, e["loc"])], "msg": e["msg"]}
                                  for e in exc.errors(include_url=False)]) from exc


@router.get("/", response_model=None)
def page(request: Request, tokens: TokensDep, views: Views) -> HTMLResponse | RedirectResponse:
    token = request.cookies.get(SESSION_COOKIE)
    who = tokens.authenticate(token) if token else None
    if who is None:
        return HTMLResponse(render("signin.html", error=request.query_params.get("e")))
    if not may(who.role, "viewer"):  # a display token shows the pilot's page only
        return RedirectResponse("/pilot", status_code=303)
    subjects = [s.to_dict() for s in views.catalog.subjects()]
    return HTMLResponse(render(
        "index.html", who=who, can_act=can_act(who), busy=views.mgr.busy, tests=ALL_TESTS,
        tasks=[str(t) for t in PilotTask], studies=list(request.app.state.actions.studies),
        subjects=subjects, rig=views.rig(), run=views.run(who), runs=views.runs(),
        predictions=views.predictions(request.app.state.predictions),
        subject_panel=views.subjects(who), simulated=views.mgr.session.sim is not None))


#: where a sign-in may go back to: the control room or the pilot's page
_SIGNIN_PAGES = ("/", "/pilot")


@router.post("/ui/signin")
def signin(tokens: TokensDep, token: str = Form(..., max_length=200),
           next: str = Form("/", max_length=20)) -> RedirectResponse:
    page = next if next in _SIGNIN_PAGES else "/"
    if tokens.authenticate(token.strip()) is None:
        return RedirectResponse(f"{page}?e=unknown+token", status_code=303)
    resp = RedirectResponse(page, status_code=303)
    resp.set_cookie(SESSION_COOKIE, token.strip(), httponly=True, samesite="strict", path="/")
    return resp


@router.post("/ui/signout")
def signout() -> RedirectResponse:
    resp = RedirectResponse("/", status_code=303)
    resp.delete_cookie(SESSION_COOKIE, path="/")
    return resp


@router.get("/ui/checklist/{test}")
def checklist(test: str, who: Viewer) -> HTMLResponse:
    if test not in ALL_TESTS:
        raise HTTPException(404, f"no test {test!r}")
    return HTMLResponse(render("_checklist.html", d=load_definition(test),
                               instructions={str(t): x for t, x in TASK_INSTRUCTIONS.items()}))


@router.post("/ui/subjects")
def ui_add_subject(who: Operator, actions: ActionsDep, views: Views,
                   code: str = Form(...), sex: str = Form(...), age_years: float = Form(...),
                   mass_kg: float = Form(...), height_m: float = Form(...)) -> HTMLResponse:
    body = _form(SubjectIn, {"code": code, "sex": sex, "age_years": age_years,
                             "mass_kg": mass_kg, "height_m": height_m})
    actions.add_subject(body, who)
    return HTMLResponse(views.subjects(who))


@router.get("/ui/predictions")
def ui_predictions(request: Request, who: Viewer, views: Views) -> HTMLResponse:
    return HTMLResponse(views.predictions(request.app.state.predictions))


@router.get("/ui/subject-options")
def subject_options(who: Viewer, catalog: CatalogDep) -> HTMLResponse:
    return HTMLResponse("".join(f'<option value="{s.id}">{env.filters["e"](s.code)}</option>'
                                for s in catalog.subjects()))


@router.post("/ui/runs")
def ui_start_run(who: Operator, actions: ActionsDep, views: Views,
                 test: str = Form(...), subject_id: int = Form(...),
                 averages: int = Form(...), record_s: float = Form(...),
                 signal: str = Form("random"), precision_db: str = Form(""),
                 task: str = Form(""), study: str = Form(""), session: str = Form(""),
                 axes: str = Form("")) -> HTMLResponse:
    fields: dict = {"test": test, "subject_id": subject_id, "averages": averages,
                    "record_s": record_s}
    if task and load_definition(test).needs_task:  # a hands-off test has none
        fields["task"] = task
    if study:
        fields |= {"study": study, "session": int(session) if session.strip() else 1}
    if signal == "random-odd":
        fields["lines"] = "random-odd"
    elif signal:
        fields["signal"] = signal
    if precision_db.strip():  # blank: every average; else validated like the API's
        fields["precision_db"] = precision_db
    named = [a.strip() for a in axes.split(",") if a.strip()]
    if len(named) == 1:  # one axis is the axis option, several the axes option
        fields["axis"] = named[0]
    elif named:
        fields["axes"] = named
    actions.start_run(_form(RunIn, fields), who)
    return HTMLResponse(views.run(who))


@router.post("/ui/abort")
def ui_abort(who: Operator, actions: ActionsDep, views: Views) -> HTMLResponse:
    run_id = views.mgr.current_run()
    if run_id is None:
        raise HTTPException(409, "no run is in progress")
    actions.abort(run_id, who)
    return HTMLResponse(views.run(who))


@router.post("/ui/runs/{run_id}/confirm")
def ui_confirm(run_id: int, who: Operator, actions: ActionsDep, views: Views) -> HTMLResponse:
    actions.confirm(run_id, who)
    return HTMLResponse(views.run(who))


@router.post("/ui/estop")
def ui_estop(who: Viewer, actions: ActionsDep, views: Views) -> HTMLResponse:
    actions.estop(who)
    return HTMLResponse(views.run(who))


@router.get("/ui/subjects/{subject_id}/decomposition")
def ui_decomposition(subject_id: int, who: Viewer, mgr: ManagerDep) -> StrictJSONResponse:
    doc = mgr.decomposition_document(subject_id)
    if doc is None:
        raise HTTPException(409, "the subject does not have all four tests done")
    return StrictJSONResponse({**doc, "exact": mgr.exact_decomposition(doc["freq_hz"])})


def _snapshot(views: PageViews, who: Principal) -> list[str]:
    """Everything on screen, so that nothing stays stale after a (re)connection."""
    live = views.mgr.live
    return ["retry: 1000\n\n", sse("rig", views.rig()), sse("run", views.run(who)),
            sse("runs", views.runs()), sse("estimate", strict_json.dumps(live.estimate or {})),
            *(sse("control", strict_json.dumps(c)) for c in list(live.controls.values()) or [{}])]


async def _next_batch(q: queue.Queue) -> list[Any]:
    """The next event, and everything waiting behind it (a fast run outpaces one a hop);
    empty after 0.2 s without one."""
    try:
        batch = [await asyncio.to_thread(q.get, True, 0.2)]
    except queue.Empty:
        return []
    while True:
        try:
            batch.append(q.get_nowait())
        except queue.Empty:
            return batch


def _newest(batch: list[dict]) -> tuple[list[dict], bool, bool]:
    """The newest estimate and the newest control frame of each part (they are drawn over the
    older ones: only they are sent); whether the run changed state, and whether it progressed."""
    newest: dict[tuple[str, int], dict] = {}
    changed = progressed = False
    for e in batch:
        kind = e.get("type")
        if kind in ("estimate", "control"):
            newest[(kind, e.get("part", 0))] = e
        changed |= kind in ("run", "state", "display")  # a lost pilot display: said at once
        progressed |= kind == "progress"
    return list(newest.values()), changed, progressed


async def _live(views: PageViews, who: Principal, q: queue.Queue) -> AsyncIterator[str]:
    loop = asyncio.get_running_loop()
    try:
        for event in _snapshot(views, who):
            yield event
        last_rig = last_run = loop.time()
        while True:
            if loop.time() - last_rig >= _RIG_PERIOD_S:
                last_rig = loop.time()
                yield sse("rig", views.rig())
            batch = await _next_batch(q)
            if any(e is DROP or e.get("type") == "drop" for e in batch):
                return  # this client fell behind: it reconnects and gets a snapshot
            newest, changed, progressed = _newest(batch)
            for e in newest:
                yield sse(e["type"], strict_json.dumps(e))
            if changed or (progressed and loop.time() - last_run >= _RUN_PERIOD_S):
                last_run = loop.time()  # averages: a few redraws a second suffice
                yield sse("run", views.run(who))
                if changed:  # with the rig as the run leaves it (actuators off)
                    last_rig = loop.time()
                    yield sse("runs", views.runs())
                    # today's exposure; not in the snapshot, which could arrive after a
                    # subject added on the page and hide it
                    yield sse("subjects", views.subjects(who))
                    yield sse("rig", views.rig())
    finally:
        views.mgr.hub.unsubscribe(q)


@router.get("/ui/stream", response_class=StreamingResponse)
async def stream(who: Viewer, views: Views) -> StreamingResponse:
    q = views.mgr.hub.subscribe()
    return StreamingResponse(_live(views, who, q), media_type="text/event-stream",
                             headers={"Cache-Control": "no-store"})
