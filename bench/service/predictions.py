"""Predictions the service made (``POST /predictions``): each one a row of the catalog, whose
id the database gives (never reused, safe under concurrent requests), filed with its audit
entry in one transaction, and a document ``<data>/predictions/<id>.prediction.json`` in the
layout ``bench predict`` writes."""

from __future__ import annotations

import datetime as dt
import json
import logging
from pathlib import Path
from typing import Any

from fastapi import HTTPException

from analysis import strict_json
from analysis.lever import LeverParams
from analysis.prediction import LeverChange
from bench.predict import (Input, PredictionInputs, agreement, change_from_cd,
                           input_from_document, prediction_document, run_prediction)
from bench.service.actions import Actions
from bench.service.auth import Principal
from bench.service.manager import check_together, frf_document
from bench.service.schemas import LeverDeltasIn, NewLeverIn, PredictionIn

__all__ = ["PredictionStore"]

log = logging.getLogger(__name__)


class PredictionStore:
    def __init__(self, folder: Path, actions: Actions) -> None:
        """Documents in ``folder`` that no row names (written before predictions were filed
        in the catalog) are filed now, under a new id (their old one kept as ``former_id``)."""
        self.folder, self.actions = folder, actions
        self.catalog = actions.catalog
        filed = {Path(r.path).name for r in self.catalog.predictions()}
        for path in sorted(folder.glob("*.prediction.json")) if folder.exists() else ():
            if path.name not in filed:
                self._adopt(path)

    def _adopt(self, path: Path) -> None:
        try:
            doc = json.loads(path.read_text())
            inputs = doc["inputs"]
            bdft = self.catalog.run(int(inputs["h_bdft"]["run"]))
            fdft = self.catalog.run(int(inputs["h_fdft"]["run"]))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            log.warning("prediction document %s not filed: %s", path, exc)
            return
        if bdft is None or fdft is None:  # its runs are gone: the file stays, unfiled
            log.warning("prediction document %s not filed: its runs are not in the catalog",
                        path)
            return

        def write(pid: int, created: dt.datetime) -> str:
            dest = self.folder / f"{pid}.prediction.json"
            _write(dest, {**doc, "id": pid, "former_id": doc.get("id")})
            if dest != path:
                path.unlink()
            return str(dest)
        self.catalog.add_prediction(write, subject_id=bdft.subject_id, bdft_run=bdft.id,
                                    fdft_run=fdft.id,
                                    compare_run=inputs.get("compare"),
                                    token_id=inputs.get("by", ""), role="service",
                                    label=f"filed from {path.name}")

    def _input(self, role: str, run_id: int) -> Input:
        """The FRF ``role`` of run ``run_id``: 404 no such run, 409 it has none (yet) or it is
        not the FRF the role needs."""
        row = self.actions.run(run_id)
        name = role if row.test == "fdbt" else None
        doc = frf_document(row, name)
        if doc is None:
            raise HTTPException(409, f"run {run_id} ({row.test}) has no FRF {role} (yet)")
        try:
            return input_from_document(role, doc, Path(f"run {run_id}"))
        except ValueError as exc:
            raise HTTPException(409, str(exc)) from exc

    def _change(self, body: PredictionIn, old) -> LeverChange:
        c = body.change
        if isinstance(c, LeverDeltasIn):
            return LeverChange(c.d_inertia_kgm2, c.d_damping_nms, c.d_stiffness_nm,
                               c.d_static_moment_kgm, old.theta0_deg)
        if isinstance(c, NewLeverIn):
            given = c.model_dump(exclude={"kind"}, exclude_none=True)
            return LeverChange.between(old, LeverParams.model_validate(old.model_dump() | given))
        return change_from_cd(self._input("h_cd", c.old_cd_run),
                              self._input("h_cd", c.new_cd_run), c.d_static_moment_kgm,
                              old.theta0_deg)

    def create(self, body: PredictionIn, who: Principal) -> dict[str, Any]:
        inputs = PredictionInputs(self._input("h_bdft", body.bdft_run),
                                  self._input("h_fdft", body.fdft_run))
        measured = [self.actions.run(body.bdft_run), self.actions.run(body.fdft_run)]
        for row in measured:  # what a prediction starts from: done, valid, one pilot's
            if row.state != "done" or not row.valid:
                raise HTTPException(409, f"run {row.id} ({row.test}) is "
                                    f"{row.state if row.state != 'done' else 'invalid'}: a "
                                    "prediction starts from done and valid runs")
        check_together(measured)
        direct = self._input("h_bdft", body.compare_run).frf if body.compare_run else None
        try:
            change = self._change(body, inputs.bdft.lever)
            p = run_prediction(inputs, change, mc_draws=body.mc_draws)
            comparison = agreement(p, direct) if direct is not None else None
        except ValueError as exc:  # grids, levers, posture, stability: not these runs
            raise HTTPException(409, str(exc)) from exc
        doc = prediction_document(p, inputs, comparison)
        doc["inputs"] = {"h_bdft": {"run": body.bdft_run}, "h_fdft": {"run": body.fdft_run},
                         "compare": body.compare_run, "by": who.token_id}
        filed: dict[str, Any] = {}

        def write(pid: int, created: dt.datetime) -> str:
            filed.update({"id": pid, "created": created.isoformat(), **doc})
            dest = self.folder / f"{pid}.prediction.json"
            _write(dest, filed)
            return str(dest)
        self.catalog.add_prediction(write, subject_id=measured[0].subject_id,
                                    bdft_run=body.bdft_run, fdft_run=body.fdft_run,
                                    compare_run=body.compare_run, token_id=who.token_id,
                                    role=who.role, label=who.label)
        return filed

    def get(self, prediction_id: int) -> dict[str, Any]:
        row = self.catalog.prediction(prediction_id)
        if row is None:
            raise HTTPException(404, f"no prediction {prediction_id}")
        path = Path(row.path)
        if not path.exists():
            raise HTTPException(404, f"prediction {prediction_id} is filed but its document "
                                f"{path} is missing")
        return json.loads(path.read_text())

    def all(self) -> list[dict[str, Any]]:
        """Every prediction whose document is there, oldest first."""
        return [json.loads(Path(r.path).read_text()) for r in self.catalog.predictions()
                if Path(r.path).exists()]


def _write(path: Path, doc: dict[str, Any]) -> None:
    """Write then rename: a document is whole or absent."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(strict_json.dumps(doc))
    tmp.replace(path)
