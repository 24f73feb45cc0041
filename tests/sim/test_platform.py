"""Motion platform over real MAVLink (UDP loopback), in virtual rig time."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink import mavutil

from icd.mavlink import k_from_ms, ms_from_k
from sim_hw.platform import arrival_gaps_s
from sim_hw.rig import FaultRequest
from tests.sim.host import FS

ML = mavutil.mavlink
ARM = ML.MAV_CMD_COMPONENT_ARM_DISARM


def states(host) -> list[int]:
    return [m.custom_mode for m in host.mav_of("HEARTBEAT")]


def acks(host, command=ARM) -> list[int]:
    return [m.result for m in host.mav_of("COMMAND_ACK") if m.command == command]


def texts(host) -> list[str]:
    return [m.text for m in host.mav_of("STATUSTEXT")]


def heave(host) -> np.ndarray:
    return np.array([-m.z for m in host.mav_of("LOCAL_POSITION_NED")])


def engage(host) -> None:
    host.grant(51)
    host.mav_command(ARM, 1.0)
    host.grant(host.k + 3 * FS)  # engaging takes ≈ 2 s


def neutral_setpoints(n: int):
    return np.zeros(n), np.zeros(n), np.zeros(n)


def test_engage_refused_with_estop(make_sim):
    sim, host = make_sim(mavlink=True)
    sim.rig.set_estop(True)
    engage(host)
    assert acks(host) == [ML.MAV_RESULT_DENIED]
    assert any("e-stop" in t for t in texts(host))
    assert set(states(host)) == {1}


def test_engage_rises_to_neutral_and_streams_telemetry(make_sim):
    sim, host = make_sim(mavlink=True)
    host.start_setpoints(*neutral_setpoints(20 * FS))
    engage(host)
    assert acks(host) == [ML.MAV_RESULT_ACCEPTED]
    s = states(host)
    assert s[0] == 1 and 2 in s and s[-1] == 3
    hb = host.mav_of("HEARTBEAT")[-1]
    assert hb.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED
    assert (hb.type, hb.autopilot) == (ML.MAV_TYPE_GENERIC, ML.MAV_AUTOPILOT_INVALID)
    z = heave(host)
    assert z[0] == pytest.approx(-0.20, abs=1e-3) and abs(z[-1]) < 1e-3
    # 50 Hz telemetry in rig time: 3.1 s of rig time
    n_pos, n_imu = len(host.mav_of("LOCAL_POSITION_NED")), len(host.mav_of("HIGHRES_IMU"))
    assert n_pos == n_imu and abs(n_pos - 50 * host.k / FS) <= 1
    # stamped with the sample each report was taken at (ticks 10 or 11 samples apart)
    k = [k_from_ms(m.time_boot_ms, FS) for m in host.mav_of("LOCAL_POSITION_NED")]
    assert set(np.diff(k).tolist()) == {10, 11}
    assert [ms_from_k(x, FS) for x in k] == [m.time_boot_ms for m in host.mav_of(
        "LOCAL_POSITION_NED")]


def test_heave_follows_scheduled_setpoints(make_sim):
    sim, host = make_sim(mavlink=True)
    n = 12 * FS
    t = np.arange(n) / FS
    f, amp = 1.0, 0.02
    ramp = np.clip((t - 4.0) / 1.0, 0, 1)
    z = amp * ramp * np.sin(2 * np.pi * f * t)
    vz = np.gradient(z, 1 / FS)
    az = np.gradient(vz, 1 / FS)
    host.start_setpoints(z, vz, az)
    engage(host)
    host.grant(n - FS)
    pos = host.mav_of("LOCAL_POSITION_NED")
    k = np.array([m.time_boot_ms for m in pos]) * FS / 1000
    meas = np.array([-m.z for m in pos])
    late = k > 8 * FS
    # 12 Hz servo with feed-forward: the heave tracks a 1 Hz setpoint to well under 1 %
    assert np.max(np.abs(meas[late] - np.interp(k[late], np.arange(n), z))) < 2e-4
    assert states(host)[-1] == 3


def test_out_of_envelope_setpoint_is_refused_and_faults(make_sim):
    sim, host = make_sim(mavlink=True)
    host.start_setpoints(*neutral_setpoints(20 * FS))
    engage(host)
    host.mav_setpoint(host.k + 10, 0.5, 0.0, 0.0)  # 0.5 m: outside ±0.15 m
    host.grant(host.k + 3 * FS)
    assert any("refused" in t and "heave" in t for t in texts(host))
    assert states(host)[-1] == 5
    assert heave(host)[-1] == pytest.approx(-0.20, abs=2e-3)  # parked
    host.mav_command(ML.MAV_CMD_USER_1)
    host.grant(host.k + FS + 51)
    assert acks(host, ML.MAV_CMD_USER_1) == [ML.MAV_RESULT_ACCEPTED]
    assert states(host)[-1] == 1


def test_setpoint_stall_parks(make_sim):
    sim, host = make_sim(mavlink=True)
    host.start_setpoints(*neutral_setpoints(4 * FS))  # the stream ends at 4 s
    engage(host)
    host.grant(host.k + 4 * FS)
    assert any("setpoint stall" in t for t in texts(host))
    assert states(host)[-1] == 1


def test_setpoints_arriving_in_bursts_every_150_ms_park(make_sim):
    """ICD §6: the watchdog counts arrivals. Bursts stamped ahead (so the buffer never runs
    dry) but arriving 150 ms apart park an engaged platform; 51-sample grants do not."""
    sim, host = make_sim(mavlink=True)
    host.start_setpoints(*neutral_setpoints(30 * FS))
    engage(host)
    host.grant(host.k + 2 * FS)  # one setpoint batch per 51 samples (99.6 ms)
    assert states(host)[-1] == 3
    steady = arrival_gaps_s(np.array(sim.rig.platform.arrivals_k), FS)
    assert steady["max_gap_ms"] == pytest.approx(51 * 1000 / FS)
    host.grant(host.k + 2 * FS, span=77)  # 77 samples = 150.4 ms between batches
    stall = [t for t in texts(host) if "setpoint stall" in t]
    assert stall and "none for 102 ms" in stall[0], texts(host)
    assert states(host)[-1] in (4, 1)


def test_heartbeat_loss_parks_after_3_s(make_sim):
    sim, host = make_sim(mavlink=True)
    host.start_setpoints(*neutral_setpoints(30 * FS))
    engage(host)
    host.mav_heartbeat = lambda: None  # the host stops its heartbeat at once
    host.grant(host.k + 6 * FS)
    assert any("heartbeat lost" in t for t in texts(host))
    assert states(host)[-1] == 1


def test_estop_parks_at_once_and_link_cut_goes_silent(make_sim):
    sim, host = make_sim(mavlink=True)
    host.start_setpoints(*neutral_setpoints(30 * FS))
    engage(host)
    sim.rig.inject(FaultRequest(kind="estop"))
    host.grant(host.k + 51)
    assert any("e-stop" in t for t in texts(host))
    host.grant(host.k + 2 * FS)
    assert states(host)[-1] == 1
    before = len(host.mav_msgs)
    sim.rig.inject(FaultRequest(kind="mavlink_cut"))
    host.grant(host.k + 2 * FS)
    assert len(host.mav_msgs) <= before + 2
