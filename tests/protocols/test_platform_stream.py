"""The platform's setpoint stream in real time: arrivals evenly spread (rig-icd.md §6)."""

from __future__ import annotations

import numpy as np
import pytest

from bench.session import open_session
from protocols.definition import load_definition
from protocols.runner import TestRunner
from sim_hw.platform import arrival_gaps_s
from tests.conftest import short_frames


@pytest.mark.parametrize("axis", ["heave", "pitch", "heave,pitch"])
def test_realtime_bdft_is_never_parked_and_setpoints_arrive_evenly(tmp_path, axis):
    """A real-time BDFT run (≈ 25 s: 2.5 s control frames and records, the rig in a process of
    its own) on a platform whose watchdog counts arrivals: it completes, and the gaps between
    arrivals stay ≤ 50 ms (largest) and ≤ 25 ms (p99). Along pitch every setpoint is §6.1's
    pair, the attitude first: the platform saw none without its attitude; and so in two
    axes at once (each on its interleaved multisine lines)."""
    with open_session(sim="realtime", seed=2, transport="process") as s:
        d = short_frames(load_definition("bdft").with_acquisition(averages=2), 2.5)
        if "," in axis:  # several axes: a multisine, each axis on its own lines
            d = d.with_excitation(signal="multisine")
        result = TestRunner(s.rig, s.operator, tmp_path, seed=1).run(
            d.with_axes(axis.split(",")), {"code": "S01"}, "rt")
        arrivals = np.array(s.sim.rig.get("platform.arrivals_k"))  # from the rig's process
        texts = list(s.sim.rig.get("platform.statustexts"))
        attitudes, unpaired = (s.sim.rig.get(f"platform.{n}") for n in ("attitudes",
                                                                        "unpaired"))
    assert result.state == "done", (result.reason, texts)
    assert unpaired == 0 and (attitudes > 1000 if axis != "heave" else attitudes == 0)
    assert not any("stall" in t for t in texts), texts
    gaps = arrival_gaps_s(arrivals, 512.0)
    print(f"\nsetpoint arrivals {gaps['arrivals']}: largest gap {gaps['max_gap_ms']:.1f} ms, "
          f"p99 {gaps['p99_gap_ms']:.1f} ms")
    span_s = (arrivals[-1] - arrivals[0]) / 512.0
    assert gaps["arrivals"] >= 100 * span_s  # ≥ 100 Hz over the whole stream
    assert gaps["max_gap_ms"] <= 50.0
    assert gaps["p99_gap_ms"] <= 25.0
