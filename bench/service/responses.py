"""What the routes declare in the OpenAPI document besides their response models: the error
statuses each kind of route can give, the links between operations (for stateful testing),
and the response class of routes that document their own media type."""

from __future__ import annotations

from typing import Any

from fastapi.responses import JSONResponse, Response

from analysis import strict_json
from bench.service.schemas import error_responses

__all__ = ["ACT", "AUTH", "BODY", "BY_ID", "OPERATOR", "READY", "RUN_LINKS", "SUBJECT_LINKS",
           "StrictJSONResponse", "Unbound", "binary_file", "link"]

AUTH = error_responses(401)
OPERATOR = error_responses(401, 403)
BODY = error_responses(400, 413, 422)
BY_ID = {**AUTH, **error_responses(404, 422)}  #: a route taking a subject or run id
READY = {**BY_ID, **error_responses(409)}  #: … whose result may not be there yet
ACT = {**OPERATOR, **error_responses(404, 409, 422)}  #: an operator's action on a run


class StrictJSONResponse(JSONResponse):
    """Every JSON body the service sends: strict JSON, a value that is not finite as ``null``
    (:mod:`analysis.strict_json`), where FastAPI's own would fail the response."""

    def render(self, content: Any) -> bytes:
        return strict_json.dumps(content, ensure_ascii=False, separators=(",", ":")).encode()


class Unbound(Response):
    """Response class of routes that document their own 200 media type (files, streams,
    HTML): with no media type of its own, FastAPI documents their errors as JSON."""

    media_type = None


def binary_file(media_type: str, description: str) -> dict[int | str, dict[str, Any]]:
    """The 200 entry of a route that sends a file of ``media_type``."""
    return {200: {"content": {media_type: {"schema": {"type": "string", "format": "binary"}}},
                  "description": description}}


def link(operation_id: str, **parameters: str) -> dict[str, Any]:
    return {"operationId": operation_id, "parameters": parameters}


SUBJECT_LINKS = {
    "GetSubject": link("get_subject", subject_id="$response.body#/id"),
    "GetDecomposition": link("decomposition", subject_id="$response.body#/id"),
    "GetReport": link("report", subject_id="$response.body#/id"),
    "StartRun": {"operationId": "start_run",
                 "requestBody": {"test": "cd", "subject_id": "$response.body#/id",
                                 "averages": 2, "record_s": 2.0}},
}
RUN_LINKS = {name: link(op, run_id="$response.body#/id") for name, op in (
    ("GetRun", "get_run"), ("GetFrf", "run_frf"), ("GetRecording", "recording"),
    ("GetUff", "run_frf_uff"),
    ("Confirm", "confirm"), ("Abort", "abort"))}
