"""Predictions: what a new lever would do to the pilot of a campaign (science.md §7)."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request

from bench.service.deps import Operator, Viewer
from bench.service.predictions import PredictionStore
from bench.service.responses import AUTH, BODY, BY_ID, OPERATOR, link
from bench.service.schemas import Created, Id, PredictionIn, PredictionOut, error_responses

router = APIRouter(tags=["predictions"])


def _store(request: Request) -> PredictionStore:
    return request.app.state.predictions


@router.post("/predictions", status_code=201, operation_id="add_prediction", responses={
    201: {"description": "the prediction, made",
          "links": {"GetPrediction": link("get_prediction",
                                          prediction_id="$response.body#/id")}},
    **OPERATOR, **BODY, **error_responses(404, 409)})
def add_prediction(body: PredictionIn, who: Operator,
                   store: PredictionStore = Depends(_store)) -> Created:
    """H_BDFT and H_FDFT on a new lever from the runs of the old one: 404 no such run, 409 a
    run without the FRF its role needs, FRFs on different grids or levers, a new lever that
    would be statically unstable."""
    return Created(id=store.create(body, who)["id"])


@router.get("/predictions", responses=AUTH)
def list_predictions(who: Viewer, store: PredictionStore = Depends(_store)
                     ) -> list[PredictionOut]:
    return [PredictionOut.model_validate(d) for d in store.all()]


@router.get("/predictions/{prediction_id}", responses=BY_ID, operation_id="get_prediction")
def get_prediction(prediction_id: Id, who: Viewer, store: PredictionStore = Depends(_store)
                   ) -> PredictionOut:
    return PredictionOut.model_validate(store.get(prediction_id))
