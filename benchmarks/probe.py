"""The shared yardstick of this machine's speed (``../shared/tools/probe.py``'s loop, run here):
divide a wall time by it, timed just before and after, for *probe units*."""

from __future__ import annotations

import time

__all__ = ["probe_s"]


def probe_s() -> float:
    """The seconds the shared probe's fixed loop takes now."""
    t = time.perf_counter()
    s = 0
    for i in range(3_000_000):
        s += i * i % 7
    return time.perf_counter() - t
