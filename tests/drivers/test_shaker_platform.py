"""Shaker and platform drivers: every refusal, fault and timeout gives a clear error."""

from __future__ import annotations

import time

import numpy as np
import pytest

import icd
from drivers.can_layer import CanLayer, RigLinkLost
from drivers.config import SafetyLimits
from drivers.platform import PlatformDriver, PlatformError, heave_profile
from drivers.shaker import ShakerError, ShakerLimitError
from icd import mavlink as mav_icd
from icd.mavlink import DatagramPerFlush
from sim_hw.pacing import open_platform_link
from sim_hw.rig import FaultRequest
from tests.conftest import QuietBus
from tests.sim.host import free_port


def test_enable_write_and_status(connect):
    sim, rig = connect()
    rig.clock.advance(51)
    rig.shaker.enable()
    k = rig.clock.k
    rig.shaker.write(k, np.full(600, 0.5))
    rig.clock.advance(51)
    st = rig.shaker.status()
    assert st.state == "enabled" and st.interlocks == ()
    assert st.k_end >= k + 540  # the buffer reaches ahead of the play position
    with pytest.raises(ShakerLimitError, match=r"\+9\.000 V at sample \d+ exceeds"):
        rig.shaker.write(rig.clock.k, np.r_[np.zeros(10), 9.0])
    with pytest.raises(ShakerLimitError, match="finite"):
        rig.shaker.write(rig.clock.k, [np.nan])
    rig.shaker.disable()
    rig.clock.advance(51)
    assert rig.shaker.status().state == "disabled"


def test_refusals_say_why(connect):
    sim, rig = connect(setup="bdft")  # stinger detached
    rig.clock.advance(51)
    with pytest.raises(ShakerError, match="refused enable: stinger not attached"):
        rig.shaker.enable()
    sim.rig.set_setup(shaker_attached=True)
    sim.rig.set_estop(True)
    rig.clock.advance(51)
    with pytest.raises(ShakerError, match="e-stop pressed"):
        rig.shaker.enable()


def test_watchdog_fault_and_reset(connect):
    sim, rig = connect()
    rig.clock.advance(51)
    rig.shaker.enable()
    rig.clock.remove_hook(rig.health.tick)  # the service stops its heartbeat
    rig.clock.advance(256)
    st = rig.shaker.status()
    assert st.state == "fault" and "host_watchdog" in st.interlocks
    rig.clock.add_hook(rig.health.tick)
    rig.clock.advance(51)
    with pytest.raises(ShakerError, match="in fault.*host_watchdog"):
        rig.shaker.enable()
    rig.shaker.reset_fault()
    rig.shaker.enable()


def test_ack_timeout(connect):
    sim, rig = connect()
    rig.clock.advance(51)
    sim.rig.inject(FaultRequest(kind="node_silent", node="shaker_module"))
    rig.shaker.ack_timeout_s = 0.2
    with pytest.raises(ShakerError, match="did not acknowledge enable within 0.2 s"):
        rig.shaker.enable()


def test_engage_setpoints_and_park(connect):
    sim, rig = connect(setup="bdft")
    rig.platform.engage(rig.clock)
    assert rig.platform.state == "engaged" and rig.platform.armed
    fs = 512
    t = np.arange(6 * fs) / fs
    accel = 0.5 * np.sin(2 * np.pi * 2.0 * t) * np.clip(t, 0, 1)
    profile = heave_profile(accel, fs, rig.clock.k, rig.config.limits,
                            v0_m_s=0.0)
    sender = lambda a, b: rig.platform.send_setpoints(profile, a, b + 64)  # noqa: E731
    rig.clock.add_hook(sender)
    rig.clock.advance(5 * fs)
    rig.clock.remove_hook(sender)
    assert rig.platform.state == "engaged"
    # telemetry follows the profile (the platform's 12 Hz servo with feed-forward)
    k = rig.platform.telemetry_k - profile.k0
    assert rig.platform.heave[0] == pytest.approx(profile.z_m[k], abs=2e-4)
    rig.platform.park(rig.clock)
    rig.clock.wait_until(lambda: rig.platform.state == "parked", 5.0)
    assert rig.platform.state == "parked"


def test_grants_last_100_ms_while_the_setpoints_stream_and_the_clock_step_otherwise(
        connect, monkeypatch):
    """ICD §6: a grant's setpoints arrive together, so while they stream (from the engage
    command until parked) the host grants at most 100 ms at a time; otherwise it grants the
    configured step (0.2 s), also inside a pipelined section."""
    sim, rig = connect(setup="bdft")
    clock, send, grants = rig.clock, rig.layer.send, []

    def sent(aid: int, data: bytes) -> None:
        if aid == icd.SIM_GRANT:
            grants.append(icd.decode_grant(data))
        send(aid, data)

    def spans(n: int, pipelined: bool = False) -> set[int]:
        k0 = clock.k
        grants.clear()
        if pipelined:
            with clock.pipelined():
                clock.advance(n)
        else:
            clock.advance(n)
        return set(np.diff([k0, *grants]).tolist())

    monkeypatch.setattr(rig.layer, "send", sent)
    assert spans(5 * 102) == {102}  # round(0.2 s · 512 Hz)
    k_engage = clock.k
    grants.clear()
    rig.platform.engage(clock)
    assert set(np.diff([k_engage, *grants]).tolist()) == {51}  # floor(0.1 s · 512 Hz)
    clock.add_hook(rig.platform.hold_neutral)  # engaged, the platform must be fed
    assert spans(10 * 51) == spans(4 * 51, pipelined=True) == {51}
    # pipelined, the host still works once per 0.2 s: each step is granted in two halves,
    # each with its own hooks and its own setpoint datagram, released once the half before it
    # is over, so the platform sees an arrival in every grant
    hooked: list[tuple[int, int]] = []
    clock.add_hook(lambda k_from, k_to: hooked.append((k_from, k_to)))
    platform = sim.rig.platform
    seen = len(platform.arrivals_k)
    with clock.pipelined():
        assert clock.step_n == 102
        k0 = clock.k
        grants.clear()
        clock.advance(4 * 102)
    assert set(np.diff([k0, *grants]).tolist()) == {51}
    assert clock.k == k0 + 5 * 102  # the step granted ahead was waited for on the way out
    assert [(a - k0, b - a) for a, b in hooked] == [(51 * i, 51) for i in range(10)]
    arrived = np.unique(list(platform.arrivals_k)[seen:])
    assert arrived.tolist() == list(range(k0, k0 + 10 * 51, 51))
    assert platform.state is mav_icd.PlatformState.ENGAGED  # never stalled
    clock.remove_hook(rig.platform.hold_neutral)
    rig.platform.park(clock)
    assert spans(5 * 102) == spans(4 * 102, pipelined=True) == {102}


def test_a_grant_that_fails_mid_step_ends_the_step_without_another_grant(connect, monkeypatch):
    """Granted in halves, a step whose second half cannot be granted (the link lost) is not
    waited for nor granted any further, not even by the pipelined section's exit; the step
    completed before it is kept."""
    _, rig = connect(setup="bdft")
    clock, send = rig.clock, rig.layer.send
    rig.platform.engage(clock)
    clock.add_hook(rig.platform.hold_neutral)
    attempts: list[int] = []
    k0 = clock.k

    def lost(aid: int, data: bytes) -> None:
        if aid == icd.SIM_GRANT and (icd.decode_grant(data) - k0) % 102 == 0:
            attempts.append(icd.decode_grant(data))
            raise RigLinkLost("link lost (test)")
        send(aid, data)

    with pytest.raises(RigLinkLost, match=r"link lost \(test\)"), clock.pipelined():
        clock.advance(102)  # the first step is over, the second granted ahead (both halves)
        monkeypatch.setattr(rig.layer, "send", lost)
        clock.advance(102)  # the second is over; the third's second half fails
    assert attempts == [k0 + 3 * 102]  # tried once, and nothing after it
    assert clock.k == k0 + 2 * 102


def test_platform_refusals_and_faults(connect):
    sim, rig = connect(setup="bdft")
    sim.rig.set_estop(True)
    rig.clock.advance(51)
    with pytest.raises(PlatformError, match="denied engage: engage refused: e-stop pressed"):
        rig.platform.engage(rig.clock)
    with pytest.raises(PlatformError, match="denied clear fault"):
        rig.platform.clear_fault(rig.clock)
    sim.rig.set_estop(False)
    sim.rig.inject(FaultRequest(kind="platform"))
    rig.clock.advance(3 * 512)
    assert rig.platform.state == "fault"
    rig.platform.clear_fault(rig.clock)
    rig.clock.advance(600)
    assert rig.platform.state == "parked"


def test_envelope_is_checked_before_sending():
    limits = SafetyLimits()
    with pytest.raises(PlatformError, match=r"acceleration \+7\.0000 m/s² at sample 105"):
        heave_profile(np.r_[np.zeros(5), 7.0], 512, 100, limits)
    with pytest.raises(PlatformError, match="heave .* exceeds the limit ±0.12 m"):
        heave_profile(np.full(512 * 2, 0.1), 512, 0, limits)
    p = heave_profile(np.full(205, 1.0), 512, 0, limits)  # 0.4 s at 1 m/s²
    assert p.v_m_s[-1] == pytest.approx(204 / 512)
    assert p.z_m[-1] == pytest.approx(0.5 * (204 / 512) ** 2)


def test_link_loss_is_detected_in_rig_time(connect):
    sim, rig = connect(setup="bdft")
    rig.clock.advance(1024)
    assert not rig.platform.link_lost()
    sim.rig.inject(FaultRequest(kind="mavlink_cut"))
    # the platform's last heartbeat went out at 1 s of rig time; lost 3 s after it
    rig.clock.advance(int(1.5 * 512))
    assert not rig.platform.link_lost()
    rig.clock.advance(int(1.0 * 512))
    assert rig.platform.link_lost()
    with pytest.raises(PlatformError, match="did not acknowledge engage"):
        rig.platform.engage(rig.clock)


def test_the_real_time_reader_handles_every_packet_of_a_packed_datagram():
    """A platform may pack several MAVLink packets into one datagram: the host's real-time
    reader handles all of them, in order."""
    port = free_port()
    platform = open_platform_link(port)
    bus = QuietBus()
    layer = CanLayer(bus, 512.0)
    driver = PlatformDriver(f"udpout:127.0.0.1:{port}", layer, SafetyLimits(), 512.0,
                            paced=True)
    try:
        end = time.monotonic() + 5
        while platform.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1) is None:
            assert time.monotonic() < end, "the host's HEARTBEAT never came"
        packed = DatagramPerFlush(platform, packed=True)  # the packets leave as one datagram
        platform.mav.file = packed
        platform.mav.heartbeat_send(0, 8, 0, int(mav_icd.PlatformState.PARKED), 0)
        platform.mav.local_position_ned_send(1000, 0, 0, -0.05, 0, 0, -0.2)
        platform.mav.highres_imu_send(1000000, 0, 0, -0.7, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        platform.mav.statustext_send(6, b"packed")
        packed.flush()
        end = time.monotonic() + 5
        while not driver.events:
            assert time.monotonic() < end, "the datagram's last packet was not handled"
            time.sleep(0.01)
        assert driver.events == ["packed"] and driver.state == "parked"
        assert driver.heave == pytest.approx((0.05, 0.2, 0.7))
    finally:
        driver.close()
        layer.close()
        bus.shutdown()
        platform.close()
