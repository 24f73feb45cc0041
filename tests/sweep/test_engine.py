"""Sweeps on real dask clusters with real rig tasks: rows bit-identical serially, on one or
two LocalCluster process workers and on a separately started `dask scheduler` + `dask worker`;
a worker killed mid-sweep loses and duplicates nothing; --resume runs only the missing keys;
a wrong address fails within seconds."""

from __future__ import annotations

import json

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from bench.cli import app
from bench.sweep.design import SweepError, design, load_sweep
from bench.sweep.engine import connect, run_serially, run_sweep
from protocols.version import SOFTWARE_VERSION
from tests.sim.host import free_port

SWEEP = """name = "engine-test"
seed = 3
[grid]
averages = [2, 3]
[pilots]
seeds = [1, 2]
[run]
tests = ["b2fol"]
"""


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    path = tmp_path_factory.mktemp("sweep") / "sweep.toml"
    path.write_text(SWEEP)
    s = load_sweep(path)
    return s, design(s, str(path))


@pytest.fixture(scope="module")
def serial_sweep(sweep, tmp_path_factory) -> tuple[Path, list[dict]]:
    """The sweep run serially: its folder and its rows (the reference every path must
    equal)."""
    s, tasks = sweep
    out = tmp_path_factory.mktemp("serial")
    outcome = run_serially(s, tasks, out)
    assert not outcome.failed and len(outcome.done) == 4
    return out, pq.read_table(outcome.results).to_pylist()


@pytest.fixture(scope="module")
def serial_rows(serial_sweep) -> list[dict]:
    return serial_sweep[1]


def _cluster_rows(sweep, out, client):
    s, tasks = sweep
    try:
        outcome = run_sweep(s, tasks, out, client)
    finally:
        cluster = client.cluster
        client.close()
        if cluster is not None:
            cluster.close()
    assert not outcome.failed and len(outcome.done) == len(tasks)
    return pq.read_table(outcome.results).to_pylist()


@pytest.mark.parametrize("workers", [1, 2])
def test_rows_are_bit_identical_on_a_local_cluster(sweep, serial_rows, tmp_path, workers):
    rows = _cluster_rows(sweep, tmp_path, connect(n_workers=workers))
    assert rows == serial_rows  # every column, to the last bit
    assert {r["averages"] for r in rows} == {2, 3} and all(r["pilot_s"] > 0 for r in rows)


def test_rows_are_bit_identical_on_a_separately_started_scheduler_and_worker(
        sweep, serial_rows, tmp_path):
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", str(port),
                               "--dashboard-address", ":0", "--no-show"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
             "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1"],
            cwd=Path(__file__).resolve().parents[2], stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL))
        from distributed import Client

        end = time.monotonic() + 60
        while True:
            try:
                client = Client(address, timeout=2)
                break
            except OSError:
                assert time.monotonic() < end, "the scheduler did not start"
        client.wait_for_workers(1, timeout=60)
        assert _cluster_rows(sweep, tmp_path, client) == serial_rows
    finally:
        for p in reversed(procs):
            p.terminate()
            p.wait(timeout=30)


def test_a_worker_killed_mid_sweep_loses_and_duplicates_nothing(sweep, serial_rows, tmp_path):
    s, tasks = sweep
    client = connect(n_workers=2)
    killed, children = [], []

    def kill_one_worker(event, task, detail):
        if not killed:  # after the first row, kill a worker that is running a task
            busy = [w for w, ts in client.processing().items() if ts]
            pid = client.run(os.getpid, workers=busy[:1])
            for p in pid.values():
                children.extend(_children(p))  # what the kill could orphan
                os.kill(p, signal.SIGKILL)
                killed.append(p)

    try:
        outcome = run_sweep(s, tasks, tmp_path, client, on_event=kill_one_worker)
    finally:
        client.close()
        client.cluster.close() if client.cluster else None
    assert killed and not outcome.failed
    assert sorted(outcome.done) == sorted(t.key for t in tasks)  # each once
    assert pq.read_table(outcome.results).to_pylist() == serial_rows
    assert sorted(p.stem for p in (tmp_path / "rows").glob("*.json")) == sorted(
        t.key for t in tasks)
    # a task runs its rig in a thread of the worker: the killed worker had no rig process,
    # and so no shared-memory ring, to leave behind
    assert children == []


def _children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux /proc)."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(c) for c in (task / "children").read_text().split()]
    return out


def test_resume_runs_only_the_missing_keys(sweep, serial_rows, tmp_path):
    s, tasks = sweep
    first = run_serially(s, tasks[:2], tmp_path)  # an interrupted sweep: two rows filed
    assert len(first.done) == 2
    with pytest.raises(SweepError, match="--resume"):
        run_serially(s, tasks, tmp_path)
    again = run_serially(s, tasks, tmp_path, resume=True)
    assert sorted(again.done) == sorted(t.key for t in tasks[2:])
    assert sorted(again.skipped) == sorted(t.key for t in tasks[:2])
    assert pq.read_table(again.results).to_pylist() == serial_rows


def test_resume_runs_again_a_row_another_version_filed_and_clears_a_stale_failure(
        sweep, serial_rows, tmp_path):
    """A resume after the code changed: the row filed by another version is run again
    (results.parquet holds one version), the others are kept; a success clears the task's
    old failed/ entry."""
    s, tasks = sweep
    run_serially(s, tasks, tmp_path)
    old = tmp_path / "rows" / f"{tasks[0].key}.json"
    doc = json.loads(old.read_text())
    old.write_text(json.dumps({**doc, "software": "0.0.1"}))
    failed = tmp_path / "failed" / f"{tasks[0].key}.json"
    failed.parent.mkdir(exist_ok=True)
    failed.write_text(json.dumps({"key": tasks[0].key, "error": "from an earlier try"}))
    again = run_serially(s, tasks, tmp_path, resume=True)
    assert again.done == again.stale == [tasks[0].key]
    assert sorted(again.skipped) == sorted(t.key for t in tasks[1:])
    assert not failed.exists()
    table = pq.read_table(again.results).to_pylist()
    assert {r["software"] for r in table} == {SOFTWARE_VERSION} and table == serial_rows


def test_a_wrong_scheduler_address_fails_within_seconds_naming_it(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SWEEP)
    address = f"tcp://127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    r = CliRunner().invoke(app, ["sweep", "run", str(path), "--out", str(tmp_path / "o"),
                                 "--scheduler", address])
    assert time.monotonic() - t0 < 5.0
    assert r.exit_code == 2 and address in " ".join(r.output.split())
    assert not (tmp_path / "o").exists()


def test_the_report_names_the_least_pilot_time_meeting_the_target(serial_sweep):
    out = serial_rows_dir = serial_sweep[0]
    r = CliRunner().invoke(app, ["sweep", "report", str(out), "--target-db", "5"])
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    # two designs (2 and 3 averages), two pilots each: the shorter one meets ±5 dB
    assert "least pilot time within ±5 dB for 95 % of pilots: averages=2" in text
    assert "N = 2" in text
    page = (serial_rows_dir / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 1 and "Pareto" in page
    r = CliRunner().invoke(app, ["sweep", "report", str(out), "--target-db", "0.0001"])
    assert r.exit_code == 0 and "no design stays within" in r.output
