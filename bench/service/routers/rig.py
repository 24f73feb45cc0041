"""The rig: its state, and the software e-stop (any valid token; it never waits)."""

from __future__ import annotations

from fastapi import APIRouter

from bench.service.deps import ActionsDep, ManagerDep, Viewer
from bench.service.responses import AUTH
from bench.service.schemas import EstopOut, RigStatus

router = APIRouter(tags=["rig"])


@router.get("/rig", responses=AUTH)
def rig(who: Viewer, mgr: ManagerDep) -> RigStatus:
    return RigStatus.model_validate(mgr.rig_status())


@router.post("/estop", status_code=202, responses=AUTH)
def estop(who: Viewer, actions: ActionsDep) -> EstopOut:
    return EstopOut(aborted_run=actions.estop(who))
