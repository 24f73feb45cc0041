"""Every error the API gives has one layout, :class:`~bench.service.schemas.ErrorOut`:
``{"detail": "what", "errors": [{"loc": [...], "msg": "..."}]}``. Request bodies above
:data:`MAX_BODY_BYTES` are refused with 413 before they are parsed."""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import BaseRoute, Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from bench.service.manager import RunsApart
from bench.service.schemas import ErrorItem, ErrorOut

__all__ = ["MAX_BODY_BYTES", "BodyLimit", "error_response", "install_error_handlers"]

#: Largest request body accepted (the largest real one, a subject with notes, is ≈ 2 KB).
MAX_BODY_BYTES = 64 * 1024


class _BodyTooLarge(Exception):
    pass


def _too_large(limit: int) -> JSONResponse:
    return JSONResponse(status_code=413, content=ErrorOut(
        detail=f"request body larger than {limit} bytes",
        errors=[ErrorItem(loc=["body"], msg="too large")]).model_dump())


class BodyLimit:
    """ASGI middleware: 413 for a body above the limit, by Content-Length or as it streams."""

    def __init__(self, app: ASGIApp, limit: int = MAX_BODY_BYTES) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.limit):
            await _too_large(self.limit)(scope, receive, send)
            return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > self.limit:
                raise _BodyTooLarge
            return message

        try:
            await self.app(scope, limited, send)
        except _BodyTooLarge:
            await _too_large(self.limit)(scope, receive, send)


def error_response(status_code: int, detail: str, loc: list[str | int] | None = None,
                   headers: dict[str, str] | None = None) -> JSONResponse:
    errors = [ErrorItem(loc=loc, msg=detail)] if loc else []
    return JSONResponse(status_code=status_code, headers=headers,
                        content=ErrorOut(detail=detail, errors=errors).model_dump())


async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
    items = [ErrorItem(loc=[p if isinstance(p, int) else str(p) for p in e.get("loc", ())],
                       msg=str(e.get("msg", ""))) for e in exc.errors()]
    where = "; ".join(f"{'.'.join(map(str, i.loc))}: {i.msg}" for i in items)
    return JSONResponse(status_code=422, content=ErrorOut(
        detail=f"invalid request: {where}", errors=items).model_dump())


def _routes(routes: list[BaseRoute]) -> list[BaseRoute]:
    """Every route, those of included routers too (routers here have no path prefix)."""
    out: list[BaseRoute] = []
    for r in routes:
        included = getattr(r, "original_router", None)  # FastAPI keeps an included router whole
        out += _routes(included.routes) if included is not None else [r]
    return out


async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    if isinstance(exc.detail, list):  # [{"loc": …, "msg": …}]
        items = [ErrorItem(**d) for d in exc.detail]
        return JSONResponse(status_code=exc.status_code, headers=exc.headers,
                            content=ErrorOut(detail="; ".join(i.msg for i in items),
                                             errors=items).model_dump())
    headers = dict(exc.headers or {})
    if exc.status_code == 405:  # Allow: every method some route has for this path
        allowed = sorted({m for r in _routes(request.app.routes)
                          if getattr(r, "methods", None)
                          and r.matches(request.scope)[0] != Match.NONE
                          for m in r.methods} - {"HEAD"})
        headers["Allow"] = ", ".join(allowed)
    return error_response(exc.status_code, str(exc.detail), headers=headers or None)


async def _apart(request: Request, exc: RunsApart) -> JSONResponse:
    return error_response(409, str(exc))


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _invalid)
    app.add_exception_handler(StarletteHTTPException, _http)
    app.add_exception_handler(RunsApart, _apart)  # runs that cannot be combined: 409
