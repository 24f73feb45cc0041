"""Subjects, and what is computed once a subject has all four tests: the decomposition and
its HTML report."""

from __future__ import annotations

import datetime as dt
import tempfile
from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.responses import HTMLResponse

from bench.service.deps import ActionsDep, CatalogDep, ManagerDep, Operator, Viewer
from bench.service.responses import BODY, BY_ID, OPERATOR, READY, SUBJECT_LINKS, AUTH, Unbound
from bench.service.schemas import (ConsentIn, ConsentOut, Decomposition, Id, SubjectIn,
                                   SubjectOut, TodayExposureOut, error_responses)

router = APIRouter(tags=["subjects"])

_NOT_ALL_FOUR = "the subject does not have all four tests done"


@router.post("/subjects", status_code=201, operation_id="add_subject",
             responses={201: {"description": "the subject", "links": SUBJECT_LINKS},
                        **OPERATOR, **BODY, **error_responses(409)})
def add_subject(body: SubjectIn, who: Operator, actions: ActionsDep) -> SubjectOut:
    return SubjectOut.model_validate(actions.add_subject(body, who).to_dict())


@router.get("/subjects", responses=AUTH)
def list_subjects(who: Viewer, catalog: CatalogDep) -> list[SubjectOut]:
    return [SubjectOut.model_validate(s.to_dict()) for s in catalog.subjects()]


@router.get("/subjects/{subject_id}", responses=BY_ID, operation_id="get_subject")
def get_subject(subject_id: Id, who: Viewer, actions: ActionsDep) -> SubjectOut:
    return SubjectOut.model_validate(actions.subject(subject_id).to_dict())


@router.post("/subjects/{subject_id}/consents", status_code=201, operation_id="add_consent",
             responses={**OPERATOR, **BODY, **error_responses(404)})
def add_consent(subject_id: Id, body: ConsentIn, who: Operator, actions: ActionsDep
                ) -> ConsentOut:
    """Record the subject's consent to an ethics protocol (version); the token that records
    it is named with it."""
    row = actions.add_consent(subject_id, body.date, body.protocol_version, who)
    return ConsentOut.model_validate(row.to_dict())


@router.get("/subjects/{subject_id}/consents", responses=BY_ID, operation_id="consents")
def consents(subject_id: Id, who: Viewer, actions: ActionsDep, catalog: CatalogDep
             ) -> list[ConsentOut]:
    actions.subject(subject_id)
    return [ConsentOut.model_validate(c.to_dict()) for c in catalog.consents(subject_id)]


@router.get("/subjects/{subject_id}/exposure", responses=BY_ID, operation_id="exposure")
def exposure_today(subject_id: Id, who: Viewer, actions: ActionsDep, manager: ManagerDep
                   ) -> TodayExposureOut:
    """Today's (UTC) whole-body vibration exposure of the subject, and the daily limit."""
    actions.subject(subject_id)
    return TodayExposureOut(day=dt.datetime.now(dt.timezone.utc).date().isoformat(),
                            limit_a8_m_s2=manager.config.exposure_limit_a8_m_s2,
                            **manager.exposure_today(subject_id))


@router.get("/subjects/{subject_id}/decomposition", responses=READY,
            operation_id="decomposition")
def decomposition(subject_id: Id, who: Viewer, actions: ActionsDep,
                  mgr: ManagerDep) -> Decomposition:
    actions.subject(subject_id)
    doc = mgr.decomposition_document(subject_id)
    if doc is None:
        raise HTTPException(409, _NOT_ALL_FOUR)
    return Decomposition.model_validate(doc)


@router.get("/subjects/{subject_id}/report", response_class=Unbound, operation_id="report",
            responses={200: {"content": {"text/html": {"schema": {"type": "string"}}},
                             "description": "the subject's HTML report"}, **READY})
def report(subject_id: Id, who: Viewer, actions: ActionsDep, mgr: ManagerDep) -> HTMLResponse:
    from bench.report import write_report

    subject = actions.subject(subject_id)
    result = mgr.decomposition(subject_id)
    if result is None:
        raise HTTPException(409, _NOT_ALL_FOUR)
    with tempfile.TemporaryDirectory() as tmp:
        path = write_report(result, subject.to_dict(), Path(tmp) / "report.html")
        return HTMLResponse(path.read_text())
