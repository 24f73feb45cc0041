"""Benchmark: wall time of the default campaign in virtual time, against its rig time.

The default campaign is 4 tests × 60 averages × 10 s = 2 400 s of acquisition, plus tare,
ramp, convergence and ramp-down. Prints rig seconds, wall seconds, their ratio (target
≤ 1/40), the peak resident memory, and the reconstruction errors per band.
Run: ``python -m benchmarks.campaign [--averages 60] [--out out-bench]``.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time

from bench.session import open_session
from protocols.campaign import run_campaign
from protocols.definition import TEST_NAMES, load_definition
from protocols.runner import TestRunner


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--averages", type=int, default=60)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="bdft-campaign-")
    defs = {t: load_definition(t).with_acquisition(averages=args.averages) for t in TEST_NAMES}
    t0 = time.perf_counter()
    with open_session(sim="fast") as session:
        runner = TestRunner(session.rig, session.operator, out)
        result = run_campaign(runner, defs, {"code": "BENCH"})
        rig_s = session.rig.clock.k / session.rig.clock.fs_hz
    wall = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"default campaign, {args.averages} averages × 10 s per test, virtual time")
    print(f"{'rig time':<28}{rig_s:>10.0f} s")
    print(f"{'wall time':<28}{wall:>10.1f} s")
    print(f"{'wall / rig':<28}{wall / rig_s:>10.4f}   (1/{rig_s / wall:.1f}; target ≤ 1/40)")
    print(f"{'peak resident memory':<28}{peak_mb:>10.0f} MB")
    for name, b in result.comparison.bands.items():
        print(f"  {name:<12} max {b.max_abs_mag_db:.3f} dB, rms {b.rms_mag_db:.3f} dB, "
              f"max {b.max_abs_phase_deg:.2f}°, rms {b.rms_phase_deg:.2f}°")


if __name__ == "__main__":
    main()
