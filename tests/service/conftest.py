from __future__ import annotations

import threading
import time
from pathlib import Path

import httpx
import pytest
import uvicorn

from bench.service.api import create_app
from bench.service.auth import TokenStore
from bench.service.config import ServiceConfig
from tests.sim.host import free_port


class LiveServer:
    def __init__(self, tmp: Path, **config: object) -> None:
        self.tmp = tmp
        store = TokenStore(tmp / "tokens.json")
        self.tokens = {r: store.add(r) for r in ("viewer", "operator", "admin")}
        self.config = ServiceConfig(port=free_port(), data_dir=tmp / "data",
                                    tokens_file=tmp / "tokens.json", **config)
        self.app = create_app(self.config)
        self.server = uvicorn.Server(uvicorn.Config(self.app, host="127.0.0.1",
                                                    port=self.config.port, log_level="error"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.url = f"http://127.0.0.1:{self.config.port}"

    def start(self) -> LiveServer:
        self.thread.start()
        end = time.monotonic() + 30
        while not self.server.started:
            assert time.monotonic() < end, "server did not start"
            time.sleep(0.05)
        return self

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30)

    def client(self, role: str | None = "operator") -> httpx.Client:
        headers = {"Authorization": f"Bearer {self.tokens[role]}"} if role else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=30)

    @property
    def manager(self):
        return self.app.state.manager


@pytest.fixture
def live(tmp_path, database_url):
    """The service on a live server, its catalog on each engine (SQLite, PostgreSQL)."""
    server = LiveServer(tmp_path, database_url=database_url).start()
    yield server
    server.stop()
