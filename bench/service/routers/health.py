"""``GET /health``: the service is up, and its version."""

from __future__ import annotations

from fastapi import APIRouter

from bench.service.schemas import Health
from protocols.version import SOFTWARE_VERSION

router = APIRouter(tags=["health"])


@router.get("/health")
def health() -> Health:
    return Health(status="ok", version=SOFTWARE_VERSION)
