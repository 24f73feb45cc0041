"""FastAPI dependencies of every router: who makes the request, and the service's parts.

The parts live on ``app.state`` (set by :func:`bench.service.api.create_app`): the run manager,
the catalog, the token store and the operator actions. A request proves who it is with a
bearer token, or from the control-room page with the session cookie (then a request that
changes something must also carry htmx's ``HX-Request`` header, which another site's form
cannot send).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from bench.service.actions import Actions
from bench.service.auth import SESSION_COOKIE, Principal, TokenStore, may
from bench.catalog import Catalog
from bench.service.manager import RunManager

__all__ = ["ActionsDep", "CatalogDep", "ManagerDep", "Operator", "TokensDep", "Viewer",
           "require"]

bearer = HTTPBearer(auto_error=False)


def _manager(request: Request) -> RunManager:
    return request.app.state.manager


def _catalog(request: Request) -> Catalog:
    return request.app.state.catalog


def _tokens(request: Request) -> TokenStore:
    return request.app.state.tokens


def _actions(request: Request) -> Actions:
    return request.app.state.actions


ManagerDep = Annotated[RunManager, Depends(_manager)]
CatalogDep = Annotated[Catalog, Depends(_catalog)]
TokensDep = Annotated[TokenStore, Depends(_tokens)]
ActionsDep = Annotated[Actions, Depends(_actions)]


def _token(request: Request, cred: HTTPAuthorizationCredentials | None) -> str | None:
    if cred is not None and cred.scheme.lower() == "bearer":
        return cred.credentials
    token = request.cookies.get(SESSION_COOKIE)  # the page signs in once and holds a cookie
    if token and request.method not in ("GET", "HEAD") and \
            request.headers.get("HX-Request") != "true":
        raise HTTPException(status.HTTP_403_FORBIDDEN,
                            "a page action must come from the page (HX-Request)")
    return token


def require(min_role: str) -> Callable[..., Principal]:
    """A dependency that authenticates the request and refuses a role below ``min_role``."""
    def check(request: Request, tokens: TokensDep,
              cred: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
              ) -> Principal:
        token = _token(request, cred)
        if not token:
            raise HTTPException(status.HTTP_401_UNAUTHORIZED, "a bearer token is required",
                                headers={"WWW-Authenticate": "Bearer"})
        who = tokens.authenticate(token)
        if who is None:
            raise HTTPException(status.HTTP_401_UNAUTHORIZED, "unknown token",
                                headers={"WWW-Authenticate": "Bearer"})
        if not may(who.role, min_role):
            raise HTTPException(status.HTTP_403_FORBIDDEN,
                                f"role {who.role} may not do this (needs {min_role})")
        return who
    return check


Viewer = Annotated[Principal, Depends(require("viewer"))]
Operator = Annotated[Principal, Depends(require("operator"))]
