"""Benchmark: what the platform's six axes and the seat IMU cost a default (heave) campaign.

The same default campaign on a simulated rig with the seat IMU (node 8: two more CAN frames per
sample, decoded and filed by the host, metered for exposure; ATTITUDE telemetry; the other
axes' code paths, idle in heave) and on one without, alternately, ``--repeats`` times each, on
the transport the ``bench`` command uses (the rig in a process of its own). Prints each run's
wall time in probe units (``../shared/tools/probe.py``'s loop, timed before and after), the
ratio of each pair (target: ≤ 1.10, the IMU's extra cost at most 10 % of the campaign's wall
time) and whether the FRFs of the two rigs are identical (they must be: node 8 changes no
heave measurement).
Run: ``python -m benchmarks.six_axes [--averages 60] [--repeats 2]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from bench.session import open_session
from benchmarks.probe import probe_s
from protocols.campaign import run_campaign
from protocols.definition import TEST_NAMES, load_definition
from protocols.runner import TestRunner


def one(imu: bool, averages: int, out: str):
    """The default campaign on a rig with or without the seat IMU: (wall s, probe s, result)."""
    defs = {t: load_definition(t).with_acquisition(averages=averages) for t in TEST_NAMES}
    before = probe_s()
    t0 = time.perf_counter()
    with open_session(sim="fast", transport="process", imu=imu) as session:
        runner = TestRunner(session.rig, session.operator, out)
        result = run_campaign(runner, defs, {"code": "BENCH"})
    wall = time.perf_counter() - t0
    return wall, (before + probe_s()) / 2, result


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--averages", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    out = tempfile.mkdtemp(prefix="bdft-six-axes-")
    print(f"default campaign, {args.averages} averages, rig process; with and without the "
          "seat IMU, alternately")
    ratios, same = [], True
    for r in range(args.repeats):
        units = {}
        results = {}
        for imu in (True, False):
            wall, probe, result = one(imu, args.averages, f"{out}/{r}-{imu}")
            units[imu], results[imu] = wall / probe, result
            print(f"  run {r + 1}, {'with' if imu else 'without'} the IMU: {wall:.1f} s wall, "
                  f"{wall / probe:.1f} probe units (probe {probe:.3f} s)")
        ratios.append(units[True] / units[False])
        same &= all(np.array_equal(results[True].frfs[t].hv, results[False].frfs[t].hv)
                    for t in results[True].frfs)
        print(f"  with / without: {ratios[-1]:.3f}")
    print(f"with / without the seat IMU, median of {len(ratios)}: {np.median(ratios):.3f} "
          f"(target ≤ 1.10); FRFs identical: {same}")


if __name__ == "__main__":
    main()
