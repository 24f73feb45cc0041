"""A service killed mid-run: on restart the run is interrupted, its recording readable and the
seat vibration it recorded filed as the subject's exposure."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import httpx
from mcap.reader import make_reader

from bench.service.auth import TokenStore
from protocols.recording import recover
from tests.sim.host import free_port

SUBJECT = {"code": "K1", "sex": "male", "age_years": 40, "mass_kg": 80, "height_m": 1.8}


def _serve(tmp, port):
    return subprocess.Popen(
        [sys.executable, "-m", "bench.cli", "serve", "--port", str(port), "--data",
         str(tmp / "data"), "--tokens", str(tmp / "tokens.json")],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ})


def _wait_up(url, proc):
    end = time.monotonic() + 30
    while time.monotonic() < end:
        assert proc.poll() is None, proc.stderr.read().decode()
        try:
            if httpx.get(f"{url}/health", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            time.sleep(0.2)
    raise AssertionError("service did not come up")


def _blocks_on_disk(path, scratch) -> int:
    """/raw/block messages a recovery of ``path`` as it is now would save."""
    if not path.exists() or path.stat().st_size == 0:
        return 0
    try:
        fixed, _ = recover(path, scratch)
    except ValueError:  # not even the header yet
        return 0
    with open(fixed, "rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages(topics=["/raw/block"]))


def test_kill_and_restart_marks_the_run_interrupted(tmp_path):
    token = TokenStore(tmp_path / "tokens.json").add("operator")
    headers = {"Authorization": f"Bearer {token}"}
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = _serve(tmp_path, port)
    try:
        _wait_up(url, proc)
        sid = httpx.post(f"{url}/subjects", json=SUBJECT, headers=headers).json()["id"]
        run_id = httpx.post(f"{url}/runs", json={"test": "bdft", "subject_id": sid,
                                                 "averages": 60}, headers=headers).json()["id"]
        end = time.monotonic() + 60
        while httpx.get(f"{url}/runs/{run_id}", headers=headers).json()["progress"].get(
                "state") not in ("converging", "acquiring"):
            assert time.monotonic() < end
            time.sleep(0.2)
        # until what is on disk already holds more than 20 blocks (the recorder flushes
        # periodically): that much must survive the kill
        on_disk = tmp_path / "data" / f"run-{run_id}-bdft.mcap"
        while _blocks_on_disk(on_disk, tmp_path / "probe.mcap") <= 20:
            assert time.monotonic() < end, "no data reached the disk"
            time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    proc = _serve(tmp_path, port)
    try:
        _wait_up(url, proc)
        run = httpx.get(f"{url}/runs/{run_id}", headers=headers).json()
        assert run["state"] == "interrupted" and "interrupted" in run["reason"]
        rec = httpx.get(f"{url}/runs/{run_id}/recording", headers=headers)
        assert rec.status_code == 200
        path = tmp_path / "after.mcap"
        path.write_bytes(rec.content)
        with open(path, "rb") as f:
            n = sum(1 for _ in make_reader(f).iter_messages(topics=["/raw/block"]))
        assert n > 20
        today = httpx.get(f"{url}/subjects/{sid}/exposure", headers=headers).json()
        assert today["runs"] == 1 and today["a8_m_s2"] > 0, today
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
