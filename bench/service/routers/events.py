"""``GET /events``: server-sent events, the run's events as they come and the rig at 2 Hz."""

from __future__ import annotations

import asyncio
import queue
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import StreamingResponse

from analysis import strict_json
from bench.service.deps import ManagerDep, Viewer
from bench.service.manager import DROP, RunManager
from bench.service.responses import AUTH, Unbound
from bench.service.schemas import SSE_EVENT_SCHEMA, error_responses

router = APIRouter(tags=["events"])

_RIG_PERIOD_S = 0.4


async def _stream(mgr: RunManager, q: queue.Queue, limit: int | None) -> AsyncIterator[str]:
    sent, last_rig = 0, 0.0
    loop = asyncio.get_running_loop()
    try:
        while limit is None or sent < limit:
            if loop.time() - last_rig >= _RIG_PERIOD_S:
                event = {"type": "rig", **mgr.rig_status()}
                last_rig = loop.time()
            else:
                try:
                    event = await asyncio.to_thread(q.get, True, 0.2)
                except queue.Empty:
                    continue
                if event is DROP:  # this client fell behind: it reconnects
                    return
            yield f"data: {strict_json.dumps(event, default=str)}\n\n"
            sent += 1
    finally:
        mgr.hub.unsubscribe(q)


@router.get("/events", response_class=Unbound, responses={
    200: {"content": {"text/event-stream": {"itemSchema": SSE_EVENT_SCHEMA}},
          "description": "server-sent events: `data: <JSON>` per event"},
    **AUTH, **error_responses(422)})
async def events(who: Viewer, mgr: ManagerDep,
                 limit: Annotated[int | None, Query(ge=1, le=100000)] = None,
                 ) -> StreamingResponse:
    """Server-sent events: run events as they come and the rig state at 2 Hz."""
    q = mgr.hub.subscribe()  # now: no event between the request and the first byte is lost
    return StreamingResponse(_stream(mgr, q, limit), media_type="text/event-stream")
