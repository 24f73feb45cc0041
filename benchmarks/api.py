"""Benchmark: API latency while a test runs on the real-time simulated rig.

Requests ``GET /runs/{id}`` and ``GET /rig`` at 50 requests/s against a real uvicorn server on
127.0.0.1 — first with the rig idle, then while a short test (6 averages of 5 s, real time)
runs — and prints p50/p99 of both, their ratio, and the samples the run lost (must be 0).
Run: ``python -m benchmarks.api``.
"""

from __future__ import annotations

import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path

import httpx
import uvicorn

from bench.service.api import create_app
from bench.service.auth import TokenStore
from bench.service.config import ServiceConfig
from bench.session import free_loopback_port


def _load(client: httpx.Client, paths: list[str], seconds: float, rate_hz: float = 50.0
          ) -> dict[str, list[float]]:
    lat: dict[str, list[float]] = {p: [] for p in paths}
    period = 1.0 / rate_hz
    t_next = time.perf_counter()
    end = t_next + seconds
    i = 0
    while time.perf_counter() < end:
        path = paths[i % len(paths)]
        t0 = time.perf_counter()
        r = client.get(path)
        lat[path].append(time.perf_counter() - t0)
        assert r.status_code == 200, r.text
        i += 1
        t_next += period
        time.sleep(max(0.0, t_next - time.perf_counter()))
    return lat


def _pct(values: list[float], q: float) -> float:
    return statistics.quantiles(values, n=100)[int(q) - 1] * 1e3


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bdft-api-bench-"))
    token = TokenStore(tmp / "tokens.json").add("operator")
    cfg = ServiceConfig(port=free_loopback_port(socket.SOCK_STREAM), data_dir=tmp / "data", tokens_file=tmp / "tokens.json",
                        sim="realtime")
    app = create_app(cfg)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=cfg.port,
                                           log_level="error"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)
    client = httpx.Client(base_url=f"http://127.0.0.1:{cfg.port}",
                          headers={"Authorization": f"Bearer {token}"}, timeout=10)
    sid = client.post("/subjects", json={"code": "B1", "sex": "female", "age_years": 26,
                                         "mass_kg": 53, "height_m": 1.72}).json()["id"]
    # an idle run row to poll: a finished short test
    paths = ["/rig"]
    idle = _load(client, paths, 10.0)
    run_id = client.post("/runs", json={"test": "cd", "subject_id": sid, "averages": 6,
                                        "record_s": 5.0}).json()["id"]
    paths_busy = [f"/runs/{run_id}", "/rig"]
    busy = _load(client, paths_busy, 20.0)
    idle_run = _load(client, [f"/runs/{run_id}"], 5.0)
    while client.get(f"/runs/{run_id}").json()["state"] in ("queued", "running"):
        busy_more = _load(client, paths_busy, 2.0)
        for p in paths_busy:
            busy[p] += busy_more[p]
    run = client.get(f"/runs/{run_id}").json()
    print("API latency at 50 requests/s, real uvicorn on 127.0.0.1")
    print(f"{'request':<22}{'idle p50 ms':>12}{'idle p99':>10}{'busy p50':>10}{'busy p99':>10}"
          f"{'p99 ratio':>11}")
    for p_idle, p_busy, label in ((idle["/rig"], busy["/rig"], "GET /rig"),
                                  (idle_run[f"/runs/{run_id}"], busy[f"/runs/{run_id}"],
                                   "GET /runs/{id}")):
        print(f"{label:<22}{_pct(p_idle, 50):>12.2f}{_pct(p_idle, 99):>10.2f}"
              f"{_pct(p_busy, 50):>10.2f}{_pct(p_busy, 99):>10.2f}"
              f"{_pct(p_busy, 99) / _pct(p_idle, 99):>11.2f}")
    lost = app.state.manager.session.rig.streams.lost_samples
    print(f"run {run_id}: {run['state']} {run['reason']}; samples lost: {lost}")
    server.should_exit = True
    thread.join(timeout=30)


if __name__ == "__main__":
    main()
