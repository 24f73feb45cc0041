"""Runs: start one, follow it, confirm a step, abort it, and fetch what it produced (FRF
JSON, FRF as UFF 58, the MCAP recording)."""

from __future__ import annotations

import json
from pathlib import Path

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import FileResponse, Response

from bench.service.actions import Actions
from bench.catalog import RunRow, RunRowState
from bench.service.deps import ActionsDep, CatalogDep, Operator, Viewer
from bench.service.manager import frf_document
from bench.service.responses import (ACT, AUTH, BODY, BY_ID, OPERATOR, READY, RUN_LINKS, Unbound,
                                     binary_file)
from bench.service.schemas import (Aborting, Confirmed, Created, FrfName, FrfOut, Id, RevisionOut,
                                   RunIn, RunOut, RunQuery, ValidityIn, error_responses)

router = APIRouter(tags=["runs"])


def _run_out(row: RunRow, actions: Actions) -> RunOut:
    return RunOut.model_validate({**row.to_dict(), "trail": actions.trail(row.id)})


@router.post("/runs", status_code=202, operation_id="start_run",
             responses={202: {"description": "the run, started", "links": RUN_LINKS},
                        **OPERATOR, **BODY, **error_responses(404, 409)})
def start_run(body: RunIn, who: Operator, actions: ActionsDep) -> Created:
    return Created(id=actions.start_run(body, who).id)


@router.get("/runs", responses={**AUTH, **error_responses(422)})
def list_runs(query: Annotated[RunQuery, Query()], response: Response, who: Viewer,
              catalog: CatalogDep, actions: ActionsDep) -> list[RunOut]:
    """The runs the filters select, oldest first, one page of them; ``X-Total-Count`` says
    how many the filters select in all."""
    rows, total = catalog.search(query.where(), limit=query.limit, offset=query.offset)
    response.headers["X-Total-Count"] = str(total)
    return [_run_out(r, actions) for r in rows]


@router.post("/runs/{run_id}/validity", responses={**ACT, **BODY}, operation_id="set_validity")
def set_validity(run_id: Id, body: ValidityIn, who: Operator, actions: ActionsDep
                 ) -> RevisionOut:
    """Mark a run invalid (or valid again), saying why; the state before is kept as a
    revision with who changed it and when."""
    return RevisionOut.model_validate(
        actions.set_validity(run_id, body.valid, body.reason, who).to_dict())


@router.get("/runs/{run_id}/revisions", responses=BY_ID, operation_id="revisions")
def revisions(run_id: Id, who: Viewer, actions: ActionsDep, catalog: CatalogDep
              ) -> list[RevisionOut]:
    actions.run(run_id)
    return [RevisionOut.model_validate(r.to_dict()) for r in catalog.revisions(run_id)]


@router.get("/runs/{run_id}", responses=BY_ID, operation_id="get_run")
def get_run(run_id: Id, who: Viewer, actions: ActionsDep) -> RunOut:
    return _run_out(actions.run(run_id), actions)


@router.post("/runs/{run_id}/confirm", responses=ACT, operation_id="confirm")
def confirm(run_id: Id, who: Operator, actions: ActionsDep) -> Confirmed:
    actions.confirm(run_id, who)
    return Confirmed(confirmed=True)


@router.post("/runs/{run_id}/abort", status_code=202, responses=ACT, operation_id="abort")
def abort(run_id: Id, who: Operator, actions: ActionsDep) -> Aborting:
    actions.abort(run_id, who)
    return Aborting(aborting=run_id)


@router.get("/runs/{run_id}/frf", responses=READY, operation_id="run_frf")
def run_frf(run_id: Id, who: Viewer, actions: ActionsDep, name: FrfName | None = None
            ) -> FrfOut:
    """The run's FRF; the combined fdbt test has two: ``name`` h_fdft (the default, its
    first) or h_bdft."""
    doc = frf_document(actions.run(run_id), name)
    if doc is None:
        raise HTTPException(409, f"run {run_id} has no FRF{f' {name}' if name else ''} (yet)")
    return FrfOut.model_validate(doc)


@router.get("/runs/{run_id}/recording", response_class=Unbound, operation_id="recording",
            responses={**binary_file("application/x-mcap",
                                     "the run's MCAP recording (a file download)"), **READY})
def recording(run_id: Id, who: Viewer, actions: ActionsDep) -> FileResponse:
    row = actions.run(run_id)
    if not row.recording or not Path(row.recording).exists():
        raise HTTPException(409, f"run {run_id} has no recording (yet)")
    if RunRowState(row.state) in (RunRowState.QUEUED, RunRowState.RUNNING):
        # the file grows while it is sent: its length would not match Content-Length
        raise HTTPException(409, f"run {run_id} is still recording: its MCAP can be "
                                 "downloaded once the run has ended")
    return FileResponse(row.recording, media_type="application/x-mcap",
                        filename=Path(row.recording).name)


@router.get("/runs/{run_id}/frf.uff", response_class=Unbound, operation_id="run_frf_uff",
            responses={**binary_file("application/octet-stream",
                                     "the FRF as a Universal File Format dataset 58 (ASCII)"),
                       **READY})
def run_frf_uff(run_id: Id, who: Viewer, actions: ActionsDep) -> Response:
    from analysis.frf_io import load_frf
    from bench.export import frf_to_uff

    row = actions.run(run_id)
    doc = frf_document(row)
    if doc is None:
        raise HTTPException(409, f"run {run_id} has no FRF (yet)")
    data = frf_to_uff(load_frf(json.dumps(doc)), f"run {run_id} {row.test}")
    return Response(data, media_type="application/octet-stream", headers={
        "Content-Disposition": f'attachment; filename="run-{run_id}-{row.test}.uff"'})
