"""Shared helpers: synthetic linear systems with exactly known FRFs, shorter test frames."""

from __future__ import annotations

import time

import can
import numpy as np
import pytest
from scipy import signal

from protocols.definition import TestDefinition

FS_HZ = 512.0

#: The modules that take longest (seconds on two workers, 2026-12-17), collected first: the
#: README's test command hands out whole modules (``--dist loadfile``, so a module's fixture
#: runs once), and longest first the two workers end close together. Order only, no outcome.
SLOWEST_MODULES = (
    "tests/study/test_study.py",  # 135 (a whole 3-pilot study)
    "tests/protocols/test_record_lengths.py",  # 53
    "tests/ui/test_pilot_page.py",  # 53, real time
    "tests/ui/test_page.py",  # 41
    "tests/service/test_api.py",  # 39
    "tests/protocols/test_combined.py",  # 33
    "tests/protocols/test_engine.py",  # 32
    "tests/protocols/test_multisine_runs.py",  # 32
    "tests/sim/test_rig_process.py",  # 29
    "tests/service/test_contract.py",  # 28
    "tests/protocols/test_platform_stream.py",  # 24, real time
    "tests/protocols/test_runner.py",  # 23
    "tests/sim/test_physics_truth.py",  # 20
    "tests/protocols/test_campaign.py",  # 20
    "tests/drivers/test_rig_check.py",  # 11
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {module: i for i, module in enumerate(SLOWEST_MODULES)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))


class QuietBus(can.BusABC):
    """A bus on which nothing arrives: tests feed a :class:`~drivers.can_layer.CanLayer`
    frame arrays themselves (``_ingest_array``)."""

    def __init__(self) -> None:
        super().__init__(channel="quiet")

    def _recv_internal(self, timeout):
        time.sleep(min(timeout or 0.0, 0.01))
        return None, False

    def send(self, msg, timeout=None) -> None:
        pass


def short_frames(d: TestDefinition, seconds: float = 5.0) -> TestDefinition:
    """The same test with records and every control frame ``seconds`` long: it converges and
    reaches acquisition in fewer rig seconds (what the test checks does not depend on them)."""
    doc = d.model_dump()
    doc["acquisition"]["record_s"] = seconds
    for part in (doc, doc["second"] or {}):
        if "control" in part:
            part["control"]["frame_s"] = seconds
    return TestDefinition.model_validate(doc)


def second_order_ba(f0_hz: float = 3.0, zeta: float = 0.2, fs_hz: float = FS_HZ):
    """Bilinear discretisation of ω²/(s² + 2ζωs + ω²) as (b, a); its freqz is the exact FRF."""
    w0 = 2 * np.pi * f0_hz
    wd = w0 * np.sqrt(1 - zeta**2)
    poles = [complex(-zeta * w0, wd), complex(-zeta * w0, -wd)]
    z, p, k = signal.bilinear_zpk([], poles, w0**2, fs=fs_hz)
    b, a = signal.zpk2tf(z, p, k)
    return np.real(b), np.real(a)


def exact_response(b, a, freq_hz, fs_hz: float = FS_HZ):
    return signal.freqz(b, a, worN=np.asarray(freq_hz), fs=fs_hz)[1]


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def pg_server():
    """One throw-away PostgreSQL server per test process (tests/pg_server.py); a machine
    without PostgreSQL fails here, it does not skip."""
    from tests.pg_server import PgServer

    server = PgServer().start()
    yield server
    server.stop()


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request, tmp_path):
    """A new, empty catalog database on each engine."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'catalog.sqlite'}"
    return request.getfixturevalue("pg_server").new_database()
