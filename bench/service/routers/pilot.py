"""The pilot's page, ``/pilot``: for a monitor in the cockpit, in a kiosk browser.

It needs a token with at least the ``display`` role (a viewer's works too), signed in once on
the page itself and kept in the same HttpOnly session cookie as the control room's.
``/pilot/stream`` sends the display's latest view as server-sent events (``event: pilot``)
as soon as the display makes one, at most every ``_MIN_PERIOD_S`` of wall time (a virtual-
time run makes them faster than a screen draws): each carries the display sample's index
``k`` and rig time, the lever's angle and the run's cue (:mod:`protocols.pilot_display`).
While a client is connected the display counts the page as seen. None of these routes is in
the API's OpenAPI document.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import HTMLResponse, StreamingResponse

from analysis import strict_json
from bench.service.auth import SESSION_COOKIE, Principal
from bench.service.deps import ManagerDep, TokensDep, require
from bench.service.page import render, sse
from protocols.pilot_display import LET_GO, PILOT_INSTRUCTIONS, PilotDisplay

__all__ = ["router"]

router = APIRouter(include_in_schema=False, default_response_class=HTMLResponse)

#: the page redraws at most this often (wall time): 60 Hz
_MIN_PERIOD_S = 1 / 60
#: how long the stream waits for a new view before it checks the connection again, s
_WAIT_S = 0.5

Display = require("display")


def _display(mgr: ManagerDep) -> PilotDisplay:
    display = mgr.session.display if mgr.session is not None else None
    if display is None:
        raise HTTPException(503, "the service has no pilot display (no rig session)")
    return display


@router.get("/pilot")
def pilot_page(request: Request, tokens: TokensDep) -> HTMLResponse:
    token = request.cookies.get(SESSION_COOKIE)
    who = tokens.authenticate(token) if token else None
    if who is None:
        return HTMLResponse(render("pilot_signin.html", error=request.query_params.get("e")))
    return HTMLResponse(render("pilot.html", instructions=[*PILOT_INSTRUCTIONS.values(),
                                                           LET_GO]))


async def _views(display: PilotDisplay, request: Request) -> AsyncIterator[str]:
    loop = asyncio.get_running_loop()
    with display.page_client():
        yield "retry: 1000\n\n"
        version, view = display.view()
        if view is not None:
            yield sse("pilot", strict_json.dumps(view))
        while not await request.is_disconnected():
            sent = loop.time()
            newer, view = await asyncio.to_thread(display.wait_newer, version, _WAIT_S)
            if newer == version or view is None:
                continue
            version = newer
            yield sse("pilot", strict_json.dumps(view))
            wait = _MIN_PERIOD_S - (loop.time() - sent)
            if wait > 0:
                await asyncio.sleep(wait)


@router.get("/pilot/stream", response_class=StreamingResponse)
async def pilot_stream(request: Request, who: Principal = Depends(Display),
                       display: PilotDisplay = Depends(_display)) -> StreamingResponse:
    return StreamingResponse(_views(display, request), media_type="text/event-stream",
                             headers={"Cache-Control": "no-store"})
