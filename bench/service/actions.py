"""What an operator can do, once: the API's routes and the control-room page both call these,
so a check, an error or an audit entry cannot differ between the two.

Each action raises :class:`fastapi.HTTPException` with the status the API documents (404 no
such subject or run, 409 busy or not in that state, 422 settings the test cannot run with) and
records who did it in the catalog's audit trail.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

from fastapi import HTTPException

from bench.service.auth import Principal
from bench.catalog import Catalog, ConsentRow, RunRevisionRow, RunRow, SubjectRow
from bench.service.manager import Busy, PreconditionFailed, RunManager
from bench.service.schemas import RunIn, SubjectIn
from bench.study.design import StudyError, StudyFile, check_run
from protocols.exposure import ExposurePastLimit
from protocols.reach import OutsideWorkspace
from protocols.runner import DEFAULT_TASK

__all__ = ["Actions"]



class Actions:
    def __init__(self, catalog: Catalog, manager: RunManager,
                 studies: dict[str, StudyFile] | None = None) -> None:
        self.catalog, self.mgr = catalog, manager
        self.studies = studies or {}

    def audit(self, who: Principal, action: str, *, subject_id: int | None = None,
              run_id: int | None = None) -> None:
        """File ``who`` did ``action`` (to the subject, to the run) in the audit trail."""
        self.catalog.add_audit(token_id=who.token_id, role=who.role, label=who.label,
                               action=action, subject_id=subject_id, run_id=run_id)

    def trail(self, run_id: int) -> list[dict[str, Any]]:
        """Who did what to a run, oldest first."""
        return [a.to_dict() for a in self.catalog.audit(run_id)]

    def subject(self, subject_id: int) -> SubjectRow:
        row = self.catalog.subject(subject_id)
        if row is None:
            raise HTTPException(404, f"no subject {subject_id}")
        return row

    def run(self, run_id: int) -> RunRow:
        row = self.catalog.run(run_id)
        if row is None:
            raise HTTPException(404, f"no run {run_id}")
        return row

    def add_subject(self, body: SubjectIn, who: Principal) -> SubjectRow:
        if self.catalog.subject_by_code(body.code) is not None:
            raise HTTPException(409, f"subject code {body.code!r} exists")
        row = self.catalog.add_subject(**body.model_dump())
        self.audit(who, "subject_created", subject_id=row.id)
        return row

    def _check_study(self, body: RunIn, subject: SubjectRow) -> None:
        """A run filed under a study follows it: 404 no such study, 409 it does not."""
        if body.study is None:
            return
        study = self.studies.get(body.study)
        if study is None:
            raise HTTPException(404, f"no study {body.study!r} (GET /studies)")
        try:
            check_run(study, test=body.test,
                      task=body.task or DEFAULT_TASK, session=body.session or 1,
                      subject_code=subject.code,
                      options=body.options().chosen(), source="body")
        except StudyError as exc:
            raise HTTPException(409, str(exc)) from exc

    def _with_study_protocol(self, body: RunIn) -> RunIn:
        """A run filed under a study runs its protocol: every option the request leaves out
        takes the study's value (the request's own already agree, :meth:`_check_study`)."""
        if body.study is None:
            return body
        protocol = self.studies[body.study].protocol.options().chosen()
        return body.model_copy(update={k: v for k, v in protocol.items()
                                       if getattr(body, k) is None})

    def _check_subject(self, body: RunIn, subject: SubjectRow) -> None:
        """Consent (a pilot test, where the service requires it) and the daily exposure
        limit (a test that moves the seat): 409 naming what is missing or the numbers."""
        try:
            definition = self.mgr.definition(body.test, body.model_dump())
        except OutsideWorkspace as exc:  # the rig's limit, not the request's shape
            raise HTTPException(409, str(exc)) from exc
        except ValueError as exc:
            raise HTTPException(422, [{"loc": ["body"], "msg": str(exc)}]) from exc
        cfg = self.mgr.config
        require = cfg.require_consent if cfg.require_consent is not None \
            else self.mgr.session.sim is None
        study = self.studies.get(body.study) if body.study else None
        protocol = (study.ethics_protocol if study and study.ethics_protocol
                    else cfg.ethics_protocol)
        if require and definition.needs_task and not any(
                c.protocol_version == protocol for c in self.catalog.consents(subject.id)):
            raise HTTPException(409, f"subject {subject.code} has no consent on record for "
                                f"{protocol!r}: record it (POST /subjects/{subject.id}/"
                                "consents) before a pilot test")
        try:
            self.mgr.exposure_guard(subject).admit([definition])
        except ExposurePastLimit as exc:
            raise HTTPException(409, f"{body.test}: {exc}") from exc

    def start_run(self, body: RunIn, who: Principal) -> RunRow:
        subject = self.subject(body.subject_id)
        self._check_study(body, subject)
        body = self._with_study_protocol(body)
        self._check_subject(body, subject)
        try:
            row = self.mgr.submit(body.test, body.subject_id,
                                  body.model_dump(exclude={"test", "subject_id"}),
                                  trail=self.trail)
        except (Busy, PreconditionFailed) as exc:
            raise HTTPException(409, str(exc)) from exc
        except ValueError as exc:  # a combination of settings the test cannot run with
            raise HTTPException(422, [{"loc": ["body"], "msg": str(exc)}]) from exc
        self.audit(who, "run_started", subject_id=body.subject_id, run_id=row.id)
        return row

    def add_consent(self, subject_id: int, date: dt.date, protocol_version: str,
                    who: Principal) -> ConsentRow:
        self.subject(subject_id)
        row = self.catalog.add_consent(subject_id, date, protocol_version, who.token_id)
        self.audit(who, "consent_recorded", subject_id=subject_id)
        return row

    def set_validity(self, run_id: int, valid: bool, why: str, who: Principal
                     ) -> RunRevisionRow:
        row = self.run(run_id)
        if row.state in ("queued", "running"):
            raise HTTPException(409, f"run {run_id} is {row.state}: its validity is set once "
                                "it has ended")
        return self.catalog.set_validity(run_id, valid, why, token_id=who.token_id,
                                         role=who.role, label=who.label,
                                         audit_action="validity_changed")

    def confirm(self, run_id: int, who: Principal) -> None:
        self.run(run_id)
        if not self.mgr.confirm(run_id):
            raise HTTPException(409, f"run {run_id} is not waiting for a confirmation")
        self.audit(who, "step_confirmed", run_id=run_id)

    def abort(self, run_id: int, who: Principal) -> None:
        self.run(run_id)
        if not self.mgr.abort(run_id):
            raise HTTPException(409, f"run {run_id} is not running")
        self.audit(who, "run_aborted", run_id=run_id)

    def estop(self, who: Principal) -> int | None:
        aborted = self.mgr.estop()
        self.audit(who, "estop", run_id=aborted)
        return aborted
