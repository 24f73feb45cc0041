"""Predictions the service made (``POST /predictions``): each one a file
``<data>/predictions/<id>.prediction.json`` in the layout ``bench predict`` writes, with its
id and when it was made; ids count up from 1 and are never reused."""

from __future__ import annotations

import datetime as dt
import json
import threading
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


class PredictionStore:
    def __init__(self, folder: Path, actions: Actions) -> None:
        self.folder, self.actions = folder, actions
        self._lock = threading.Lock()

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
        with self._lock:
            self.folder.mkdir(parents=True, exist_ok=True)
            pid = 1 + max((int(f.name.split(".")[0]) for f in self.folder.glob(
                "*.prediction.json")), default=0)
            doc = {"id": pid, "created": dt.datetime.now(dt.timezone.utc).isoformat(), **doc}
            (self.folder / f"{pid}.prediction.json").write_text(strict_json.dumps(doc))
        self.actions.audit(who, "prediction_made", subject_id=measured[0].subject_id,
                           run_id=body.bdft_run)
        return doc

    def get(self, prediction_id: int) -> dict[str, Any]:
        path = self.folder / f"{prediction_id}.prediction.json"
        if not path.exists():
            raise HTTPException(404, f"no prediction {prediction_id}")
        return json.loads(path.read_text())

    def all(self) -> list[dict[str, Any]]:
        docs = [json.loads(p.read_text()) for p in self.folder.glob("*.prediction.json")]
        return sorted(docs, key=lambda d: d["id"])
