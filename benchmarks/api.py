"""Benchmark: API latency while a test runs on the real-time simulated rig, with and without
the control-room page open.

Requests ``GET /runs/{id}`` and ``GET /rig`` at 50 requests/s against a real uvicorn server on
127.0.0.1 — first with the rig idle, then while a short FDFT test (6 averages of 5 s, real
time) runs, then during a second such test with the page open in headless chromium (signed
in, following the live stream) — and prints p50/p99 of each, the p99 ratios against the run
without the page, and the samples each run lost (must be 0).
Run: ``python -m benchmarks.api`` (``--no-page`` skips the browser).
"""

from __future__ import annotations

import shutil
import socket
import statistics
import sys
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
    paths = ["/rig"]
    idle = _load(client, paths, 10.0)
    runs = {"no page": _busy(client, app, sid)}
    chromium = shutil.which("chromium")
    if "--no-page" not in sys.argv and chromium:
        with _page_open(chromium, f"http://127.0.0.1:{cfg.port}", token):
            runs["page open"] = _busy(client, app, sid)
    print("API latency at 50 requests/s, real uvicorn on 127.0.0.1, FDFT 6 × 5 s in real time")
    print(f"{'request':<16}{'phase':<12}{'p50 ms':>8}{'p99 ms':>8}{'p99 / no page':>15}")
    print(f"{'GET /rig':<16}{'idle':<12}{_pct(idle['/rig'], 50):>8.2f}{_pct(idle['/rig'], 99):>8.2f}")
    base = runs["no page"]["lat"]
    for phase, r in runs.items():
        for label, path in (("GET /rig", "/rig"), ("GET /runs/{id}", "run")):
            lat = r["lat"][path]
            ratio = _pct(lat, 99) / _pct(base[path], 99)
            print(f"{label:<16}{phase:<12}{_pct(lat, 50):>8.2f}{_pct(lat, 99):>8.2f}"
                  f"{ratio:>15.2f}")
        print(f"  run {r['id']} ({phase}): {r['state']} {r['reason']}; samples lost: "
              f"{r['lost']}")
    server.should_exit = True
    thread.join(timeout=30)


def _busy(client: httpx.Client, app, sid: int) -> dict:
    """Start a short real-time FDFT run and poll the API until it ends."""
    streams = app.state.manager.session.rig.streams
    lost0 = streams.lost_samples
    run_id = client.post("/runs", json={"test": "fdft", "subject_id": sid, "averages": 6,
                                        "record_s": 5.0}).json()["id"]
    paths = [f"/runs/{run_id}", "/rig"]
    lat = {p: [] for p in paths}
    while client.get(f"/runs/{run_id}").json()["state"] in ("queued", "running"):
        more = _load(client, paths, 2.0)
        for p in paths:
            lat[p] += more[p]
    run = client.get(f"/runs/{run_id}").json()
    return {"id": run_id, "state": run["state"], "reason": run["reason"],
            "lost": streams.lost_samples - lost0,
            "lat": {"/rig": lat["/rig"], "run": lat[f"/runs/{run_id}"]}}


class _page_open:
    """Headless chromium on the control room, signed in, for the duration of a ``with``."""

    def __init__(self, chromium: str, url: str, token: str) -> None:
        self.chromium, self.url, self.token = chromium, url, token

    def __enter__(self):
        from playwright.sync_api import sync_playwright

        self._pw = sync_playwright().start()
        self._browser = self._pw.chromium.launch(executable_path=self.chromium, args=[
            "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run"])
        page = self._browser.new_page(viewport={"width": 1920, "height": 1080})
        page.goto(self.url + "/")
        page.fill("input[name=token]", self.token)
        page.click("text=Sign in")
        page.wait_for_selector("#rig-estop")
        return page

    def __exit__(self, *exc) -> None:
        self._browser.close()
        self._pw.stop()


if __name__ == "__main__":
    main()
