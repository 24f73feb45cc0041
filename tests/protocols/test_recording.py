"""The recorder on its own: what it writes is what the standard MCAP reader gives back."""

from __future__ import annotations

import math

import numpy as np
from mcap.reader import make_reader

from analysis import strict_json
from protocols.recording import RunRecorder


def _messages(path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            out.setdefault(channel.topic, []).append(strict_json.loads(message.data))
    return out


def test_non_finite_samples_and_values_are_null_in_place(tmp_path):
    """A NaN in a block, in a flat message or nested in a list is written as null in its
    place (strict JSON, which every reader parses; numpy reads it back as NaN), never
    dropped, and the order of the calls is the order in the file."""
    rec = RunRecorder(tmp_path / "r.mcap", 512.0, hand_over_s=0.0)
    rec.block(0, {"theta_cd": np.array([0.1, np.nan, 0.3]), "drive_voltage": np.ones(3)})
    rec.block(3, {"theta_cd": np.array([0.4, 0.5, 0.6]), "drive_voltage": np.zeros(3)})
    rec.write("/platform", 6, {"k": 6, "state": "parked", "heave_m": math.nan,
                               "heave_vel_m_s": 0.0, "accel_m_s2": None})
    rec.write("/frf", 6, {"freq_hz": [0.1, 0.2], "hv": [1.0, math.nan]})
    rec.close()
    got = _messages(tmp_path / "r.mcap")
    blocks = got["/raw/block"]
    assert [b["k0"] for b in blocks] == [0, 3]
    assert blocks[0]["channels"]["theta_cd"] == [0.1, None, 0.3]
    assert np.isnan(np.asarray(blocks[0]["channels"]["theta_cd"], dtype=float)[1])
    assert blocks[1]["channels"]["theta_cd"] == [0.4, 0.5, 0.6]
    means = got["/plot/means"]
    assert means[0]["theta_cd"] is None and means[0]["drive_voltage"] == 1.0
    assert means[1]["theta_cd"] == 0.5
    assert got["/platform"][0]["heave_m"] is None
    assert got["/frf"][0]["hv"] == [1.0, None]
