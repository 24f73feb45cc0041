"""Benchmark: what the pilot's display costs a campaign in virtual time.

The default campaign (separate protocol, 60 averages, the rig in a process of its own) runs
without a display and with one streaming lidia's rpctask datagrams to a UDP socket on loopback
(bound and never read: the kernel drops what overflows its buffer, so the sender's cost is
what is measured), in the order off, on, on, off, off, on. It prints each campaign's wall
time in probe units (``../shared/tools/probe.py``'s loop, timed before and after), the
datagrams sent per second of rig time, the ratio of the wall times with and without, in probe
units (target ≤ 1.02; the median of each, and their fastest, this machine's swings being
several per cent from one campaign to the next), and whether every FRF is identical to the bit
with and without the display.
Run: ``python -m benchmarks.pilot_display [--averages 60]``.
"""

from __future__ import annotations

import argparse
import socket
import tempfile
import time

import numpy as np

from bench.session import open_session
from benchmarks.probe import probe_s
from protocols.campaign import run_campaign
from protocols.definition import TEST_NAMES, load_definition
from protocols.runner import TestRunner


def campaign(averages: int, out: str, udp: str | None):
    """The default campaign with (``udp``) or without a display: (wall s, rig s, datagrams
    sent, result)."""
    defs = {t: load_definition(t).with_acquisition(averages=averages) for t in TEST_NAMES}
    t0 = time.perf_counter()
    with open_session(sim="fast", transport="process") as session:
        display = session.open_display(udp) if udp else None
        runner = TestRunner(session.rig, session.operator, out, display=display)
        result = run_campaign(runner, defs, {"code": "BENCH"})
        rig_s = session.rig.clock.k / session.rig.clock.fs_hz
        sent = display.udp.sent if display is not None else 0
    return time.perf_counter() - t0, rig_s, sent, result


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--averages", type=int, default=60)
    args = ap.parse_args()
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    udp = f"udp://127.0.0.1:{sink.getsockname()[1]}"
    units: dict[bool, list[float]] = {False: [], True: []}
    results = {}
    for with_display in (False, True, True, False, False, True):
        out = tempfile.mkdtemp(prefix="bdft-display-")
        before = probe_s()
        wall, rig_s, sent, result = campaign(args.averages, out, udp if with_display else None)
        probe = (before + probe_s()) / 2
        units[with_display].append(wall / probe)
        results[with_display] = result
        print(f"display {'on ' if with_display else 'off'}: {rig_s:.0f} s of rig time in "
              f"{wall:.1f} s wall = {wall / probe:.1f} probe units (probe {probe:.3f} s)"
              + (f", {sent} datagrams ({sent / rig_s:.1f} per rig second)" if sent else ""))
    sink.close()
    median = np.median(units[True]) / np.median(units[False])
    fastest = min(units[True]) / min(units[False])
    off, on = results[False], results[True]
    same = all(np.array_equal(off.frfs[t].hv, on.frfs[t].hv) for t in off.frfs)
    print(f"probe units with display / without: median {median:.3f}, fastest {fastest:.3f} "
          f"(target ≤ 1.02); FRFs identical: {same}")


if __name__ == "__main__":
    main()
