"""``bench rig check``: read a few seconds of rig time and report what every channel and node
does, in engineering units."""

from __future__ import annotations

from typing import Any

import numpy as np

from drivers.rig import RigConnection
from drivers.streams import CHANNELS, Block, Gap

__all__ = ["check_rig"]


def _read(rig: RigConnection, seconds: float) -> tuple[list[Block], list[Gap], int]:
    clock, streams = rig.clock, rig.streams
    blocks: list[Block] = []
    gaps: list[Gap] = []
    clock.advance(0)  # a real-time clock catches up with the rig's present
    streams.poll()  # whatever arrived before the window is not part of it
    k_start = clock.k
    end = k_start + clock.seconds(seconds)
    while clock.k < end:
        rig.health.feed()
        clock.advance(min(clock.step_n, end - clock.k))
        for item in streams.poll():
            (blocks if isinstance(item, Block) else gaps).append(item)
    # the window's last frames may still be on their way: read a little past its end, then
    # keep exactly [k_start, end) (data frames also run ahead of the 10 Hz CLOCK)
    rig.health.feed()
    clock.advance(clock.seconds(0.3))
    for item in streams.poll():
        (blocks if isinstance(item, Block) else gaps).append(item)
    k_end = end
    inside = []
    for b in blocks:
        lo, hi = max(k_start - b.k0, 0), min(k_end - b.k0, b.n)
        if hi > lo:
            inside.append(Block(b.k0 + lo, {k: v[lo:hi] for k, v in b.data.items()},
                                None if b.grip_raw is None else b.grip_raw[:, lo:hi]))
    gaps = [g for g in gaps if g.k0 < k_end and g.k0 + g.n > k_start]
    return inside, gaps, k_end - k_start


def check_rig(rig: RigConnection, seconds: float, *, tare: bool = False) -> dict[str, Any]:
    """Read ``seconds`` of rig time and summarise every channel and node (JSON-ready).

    With ``tare`` the grip load cell is first tared on 2 s of data (hand off the grip).
    """
    if tare:
        blocks, _, _ = _read(rig, 2.0)
        raw = [b.grip_raw for b in blocks if b.grip_raw is not None]
        if raw:
            rig.streams.set_grip_tare(np.hstack(raw).mean(axis=1))
    blocks, gaps, n_read = _read(rig, seconds)
    clock = rig.clock
    span_s = max(n_read / clock.fs_hz, 1e-9)
    channels: dict[str, Any] = {}
    for name, (unit, _) in CHANNELS.items():
        parts = [b.data[name] for b in blocks if name in b.data]
        values = np.concatenate(parts) if parts else np.zeros(0)
        lost = sum(g.n for g in gaps if set(CHANNELS[name][1]) & set(g.missing))
        stats = ({"mean": float(np.mean(values)), "std": float(np.std(values)),
                  "min": float(np.min(values)), "max": float(np.max(values))}
                 if values.size else {"mean": None, "std": None, "min": None, "max": None})
        channels[name] = {"unit": unit, "rate_hz": values.size / span_s, "lost_samples": lost,
                          **stats}
    nodes = {n: {"state": h.state, "error": h.error} for n, h in rig.layer.nodes().items()}
    s = rig.layer.safety
    safety = ({"estop": s.estop, "lever_locked": s.lever_locked,
               "shaker_attached": s.shaker_attached, "grip_contact": s.grip_contact}
              if s else None)
    p = rig.platform
    platform = ({"state": p.state, "armed": p.armed, "link_lost": p.link_lost(),
                 "heave_m": p.heave[0], **p.pose_status(), "events": p.events[-5:]}
                if p else None)
    shaker = rig.shaker.status()
    return {
        "rig_seconds": span_s,
        "channels": channels,
        "nodes": nodes,
        "safety": safety,
        "platform": platform,
        "shaker": shaker.__dict__ if shaker else None,
        "counters": dict(rig.layer.counters),
    }
