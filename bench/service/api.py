"""The REST API for the lab control room (FastAPI; OpenAPI at ``/openapi.json``).

Roles: viewers read, operators create subjects, run, confirm and abort; ``POST /estop`` needs
only a valid token and never waits behind anything. Every 4xx carries a JSON body saying what
was wrong.
"""

from __future__ import annotations

import asyncio
import json
import queue
import tempfile
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import Depends, FastAPI, HTTPException, Query, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, StreamingResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, ConfigDict, Field

from bench import __version__
from bench.service.auth import ROLES, TokenStore
from bench.service.catalog import Catalog
from bench.service.config import ServiceConfig
from bench.service.manager import Busy, PreconditionFailed, RunManager, frf_document

__all__ = ["create_app"]


class SubjectIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    code: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_.-]+$")
    sex: Literal["female", "male"]
    age_years: float = Field(ge=16, le=90)
    mass_kg: float = Field(ge=35, le=150)
    height_m: float = Field(ge=1.4, le=2.1)
    notes: str = Field("", max_length=2000)


class RunIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    test: Literal["cd", "fdft", "b2fol", "bdft"]
    subject_id: int = Field(ge=1)
    averages: int | None = Field(None, ge=2, le=600)
    record_s: float | None = Field(None, ge=1.0, le=100.0)
    overlap: float | None = Field(None, ge=0.0, le=0.9)
    level: float | None = Field(None, gt=0.0, le=20.0)


class Created(BaseModel):
    id: int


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

    app = FastAPI(title="bdft-bench", version=__version__, lifespan=lifespan)
    app.state.manager = mgr

    def role(min_role: str):
        def check(cred: HTTPAuthorizationCredentials | None = Depends(bearer)) -> str:
            if cred is None or cred.scheme.lower() != "bearer":
                raise HTTPException(status.HTTP_401_UNAUTHORIZED, "a bearer token is required",
                                    headers={"WWW-Authenticate": "Bearer"})
            r = tokens.role_of(cred.credentials)
            if r is None:
                raise HTTPException(status.HTTP_401_UNAUTHORIZED, "unknown token",
                                    headers={"WWW-Authenticate": "Bearer"})
            if ROLES[r] < ROLES[min_role]:
                raise HTTPException(status.HTTP_403_FORBIDDEN,
                                    f"role {r} may not do this (needs {min_role})")
            return r
        return check

    viewer, operator = Depends(role("viewer")), Depends(role("operator"))

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(status_code=422, content={"detail": [
            {"loc": list(e.get("loc", ())), "msg": e.get("msg", "")} for e in exc.errors()]})

    @app.get("/health")
    def health() -> dict[str, Any]:
        return {"status": "ok", "version": __version__}

    @app.get("/rig", dependencies=[viewer])
    def rig() -> dict[str, Any]:
        return mgr.rig_status()

    @app.post("/subjects", status_code=201, dependencies=[operator])
    def add_subject(body: SubjectIn) -> dict[str, Any]:
        if catalog.subject_by_code(body.code) is not None:
            raise HTTPException(409, f"subject code {body.code!r} exists")
        return catalog.add_subject(**body.model_dump()).to_dict()

    @app.get("/subjects", dependencies=[viewer])
    def list_subjects() -> list[dict[str, Any]]:
        return [s.to_dict() for s in catalog.subjects()]

    def _subject(subject_id: int):
        row = catalog.subject(subject_id)
        if row is None:
            raise HTTPException(404, f"no subject {subject_id}")
        return row

    @app.get("/subjects/{subject_id}", dependencies=[viewer])
    def get_subject(subject_id: int) -> dict[str, Any]:
        return _subject(subject_id).to_dict()

    @app.post("/runs", status_code=202, dependencies=[operator])
    def start_run(body: RunIn) -> Created:
        _subject(body.subject_id)
        try:
            row = mgr.submit(body.test, body.subject_id,
                             body.model_dump(exclude={"test", "subject_id"}))
        except Busy as exc:
            raise HTTPException(409, str(exc)) from exc
        except PreconditionFailed as exc:
            raise HTTPException(409, str(exc)) from exc
        return Created(id=row.id)

    @app.get("/runs", dependencies=[viewer])
    def list_runs() -> list[dict[str, Any]]:
        return [r.to_dict() for r in catalog.runs()]

    def _run(run_id: int):
        row = catalog.run(run_id)
        if row is None:
            raise HTTPException(404, f"no run {run_id}")
        return row

    @app.get("/runs/{run_id}", dependencies=[viewer])
    def get_run(run_id: int) -> dict[str, Any]:
        return _run(run_id).to_dict()

    @app.post("/runs/{run_id}/confirm", dependencies=[operator])
    def confirm(run_id: int) -> dict[str, Any]:
        _run(run_id)
        if not mgr.confirm(run_id):
            raise HTTPException(409, f"run {run_id} is not waiting for a confirmation")
        return {"confirmed": True}

    @app.post("/runs/{run_id}/abort", status_code=202, dependencies=[operator])
    def abort(run_id: int) -> dict[str, Any]:
        _run(run_id)
        if not mgr.abort(run_id):
            raise HTTPException(409, f"run {run_id} is not running")
        return {"aborting": run_id}

    @app.post("/estop", status_code=202, dependencies=[viewer])
    def estop() -> dict[str, Any]:
        return {"aborted_run": mgr.estop()}

    @app.get("/runs/{run_id}/frf", dependencies=[viewer])
    def run_frf(run_id: int) -> dict[str, Any]:
        doc = frf_document(_run(run_id))
        if doc is None:
            raise HTTPException(404, f"run {run_id} has no FRF")
        return doc

    @app.get("/runs/{run_id}/recording", dependencies=[viewer])
    def recording(run_id: int) -> FileResponse:
        row = _run(run_id)
        if not row.recording or not Path(row.recording).exists():
            raise HTTPException(404, f"run {run_id} has no recording")
        return FileResponse(row.recording, media_type="application/octet-stream",
                            filename=Path(row.recording).name)

    @app.get("/subjects/{subject_id}/decomposition", dependencies=[viewer])
    def decomposition(subject_id: int) -> dict[str, Any]:
        _subject(subject_id)
        doc = mgr.decomposition_document(subject_id)
        if doc is None:
            raise HTTPException(404, "the subject does not have all four tests done")
        return doc

    @app.get("/subjects/{subject_id}/report", dependencies=[viewer],
             response_class=HTMLResponse)
    def report(subject_id: int) -> HTMLResponse:
        from bench.report import write_report

        subject = _subject(subject_id)
        result = mgr.decomposition(subject_id)
        if result is None:
            raise HTTPException(404, "the subject does not have all four tests done")
        with tempfile.TemporaryDirectory() as tmp:
            path = write_report(result, subject.to_dict(), Path(tmp) / "report.html")
            return HTMLResponse(path.read_text())

    @app.get("/events", dependencies=[viewer])
    async def events(limit: Annotated[int | None, Query(ge=1, le=100000)] = None,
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
                    yield f"data: {json.dumps(event, default=str)}\n\n"
                    sent += 1
            finally:
                mgr.hub.unsubscribe(q)

        return StreamingResponse(stream(), media_type="text/event-stream")

    return app
