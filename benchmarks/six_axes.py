"""Benchmark: what the platform's six axes and the seat IMU cost a default (heave) campaign.

The same default campaign on a simulated rig with the seat IMU (node 8: two more CAN frames per
sample, decoded and filed by the host, metered for exposure; ATTITUDE telemetry; the other
axes' code paths, idle in heave) and on one without, alternately, ``--repeats`` times each, on
the transport the ``bench`` command uses (the rig in a process of its own). Prints each run's
wall time in probe units (``../shared/tools/probe.py``'s loop, timed before and after), the
ratio of each pair (target: ≤ 1.10, the IMU's extra cost at most 10 % of the campaign's wall
time) and whether the FRFs of the two rigs are identical (they must be: node 8 changes no
heave measurement). With ``--baseline DIR`` (a checkout of the commit before six axes, e.g.
``git worktree add /tmp/before-six-axes 0f9c73a``) the same campaign also runs on that code,
in a process of its own, on the same turns: the ratio of six axes with the IMU over it is the
whole extra cost (target ≤ 1.10).
Run: ``python -m benchmarks.six_axes [--averages 60] [--repeats 2] [--baseline DIR]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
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


#: the same campaign as :func:`one`, in another checkout (which may predate ``imu``)
_BASELINE = """
import json, sys, time
from bench.session import open_session
from benchmarks.probe import probe_s
from protocols.campaign import run_campaign
from protocols.definition import TEST_NAMES, load_definition
from protocols.runner import TestRunner
averages, out = int(sys.argv[1]), sys.argv[2]
defs = {t: load_definition(t).with_acquisition(averages=averages) for t in TEST_NAMES}
before = probe_s()
t0 = time.perf_counter()
with open_session(sim="fast", transport="process") as session:
    run_campaign(TestRunner(session.rig, session.operator, out), defs, {"code": "BENCH"})
wall = time.perf_counter() - t0
print(json.dumps({"wall": wall, "probe": (before + probe_s()) / 2}))
"""


def one_baseline(tree: str, averages: int, out: str) -> tuple[float, float]:
    """The campaign on the code in ``tree``: (wall s, probe s)."""
    done = subprocess.run([sys.executable, "-c", _BASELINE, str(averages), out], cwd=tree,
                          capture_output=True, text=True, check=True)
    doc = json.loads(done.stdout.strip().splitlines()[-1])
    return doc["wall"], doc["probe"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--averages", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--baseline", default=None,
                    help="a checkout of the code before six axes, run on the same turns")
    args = ap.parse_args()
    out = tempfile.mkdtemp(prefix="bdft-six-axes-")
    print(f"default campaign, {args.averages} averages, rig process; with and without the "
          "seat IMU, alternately")
    ratios, same, whole = [], True, []
    for r in range(args.repeats):
        units = {}
        results = {}
        if args.baseline:
            wall, probe = one_baseline(args.baseline, args.averages, f"{out}/{r}-before")
            units["before"] = wall / probe
            print(f"  run {r + 1}, before six axes: {wall:.1f} s wall, {wall / probe:.1f} probe "
                  f"units (probe {probe:.3f} s)")
        for imu in (True, False):
            wall, probe, result = one(imu, args.averages, f"{out}/{r}-{imu}")
            units[imu], results[imu] = wall / probe, result
            print(f"  run {r + 1}, {'with' if imu else 'without'} the IMU: {wall:.1f} s wall, "
                  f"{wall / probe:.1f} probe units (probe {probe:.3f} s)")
        ratios.append(units[True] / units[False])
        if args.baseline:
            whole.append(units[True] / units["before"])
            print(f"  six axes with the IMU / before: {whole[-1]:.3f}")
        same &= all(np.array_equal(results[True].frfs[t].hv, results[False].frfs[t].hv)
                    for t in results[True].frfs)
        print(f"  with / without: {ratios[-1]:.3f}")
    print(f"with / without the seat IMU, median of {len(ratios)}: {np.median(ratios):.3f} "
          f"(target ≤ 1.10); FRFs identical: {same}")
    if whole:
        print(f"six axes with the IMU / before six axes, median of {len(whole)}: "
              f"{np.median(whole):.3f} (target ≤ 1.10)")


if __name__ == "__main__":
    main()
