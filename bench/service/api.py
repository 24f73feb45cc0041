"""The REST API for the lab control room (FastAPI; OpenAPI at ``/openapi.json``).

Roles: viewers read, operators create subjects, run, confirm and abort; ``POST /estop`` needs
only a valid token and never waits behind anything. Every route declares in the OpenAPI
document what it really returns: its response model, each error status (all with the one
:class:`~bench.service.schemas.ErrorOut` layout) and the media type of streams and files.
Request bodies above :data:`MAX_BODY_BYTES` are refused with 413 before they are parsed.
Every action that changes something is recorded with the token's public id and role.
"""

from __future__ import annotations

import asyncio
import json
import queue
import tempfile
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, FastAPI, HTTPException, Query, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import (
    FileResponse,
    HTMLResponse,
    JSONResponse,
    Response,
    StreamingResponse,
)
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from bench.service.actions import Actions
from bench.service.auth import ROLES, Principal, TokenStore
from bench.service.catalog import Catalog, RunRowState
from bench.service.config import ServiceConfig
from bench.service.manager import DROP, RunManager, frf_document
from bench.service.schemas import (
    SSE_EVENT_SCHEMA,
    Aborting,
    Confirmed,
    Created,
    Decomposition,
    ErrorItem,
    ErrorOut,
    EstopOut,
    FrfName,
    FrfOut,
    Health,
    Id,
    RigStatus,
    RunIn,
    RunOut,
    SubjectIn,
    SubjectOut,
    error_responses,
)
from protocols.version import SOFTWARE_VERSION

__all__ = ["MAX_BODY_BYTES", "SESSION_COOKIE", "create_app"]

#: The control-room page's sign-in cookie (HttpOnly, SameSite=Strict, for the browser session).
SESSION_COOKIE = "bdft_token"

#: Largest request body accepted (the largest real one, a subject with notes, is ≈ 2 KB).
MAX_BODY_BYTES = 64 * 1024

_AUTH = error_responses(401)
_OPERATOR = error_responses(401, 403)
_BODY = error_responses(400, 413, 422)


class _BodyLimit:
    """ASGI middleware: 413 for a body above the limit, by Content-Length or as it streams."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.limit):
            await _too_large(self.limit)(scope, receive, send)
            return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > self.limit:
                raise _BodyTooLarge
            return message

        try:
            await self.app(scope, limited, send)
        except _BodyTooLarge:
            await _too_large(self.limit)(scope, receive, send)


class _Unbound(Response):
    """Response class of routes that document their own 200 media type (files, streams,
    HTML): with no media type of its own, FastAPI documents their errors as JSON."""

    media_type = None


def _link(operation_id: str, **parameters: str) -> dict[str, Any]:
    return {"operationId": operation_id, "parameters": parameters}


_SUBJECT_LINKS = {
    "GetSubject": _link("get_subject", subject_id="$response.body#/id"),
    "GetDecomposition": _link("decomposition", subject_id="$response.body#/id"),
    "GetReport": _link("report", subject_id="$response.body#/id"),
    "StartRun": {"operationId": "start_run",
                 "requestBody": {"test": "cd", "subject_id": "$response.body#/id",
                                 "averages": 2, "record_s": 2.0}},
}
_RUN_LINKS = {name: _link(op, run_id="$response.body#/id") for name, op in (
    ("GetRun", "get_run"), ("GetFrf", "run_frf"), ("GetRecording", "recording"),
    ("GetUff", "run_frf_uff"),
    ("Confirm", "confirm"), ("Abort", "abort"))}


class _BodyTooLarge(Exception):
    pass


def _too_large(limit: int) -> JSONResponse:
    return JSONResponse(status_code=413, content=ErrorOut(
        detail=f"request body larger than {limit} bytes",
        errors=[ErrorItem(loc=["body"], msg="too large")]).model_dump())


def _error(status_code: int, detail: str, loc: list[str | int] | None = None,
           headers: dict[str, str] | None = None) -> JSONResponse:
    errors = [ErrorItem(loc=loc, msg=detail)] if loc else []
    return JSONResponse(status_code=status_code, headers=headers,
                        content=ErrorOut(detail=detail, errors=errors).model_dump())


def create_app(config: ServiceConfig, *, manager: RunManager | None = None) -> FastAPI:
    config.data_dir.mkdir(parents=True, exist_ok=True)
    catalog = Catalog(config.db_url) if manager is None else manager.catalog
    mgr = manager or RunManager(config, catalog)
    tokens = TokenStore(config.tokens_file)
    bearer = HTTPBearer(auto_error=False)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        await asyncio.to_thread(mgr.start)
        yield
        await asyncio.to_thread(mgr.stop)

    app = FastAPI(title="bdft-bench", version=SOFTWARE_VERSION, lifespan=lifespan)
    app.add_middleware(_BodyLimit, limit=MAX_BODY_BYTES)
    app.state.manager = mgr

    def role(min_role: str):
        def check(request: Request,
                  cred: HTTPAuthorizationCredentials | None = Depends(bearer)) -> Principal:
            token = cred.credentials if cred is not None and cred.scheme.lower() == "bearer" \
                else None
            if token is None:  # the control-room page signs in once and holds a cookie
                token = request.cookies.get(SESSION_COOKIE)
                if token and request.method not in ("GET", "HEAD") and \
                        request.headers.get("HX-Request") != "true":
                    raise HTTPException(status.HTTP_403_FORBIDDEN,
                                        "a page action must come from the page (HX-Request)")
            if not token:
                raise HTTPException(status.HTTP_401_UNAUTHORIZED, "a bearer token is required",
                                    headers={"WWW-Authenticate": "Bearer"})
            who = tokens.authenticate(token)
            if who is None:
                raise HTTPException(status.HTTP_401_UNAUTHORIZED, "unknown token",
                                    headers={"WWW-Authenticate": "Bearer"})
            if ROLES.get(who.role, -1) < ROLES[min_role]:
                raise HTTPException(status.HTTP_403_FORBIDDEN,
                                    f"role {who.role} may not do this (needs {min_role})")
            return who
        return check

    viewer, operator = Depends(role("viewer")), Depends(role("operator"))

    actions = Actions(catalog, mgr)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        items = [ErrorItem(loc=[p if isinstance(p, int) else str(p) for p in e.get("loc", ())],
                           msg=str(e.get("msg", ""))) for e in exc.errors()]
        where = "; ".join(f"{'.'.join(map(str, i.loc))}: {i.msg}" for i in items)
        return JSONResponse(status_code=422, content=ErrorOut(
            detail=f"invalid request: {where}", errors=items).model_dump())

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if isinstance(exc.detail, list):  # [{"loc": …, "msg": …}]
            items = [ErrorItem(**d) for d in exc.detail]
            return JSONResponse(status_code=exc.status_code, headers=exc.headers,
                                content=ErrorOut(detail="; ".join(i.msg for i in items),
                                                 errors=items).model_dump())
        headers = dict(exc.headers or {})
        if exc.status_code == 405:  # Allow: every method some route has for this path
            allowed = sorted({m for r in app.routes
                              if getattr(r, "methods", None)
                              and r.matches(request.scope)[0] != Match.NONE
                              for m in r.methods} - {"HEAD"})
            headers["Allow"] = ", ".join(allowed)
        return _error(exc.status_code, str(exc.detail), headers=headers or None)

    @app.get("/health")
    def health() -> Health:
        return Health(status="ok", version=SOFTWARE_VERSION)

    @app.get("/rig", responses=_AUTH)
    def rig(who: Principal = viewer) -> RigStatus:
        return RigStatus.model_validate(mgr.rig_status())

    @app.post("/subjects", status_code=201, operation_id="add_subject",
              responses={201: {"description": "the subject", "links": _SUBJECT_LINKS},
                         **_OPERATOR, **_BODY, **error_responses(409)})
    def add_subject(body: SubjectIn, who: Principal = operator) -> SubjectOut:
        return SubjectOut.model_validate(actions.add_subject(body, who).to_dict())

    @app.get("/subjects", responses=_AUTH)
    def list_subjects(who: Principal = viewer) -> list[SubjectOut]:
        return [SubjectOut.model_validate(s.to_dict()) for s in catalog.subjects()]

    _subject, _run = actions.subject, actions.run

    _ID = {**_AUTH, **error_responses(404, 422)}

    @app.get("/subjects/{subject_id}", responses=_ID, operation_id="get_subject")
    def get_subject(subject_id: Id, who: Principal = viewer) -> SubjectOut:
        return SubjectOut.model_validate(_subject(subject_id).to_dict())

    @app.post("/runs", status_code=202, operation_id="start_run",
              responses={202: {"description": "the run, started", "links": _RUN_LINKS},
                         **_OPERATOR, **_BODY, **error_responses(404, 409)})
    def start_run(body: RunIn, who: Principal = operator) -> Created:
        return Created(id=actions.start_run(body, who).id)

    def _run_out(row) -> RunOut:
        return RunOut.model_validate({**row.to_dict(), "trail": actions.trail(row.id)})

    @app.get("/runs", responses=_AUTH)
    def list_runs(who: Principal = viewer) -> list[RunOut]:
        return [_run_out(r) for r in catalog.runs()]


    @app.get("/runs/{run_id}", responses=_ID, operation_id="get_run")
    def get_run(run_id: Id, who: Principal = viewer) -> RunOut:
        return _run_out(_run(run_id))

    _ACT = {**_OPERATOR, **error_responses(404, 409, 422)}

    @app.post("/runs/{run_id}/confirm", responses=_ACT, operation_id="confirm")
    def confirm(run_id: Id, who: Principal = operator) -> Confirmed:
        actions.confirm(run_id, who)
        return Confirmed(confirmed=True)

    @app.post("/runs/{run_id}/abort", status_code=202, responses=_ACT, operation_id="abort")
    def abort(run_id: Id, who: Principal = operator) -> Aborting:
        actions.abort(run_id, who)
        return Aborting(aborting=run_id)

    @app.post("/estop", status_code=202, responses=_AUTH)
    def estop(who: Principal = viewer) -> EstopOut:
        return EstopOut(aborted_run=actions.estop(who))

    _READY = {**_ID, **error_responses(409)}

    @app.get("/runs/{run_id}/frf", responses=_READY, operation_id="run_frf")
    def run_frf(run_id: Id, name: FrfName | None = None, who: Principal = viewer) -> FrfOut:
        """The run's FRF; the combined fdbt test has two: ``name`` h_fdft (the default, its
        first) or h_bdft."""
        doc = frf_document(_run(run_id), name)
        if doc is None:
            raise HTTPException(409, f"run {run_id} has no FRF{f' {name}' if name else ''} (yet)")
        return FrfOut.model_validate(doc)

    @app.get("/runs/{run_id}/recording", response_class=_Unbound, operation_id="recording",
             responses={200: {"content": {"application/x-mcap": {"schema": {
                 "type": "string", "format": "binary"}}},
                 "description": "the run's MCAP recording (a file download)"}, **_READY})
    def recording(run_id: Id, who: Principal = viewer) -> FileResponse:
        row = _run(run_id)
        if not row.recording or not Path(row.recording).exists():
            raise HTTPException(409, f"run {run_id} has no recording (yet)")
        if RunRowState(row.state) in (RunRowState.QUEUED, RunRowState.RUNNING):
            # the file grows while it is sent: its length would not match Content-Length
            raise HTTPException(409, f"run {run_id} is still recording: its MCAP can be "
                                     "downloaded once the run has ended")
        return FileResponse(row.recording, media_type="application/x-mcap",
                            filename=Path(row.recording).name)

    @app.get("/subjects/{subject_id}/decomposition", responses=_READY,
             operation_id="decomposition")
    def decomposition(subject_id: Id, who: Principal = viewer) -> Decomposition:
        _subject(subject_id)
        doc = mgr.decomposition_document(subject_id)
        if doc is None:
            raise HTTPException(409, "the subject does not have all four tests done")
        return Decomposition.model_validate(doc)

    @app.get("/runs/{run_id}/frf.uff", response_class=_Unbound, operation_id="run_frf_uff",
             responses={200: {"content": {"application/octet-stream": {"schema": {
                 "type": "string", "format": "binary"}}},
                 "description": "the FRF as a Universal File Format dataset 58 (ASCII)"},
                 **_READY})
    def run_frf_uff(run_id: Id, who: Principal = viewer) -> Response:
        from analysis.frf_io import load_frf
        from bench.export import frf_to_uff

        row = _run(run_id)
        doc = frf_document(row)
        if doc is None:
            raise HTTPException(409, f"run {run_id} has no FRF (yet)")
        data = frf_to_uff(load_frf(json.dumps(doc)), f"run {run_id} {row.test}")
        return Response(data, media_type="application/octet-stream", headers={
            "Content-Disposition": f'attachment; filename="run-{run_id}-{row.test}.uff"'})

    @app.get("/subjects/{subject_id}/report", response_class=_Unbound, operation_id="report",
             responses={
        200: {"content": {"text/html": {"schema": {"type": "string"}}},
              "description": "the subject's HTML report"}, **_READY})
    def report(subject_id: Id, who: Principal = viewer) -> HTMLResponse:
        from bench.report import write_report

        subject = _subject(subject_id)
        result = mgr.decomposition(subject_id)
        if result is None:
            raise HTTPException(409, "the subject does not have all four tests done")
        with tempfile.TemporaryDirectory() as tmp:
            path = write_report(result, subject.to_dict(), Path(tmp) / "report.html")
            return HTMLResponse(path.read_text())

    @app.get("/events", response_class=_Unbound, responses={
        200: {"content": {"text/event-stream": {"itemSchema": SSE_EVENT_SCHEMA}},
              "description": "server-sent events: `data: <JSON>` per event"},
        **_AUTH, **error_responses(422)})
    async def events(who: Principal = viewer, limit: Annotated[int | None, Query(ge=1, le=100000)] = None,
                     ) -> StreamingResponse:
        """Server-sent events: run events as they come and the rig state at 2 Hz."""
        q = mgr.hub.subscribe()

        async def stream():
            sent, last_rig = 0, 0.0
            loop = asyncio.get_running_loop()
            try:
                while limit is None or sent < limit:
                    if loop.time() - last_rig >= 0.4:
                        event = {"type": "rig", **mgr.rig_status()}
                        last_rig = loop.time()
                    else:
                        try:
                            event = await asyncio.to_thread(q.get, True, 0.2)
                        except queue.Empty:
                            continue
                        if event is DROP:  # this client fell behind: it reconnects
                            return
                    yield f"data: {json.dumps(event, default=str)}\n\n"
                    sent += 1
            finally:
                mgr.hub.unsubscribe(q)

        return StreamingResponse(stream(), media_type="text/event-stream")

    from bench.service.ui import mount_ui

    mount_ui(app, mgr, catalog, tokens, actions, viewer=viewer, operator=operator)
    return app
