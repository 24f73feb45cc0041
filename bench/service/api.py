"""The REST API for the lab control room (FastAPI; OpenAPI at ``/openapi.json``), assembled
from one router per resource (:mod:`bench.service.routers`).

Roles: viewers read, operators create subjects, run, confirm and abort; ``POST /estop`` needs
only a valid token and never waits behind anything. Every route declares in the OpenAPI
document what it really returns: its response model, each error status (all with the one
:class:`~bench.service.schemas.ErrorOut` layout) and the media type of streams and files.
Request bodies above :data:`~bench.service.errors.MAX_BODY_BYTES` are refused with 413 before
they are parsed. Every action that changes something is recorded with the token's public id
and role.
"""

from __future__ import annotations

import asyncio
import logging
from contextlib import asynccontextmanager
from importlib import resources

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from bench.service.actions import Actions
from bench.service.auth import TokenStore
from bench.catalog import Catalog
from bench.catalog.store import head_revision
from bench.service.config import ServiceConfig
from bench.service.errors import MAX_BODY_BYTES, BodyLimit, install_error_handlers
from bench.service.manager import RunManager
from bench.service.responses import StrictJSONResponse
from bench.service.predictions import PredictionStore
from bench.service.routers import (events, health, page, pilot, predictions, rig, runs,
                                   studies, subjects)
from bench.study.design import load_studies
from protocols.version import SOFTWARE_VERSION

__all__ = ["create_app"]

log = logging.getLogger(__name__)


def create_app(config: ServiceConfig, *, manager: RunManager | None = None) -> FastAPI:
    """The service: its parts on ``app.state``, the routers, the error layout, the page."""
    config.data_dir.mkdir(parents=True, exist_ok=True)
    # the one place that upgrades an older catalog, and says so (bench catalog migrate too)
    catalog = Catalog(config.db_url, migrate=True) if manager is None else manager.catalog
    if catalog.migrated_from not in ("", head_revision()):
        log.warning("catalog %s: schema migrated from revision %s to %s", config.db_url,
                    catalog.migrated_from, head_revision())
    mgr = manager or RunManager(config, catalog)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        await asyncio.to_thread(mgr.start)
        yield
        await asyncio.to_thread(mgr.stop)

    app = FastAPI(title="bdft-bench", version=SOFTWARE_VERSION, lifespan=lifespan,
                  default_response_class=StrictJSONResponse)
    app.add_middleware(BodyLimit, limit=MAX_BODY_BYTES)
    app.state.manager, app.state.catalog = mgr, catalog
    app.state.tokens = TokenStore(config.tokens_file)
    app.state.actions = Actions(catalog, mgr, load_studies(config.studies))
    app.state.predictions = PredictionStore(config.data_dir / "predictions", app.state.actions)
    install_error_handlers(app)
    for module in (health, rig, subjects, studies, runs, predictions, events, page, pilot):
        app.include_router(module.router)
    static = resources.files("bench.service") / "static"
    app.mount("/static", StaticFiles(directory=str(static)), name="static")
    return app
