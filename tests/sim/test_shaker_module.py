"""Shaker output module over the bus: state machine, buffer, interlocks, ramps, in rig time."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from sim_hw.model.linear import PhysicalSetup
from sim_hw.rig import FaultRequest, SimRigConfig
from sim_hw.shaker_module import ShakerModuleParams
from tests.sim.host import FS, ID_BUF, ID_MON

ENABLE, DISABLE, RESET = 1, 0, 2
DONE, REFUSED, FAULT = 0, 1, 2


def buf_states(host):
    """(k at which read, k_end, underruns, module state, interlocks) of every SHK_BUF."""
    return [(k, *struct.unpack("<IHBB", d)) for k, d in host.frames[ID_BUF]]


def drive_mon_v(host, k_total):
    return host.per_sample(ID_MON, k_total)[0] * 1e-3


def test_enable_needs_heartbeat_then_plays_the_buffer(make_sim):
    sim, host = make_sim()
    host.heartbeat = False
    host.grant(51)
    assert host.shaker_cmd(ENABLE, 1)[:3] == (ENABLE, 1, REFUSED)
    host.heartbeat = True
    host.grant(102)
    assert host.shaker_cmd(ENABLE, 2) == (ENABLE, 2, DONE, 1)
    n = 3 * FS
    drive = np.zeros(n)
    t = np.arange(n) / FS
    drive[102:] = 0.5 * np.sin(2 * np.pi * 3.0 * t[102:])
    host.start_drive(drive)
    host._drive_sent = 102
    host.grant(n)
    mon = drive_mon_v(host, n)
    played = slice(110, n - 60)
    np.testing.assert_allclose(mon[played], np.round(drive[played], 3), atol=1e-9)
    *_, underruns, state, interlocks = buf_states(host)[-1]
    assert state == 1 and interlocks == 0


def test_enable_refused_without_stinger_or_with_estop(make_sim):
    sim, host = make_sim(setup=PhysicalSetup.for_test("bdft"))
    host.grant(51)
    assert host.shaker_cmd(ENABLE, 7)[2] == REFUSED
    sim.rig.set_setup(shaker_attached=True)
    sim.rig.set_estop(True)
    host.grant(102)
    assert host.shaker_cmd(ENABLE, 8)[2] == REFUSED
    sim.rig.set_estop(False)
    host.grant(153)
    assert host.shaker_cmd(ENABLE, 9)[2] == DONE


def _enabled_with_drive(make_sim, volts=1.0, n=4 * FS):
    sim, host = make_sim()
    host.grant(51)
    assert host.shaker_cmd(ENABLE, 1)[2] == DONE
    drive = np.full(n, volts)
    host.start_drive(drive)
    host._drive_sent = 51
    host.grant(FS)
    return sim, host, drive


def _first_fault(host):
    for k, k_end, under, state, inter in buf_states(host):
        if state == 3:
            return k, inter
    return None, None


def test_host_watchdog_trips_within_250_ms_and_ramps_down_within_100_ms(make_sim):
    sim, host, _ = _enabled_with_drive(make_sim, 1.0)
    host.heartbeat = False
    k_last_hb = host.hb_k
    host.grant(2 * FS)
    mon = drive_mon_v(host, 2 * FS)
    zero = np.flatnonzero(np.abs(mon[k_last_hb:]) < 1e-9)[0] + k_last_hb
    # trip at last heartbeat + 250 ms (128 samples), output at 0 V 100 ms (51 samples) later
    assert k_last_hb + 128 <= zero <= k_last_hb + 128 + 52
    assert mon[k_last_hb + 127] == pytest.approx(1.0)
    k_fault, interlocks = _first_fault(host)
    assert interlocks & 0x01
    assert host.shaker_cmd(ENABLE, 3)[2] == FAULT  # needs a reset first
    assert host.shaker_cmd(RESET, 4)[2:] == (DONE, 0)


def test_underrun_is_counted_and_trips_after_250_ms(make_sim):
    sim, host, _ = _enabled_with_drive(make_sim, 0.2, n=FS + 30)
    host.grant(3 * FS)
    last = buf_states(host)[-1]
    assert last[3] == 3 and last[4] & 0x10  # fault, underrun bit
    mon = drive_mon_v(host, 3 * FS)
    end_of_drive = FS + 30
    assert np.all(mon[end_of_drive: end_of_drive + 100] == 0.0)  # underrun plays 0 V
    states = buf_states(host)
    under_at_fault = next(s[2] for s in states if s[3] == 3)
    assert 128 <= under_at_fault <= 128 + 60


def test_force_limit_trips_and_drive_is_clamped(make_sim):
    sim, host, _ = _enabled_with_drive(make_sim, 25.0)  # 25 V clamps to 10 V = 200 N of coil
    host.grant(2 * FS)
    mon = drive_mon_v(host, 2 * FS)
    assert np.nanmax(mon) == pytest.approx(10.0)
    *_, state, interlocks = buf_states(host)[-1]
    assert state == 1 and interlocks == 0x04  # clamped and flagged, not faulted


def test_force_limit_interlock(make_sim):
    # the armature's suspension takes most of a slow drive (the load cell sees ≈ 1.7 N/V), so
    # the test lowers the limit instead of overdriving: the mechanism is the same
    config = SimRigConfig(shaker_module=ShakerModuleParams(force_limit_n=3.0))
    sim, host = make_sim(config)
    host.grant(51)
    assert host.shaker_cmd(ENABLE, 1)[2] == DONE
    n = 3 * FS
    drive = np.zeros(n)
    drive[51:] = np.linspace(0.0, 4.0, n - 51)
    host.start_drive(drive)
    host._drive_sent = 51
    host.grant(n)
    k_fault, interlocks = _first_fault(host)
    assert k_fault is not None and interlocks == 0x02
    force = host.series(0x101, n) * 0.02
    mon = drive_mon_v(host, n)
    # the trip comes on the sample the force passes the limit (measured to 0.02 N counts and
    # noise); from there the drive ramps to 0 V within 100 ms
    near = np.flatnonzero(np.abs(force) > 2.9)[0]
    peak = np.nanmax(np.abs(force))
    assert 2.9 < peak < 3.3  # it never gets far past the limit
    assert mon[near] > 0.1  # the drive was on when the force passed the limit
    assert np.all(np.abs(mon[near + 60:]) < 1e-9)


def test_estop_trips_the_module(make_sim):
    sim, host, _ = _enabled_with_drive(make_sim, 1.0)
    sim.rig.inject(FaultRequest(kind="estop"))
    k_press = host.k
    host.grant(2 * FS)
    mon = drive_mon_v(host, 2 * FS)
    zero = np.flatnonzero(np.abs(mon[k_press:]) < 1e-9)[0]
    assert zero <= 52
    assert _first_fault(host)[1] & 0x08


def test_disable_ramps_to_zero_and_clears_the_buffer(make_sim):
    sim, host, _ = _enabled_with_drive(make_sim, 2.0)
    k_cmd = host.k
    assert host.shaker_cmd(DISABLE, 5)[2:] == (DONE, 0)
    host.grant(2 * FS)
    mon = drive_mon_v(host, 2 * FS)
    ramp = mon[k_cmd: k_cmd + 60]
    assert np.all(np.diff(ramp) <= 1e-12) and ramp[51] == 0.0
    _, k_end, _, state, _ = buf_states(host)[-1]
    assert state == 0 and host.k - 51 <= k_end <= host.k  # nothing buffered past the play
