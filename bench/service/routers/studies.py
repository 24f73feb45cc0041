"""Studies the service files runs under (``ServiceConfig.studies``)."""

from __future__ import annotations

from fastapi import APIRouter

from bench.service.deps import ActionsDep, Viewer
from bench.service.responses import AUTH
from bench.service.schemas import StudyOut

router = APIRouter(tags=["studies"])


@router.get("/studies", responses=AUTH)
def list_studies(who: Viewer, actions: ActionsDep) -> list[StudyOut]:
    """The studies a run may be filed under, with the protocol, tasks and sessions it must
    follow."""
    return [StudyOut(name=s.name, protocol=s.protocol.options().model_dump(),
                     tasks=[str(t) for t in s.design.tasks], sessions=s.design.sessions,
                     subjects=[x.code for x in s.subjects])
            for s in actions.studies.values()]
