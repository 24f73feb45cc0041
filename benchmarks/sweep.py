"""Sweep speed-up: the same eight real rig tasks (BDFT, 24 averages, ≈ 10 s each) on a
LocalCluster of one process worker, then of two, in the same run; and on two workers with the
simulated rig in a process of its own inside each worker instead of a thread.

    python -m benchmarks.sweep
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq

from bench.sweep.design import SweepFile, design
from bench.sweep.engine import connect, run_sweep

SWEEP = SweepFile.model_validate({
    "name": "speed-up", "grid": {"averages": [24]}, "pilots": {"seeds": list(range(1, 9))},
    "run": {"tests": ["bdft"]}})


def timed(workers: int, transport: str) -> tuple[float, list[dict]]:
    tasks = design(SWEEP)
    client = connect(n_workers=workers)
    client.wait_for_workers(workers)
    try:
        out = Path(tempfile.mkdtemp(prefix="bdft-sweep-bench-"))
        t0 = time.perf_counter()
        outcome = run_sweep(SWEEP, tasks, out, client, transport=transport)
        wall = time.perf_counter() - t0
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()
    assert not outcome.failed
    return wall, pq.read_table(outcome.results).to_pylist()


def main() -> None:
    one, rows1 = timed(1, "thread")
    two, rows2 = timed(2, "thread")
    two_p, rows3 = timed(2, "process")
    print(f"8 BDFT tasks: 1 worker {one:.1f} s, 2 workers {two:.1f} s → speed-up "
          f"{one / two:.2f}× (target ≥ 1.7×)")
    print(f"2 workers, rig in a process inside each worker: {two_p:.1f} s "
          f"({two / two_p:.2f}× the thread transport's speed)")
    print(f"rows identical across the three: {rows1 == rows2 == rows3}")


if __name__ == "__main__":
    main()
