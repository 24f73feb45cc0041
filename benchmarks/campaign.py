"""Benchmark: wall time of the default campaign in virtual time, against its rig time.

The default campaign is 4 tests × 60 averages × 10 s = 2 400 s of acquisition, plus tare,
ramp, convergence and ramp-down. For each transport of the simulated rig (in a thread of this
process on the in-process bus; in a process of its own over shared-memory rings) it prints
rig seconds, wall seconds, their ratio, the CPU seconds of all processes (of the host and of
the rig process apart, and the share of the wall time each was busy), the peak resident memory
(this process plus the largest child), the reconstruction errors per band, and at the end the
wall-time ratio of the transports, the most it could be on this machine's cores for the CPU
each used (and with the busier process's CPU on one core: its interpreter lock), and whether
their numbers are identical. First, a CD test end to end on each
transport: ``bench run cd`` from interpreter start to exit, against the rig time its recording
spans (no platform traffic but telemetry; target ≥ 100× real time).
Wall times are also given in probe units (``../shared/tools/probe.py``'s loop, timed before
and after each campaign), which cancel this shared machine's ×2–3 swings.
Run: ``python -m benchmarks.campaign [--averages 60] [--transports thread,process] [--no-cd]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from bench.session import open_session
from benchmarks.probe import probe_s
from protocols.campaign import run_campaign
from protocols.definition import TEST_NAMES, load_definition
from protocols.runner import TestRunner


def _cpu_s() -> tuple[float, float]:
    """User and system CPU of this process, and of its children that have ended, s."""
    return tuple(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                   resource.getrusage(resource.RUSAGE_CHILDREN)))


def cd_end_to_end(transport: str, out: str) -> tuple[float, float]:
    """``bench run cd`` (60 averages) in a fresh interpreter: (wall s, rig s), the rig time
    read back from the recording's last message."""
    Path(out).mkdir(parents=True)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "bench.cli", "run", "cd", "--yes",
                    "--sim-transport", transport, "--out", out],
                   check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    (recording,) = Path(out).glob("*.mcap")
    with recording.open("rb") as f:
        statistics = make_reader(f).get_summary().statistics
    return wall, statistics.message_end_time / 1e9


def one(transport: str, averages: int, out: str):
    """The default campaign on one transport: (wall s, (host CPU s, rig process CPU s), rig s,
    peak MB, result). The peak is this process's so far plus the largest child's: run the
    process transport first."""
    defs = {t: load_definition(t).with_acquisition(averages=averages) for t in TEST_NAMES}
    cpu0 = _cpu_s()
    t0 = time.perf_counter()
    with open_session(sim="fast", transport=transport) as session:
        runner = TestRunner(session.rig, session.operator, out)
        result = run_campaign(runner, defs, {"code": "BENCH"})
        rig_s = session.rig.clock.k / session.rig.clock.fs_hz
    wall = time.perf_counter() - t0
    # the rig process has been waited for when the session closed
    cpu = tuple(b - a for a, b in zip(cpu0, _cpu_s()))
    peak_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
               + resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024
    return wall, cpu, rig_s, peak_mb, result


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--averages", type=int, default=60)
    ap.add_argument("--transports", default="process,thread")
    ap.add_argument("--out", default=None)
    ap.add_argument("--no-cd", action="store_true", help="skip the CD test end to end")
    args = ap.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="bdft-campaign-")
    if not args.no_cd:
        cd_walls = {}
        for transport in args.transports.split(","):
            wall, rig_s = cd_end_to_end(transport, f"{out}/cd-{transport}")
            cd_walls[transport] = wall
            print(f"CD end to end, rig {transport}: {rig_s:.0f} s of rig time in {wall:.1f} s "
                  f"wall ({rig_s / wall:.1f}× real time; target ≥ 100×)")
        if set(cd_walls) == {"thread", "process"}:
            print(f"  wall thread / wall process: {cd_walls['thread'] / cd_walls['process']:.2f}")
    print(f"default campaign, {args.averages} averages × 10 s per test, virtual time")
    walls, cpus, results = {}, {}, {}
    for transport in args.transports.split(","):
        before = probe_s()
        wall, cpu, rig_s, peak_mb, result = one(transport, args.averages, f"{out}/{transport}")
        probe = (before + probe_s()) / 2
        walls[transport], cpus[transport], results[transport] = wall, cpu, result
        print(f"rig {transport}: {rig_s:.0f} s of rig time in {wall:.1f} s wall "
              f"({rig_s / wall:.1f}× real time; {wall / probe:.1f} probe units, the probe "
              f"{probe:.3f} s; target ≤ 40), {sum(cpu):.1f} CPU s "
              f"({sum(cpu) / wall:.2f} cores), peak resident {peak_mb:.0f} MB")
        if cpu[1]:
            print(f"  host process {cpu[0]:.1f} CPU s ({cpu[0] / wall:.0%} of the wall time), "
                  f"rig process {cpu[1]:.1f} CPU s ({cpu[1] / wall:.0%})")
        for name, b in result.comparison.bands.items():
            print(f"  {name:<12} max {b.max_abs_mag_db:.3f} dB, rms {b.rms_mag_db:.3f} dB, "
                  f"max {b.max_abs_phase_deg:.2f}°, rms {b.rms_phase_deg:.2f}°")
    if set(walls) == {"thread", "process"}:
        ra, rb = results["thread"], results["process"]
        same = all(np.array_equal(ra.frfs[t].hv, rb.frfs[t].hv) for t in ra.frfs)
        # the process transport spends its CPU on at most this many cores at once; and its
        # wall time is at least the busier process's CPU time, less what that process ran on
        # a core of its own beside its main thread (the recorder's compression, numpy)
        cores = len(os.sched_getaffinity(0))
        host_cpu_s, rig_cpu_s = cpus["process"]
        print(f"wall thread / wall process: {walls['thread'] / walls['process']:.2f} "
              f"(target ≥ 2; at most {walls['thread'] * cores / sum(cpus['process']):.2f} with "
              f"{sum(cpus['process']):.0f} CPU s on {cores} cores, "
              f"≈ {walls['thread'] / max(host_cpu_s, rig_cpu_s):.2f} with the busier process's "
              f"{max(host_cpu_s, rig_cpu_s):.0f} CPU s on one); FRFs identical: {same}")


if __name__ == "__main__":
    main()
