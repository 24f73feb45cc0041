"""The simulated rig against rig-icd.md, read with an independent struct-level client."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from sim_hw.rig import SimRigConfig
from tests.sim.host import (
    FS,
    ID_ACC,
    ID_BUF,
    ID_CLOCK,
    ID_ENC,
    ID_FORCE,
    ID_FT6A,
    ID_FT6B,
    ID_MON,
    ID_SAFETY,
)

GRIP_C = np.array([
    [0.0200, 0.0003, -0.0002, 0.0, 0.0, 0.0],
    [-0.0004, 0.0200, 0.0003, 0.0, 0.0, 0.0],
    [0.0002, -0.0001, 0.0400, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0020, 0.00004, 0.0],
    [0.0, 0.0, 0.0, -0.00003, 0.0020, 0.00002],
    [0.0, 0.0, 0.0, 0.0, 0.00001, 0.0020],
])


def test_nothing_moves_without_a_grant(make_sim):
    sim, host = make_sim()
    assert host.bus.recv(0.3) is None
    assert sim.rig.k == 0


@pytest.mark.parametrize("imu", [True, False], ids=["seat-imu", "no-seat-imu"])
def test_one_second_grant_gives_exactly_the_due_frames(make_sim, imu):
    sim, host = make_sim(SimRigConfig(imu=imu))
    host.grant(512, span=512)
    counts = {aid: len(v) for aid, v in host.frames.items()}
    # triplets k0 = 0, 3, …, 509 (sample k0+2 < 512), one frame per sample for the others
    assert counts[ID_ENC] == counts[ID_FORCE] == counts[ID_ACC] == 170
    assert counts[ID_FT6A] == counts[ID_FT6B] == counts[ID_MON] == 512
    assert counts[ID_CLOCK] == 10 + 1  # 10 Hz plus the CLOCK closing the grant
    assert counts[ID_SAFETY] == 10
    nodes = 8 if imu else 7  # node 8, the seat IMU, is optional
    for node in range(1, nodes + 1):
        assert counts[0x180 + node] == 10
    assert counts[ID_BUF] == 20
    imu_ids = {0x106, 0x107} if imu else set()
    for aid in imu_ids:  # IMU_ACC and IMU_GYR at fs
        assert counts[aid] == 512
    assert set(counts) == {ID_ENC, ID_FORCE, ID_ACC, ID_FT6A, ID_FT6B, ID_MON, ID_CLOCK,
                           ID_SAFETY, ID_BUF, *range(0x181, 0x181 + nodes), *imu_ids}
    for aid, frames in host.frames.items():
        assert all(len(d) == 8 for _, d in frames), hex(aid)


def test_frame_layouts_and_default_calibration(make_sim):
    sim, host = make_sim()
    host.grant(FS * 2)
    k_now, fs, state = struct.unpack("<IHBx", host.frames[ID_CLOCK][-1][1])
    assert (k_now, fs, state) == (FS * 2, 512, 1)
    estop, locked, attached, grip, k = struct.unpack("<BBBBI", host.frames[ID_SAFETY][-1][1])
    assert (estop, locked, attached, grip) == (0, 0, 1, 0)  # the CD set-up
    assert k < FS * 2
    for node in range(1, 8):
        st, err, _, k_st = struct.unpack("<BBHI", host.frames[0x180 + node][-1][1])
        assert (st, err) == (1, 0)
    k16, _ = host.triplets(ID_ENC)
    np.testing.assert_array_equal(k16, np.arange(0, FS * 2 - 2, 3))
    # lever at rest at θ0 = 22°: ≈ 19199 counts of 2e-5 rad
    angle = host.series(ID_ENC, FS * 2) * 2e-5
    assert abs(np.nanmean(angle) - math.radians(22.0)) < 5e-5
    assert abs(np.nanmedian(host.series(ID_ENC, FS * 2)) - 19199) <= 2
    # seat still, stinger unloaded: zero within the documented noise
    assert abs(np.nanmean(host.series(ID_ACC, FS * 2)) * 1e-3) < 1e-3
    assert abs(np.nanmean(host.series(ID_FORCE, FS * 2)) * 0.02) < 0.01
    # grip load cell with the hand off reads its tare: C·raw gives a constant wrench
    raw = np.vstack([host.per_sample(ID_FT6A, FS * 2), host.per_sample(ID_FT6B, FS * 2)])
    tare = np.asarray(SimRigConfig().grip_tare_counts)
    np.testing.assert_allclose(raw.mean(axis=1), tare, atol=0.2)
    wrench = GRIP_C @ (raw - raw.mean(axis=1, keepdims=True))
    assert np.max(np.abs(wrench[:3])) < 0.1 and np.max(np.abs(wrench[3:])) < 0.01


def test_sample_index_wraps_after_128_s(make_sim):
    sim, host = make_sim()
    n = 65536 + 3 * 512
    host.grant(n, span=2048)
    k16, _ = host.triplets(ID_ENC)
    assert k16.max() <= 65535
    assert np.flatnonzero(np.diff(k16) < 0).size == 1
    # the full index: CLOCK's u32 k_now keeps counting past 65536
    k_now = [struct.unpack("<I", d[:4])[0] for _, d in host.frames[ID_CLOCK]]
    assert max(k_now) == n and np.all(np.diff(k_now) >= 0)
    # 65535 = 3·21845: the triplet starting at 65535 carries k16 = 65535, the next one 2
    assert 65535 in k16 and k16[np.flatnonzero(k16 == 65535)[0] + 1] == 2
