"""Decoding, unwrapping, supervision and gap reporting against the simulated rig."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

import icd
from drivers.can_layer import CanLayer, NodeStatus, RigLinkLost
from drivers.config import RigConfig
from drivers.streams import Block
from icd.calibration import Calibration
from icd.frame_ring import frames_array
from sim_hw.model.linear import OUTPUTS
from sim_hw.model.params import RealismParams, RigPhysics
from sim_hw.rig import FaultRequest, SimRigConfig
from tests.conftest import QuietBus

NO_NOISE = SimRigConfig(physics=RigPhysics(realism=RealismParams(
    angle_noise_rad=0, force_noise_n=0, accel_noise_m_s2=0, grip_noise_counts=0,
    current_noise_a=0)))


def collect(rig, seconds):
    blocks, gaps = [], []
    end = rig.clock.k + rig.clock.seconds(seconds)
    while rig.clock.k < end:
        rig.clock.advance(min(rig.clock.step_n, end - rig.clock.k))
        for item in rig.streams.poll():
            (blocks if isinstance(item, Block) else gaps).append(item)
    return blocks, gaps


def record_model(sim):
    """Wrap the rig's measurement step to keep the model's noise-free outputs per sample."""
    truth: dict[int, np.ndarray] = {}
    original = sim.rig._measure

    def spy(k0, n, y, volts):
        for i in range(n):
            truth[k0 + i] = y[:, i].copy()
        original(k0, n, y, volts)

    sim.rig._measure = spy
    return truth


def test_decoded_values_equal_the_model_across_the_index_wrap(connect):
    sim, rig = connect(NO_NOISE, setup="fdft")
    truth = record_model(sim)
    rig.clock.advance(51)  # the module needs to have seen the host's heartbeat
    rig.shaker.enable()
    n = 65536 + 4 * 512  # past 128 s: the 16-bit index wraps
    t = np.arange(n + 600) / 512
    drive = 0.3 * np.sin(2 * np.pi * 1.3 * t) + 0.2 * np.sin(2 * np.pi * 5.1 * t)
    written = [0]

    def feed(k_from, k_to):
        upto = k_to + 256
        rig.shaker.write(written[0], drive[written[0]:upto])
        written[0] = upto

    rig.clock.add_hook(feed)
    rig.streams.set_grip_tare(np.asarray(NO_NOISE.grip_tare_counts, dtype=float))
    blocks, gaps = collect(rig, n / 512)
    assert gaps == []
    k = np.concatenate([b.k0 + np.arange(b.n) for b in blocks])
    assert np.all(np.diff(k) == 1) and k[-1] > 65536
    model = np.array([truth[int(i)] for i in k])

    def decoded(name):
        return np.concatenate([b.data[name] for b in blocks])

    def out(name):
        return model[:, OUTPUTS.index(name)]

    assert np.std(decoded("drive_voltage")) > 0.1 and np.std(out("theta_rad")) > 1e-3
    # equal to quantisation: half a count (the grip's half counts through C and d)
    assert np.max(np.abs(decoded("theta_cd") - out("theta_rad"))) <= 0.5 * 2e-5 + 1e-12
    assert np.max(np.abs(decoded("stinger_force") - out("stinger_force_n"))) <= 0.01 + 1e-9
    assert np.max(np.abs(decoded("coil_current") - out("coil_current_a"))) <= 5e-4 + 1e-9
    assert np.max(np.abs(decoded("grip_torque") - out("grip_torque_nm"))) <= 6e-3


def test_tare_and_calibration_are_applied(connect):
    cal = Calibration(angle_rad_per_count=4e-5)  # the host believes a different scale
    sim, rig = connect(NO_NOISE, rig_config=RigConfig(calibration=cal))
    blocks, _ = collect(rig, 1.0)
    angle = np.concatenate([b.data["lever_angle"] for b in blocks])
    assert np.mean(angle) == pytest.approx(2 * math.radians(22.0), abs=2e-4)
    raw = np.hstack([b.grip_raw for b in blocks])
    untared = np.concatenate([b.data["grip_fz"] for b in blocks])
    assert abs(np.mean(untared)) > 1.0  # C·raw of the tare offset
    rig.streams.set_grip_tare(raw.mean(axis=1))
    blocks, _ = collect(rig, 1.0)
    for comp in ("fx", "fy", "fz", "mx", "my", "mz"):
        assert abs(np.mean(np.concatenate([b.data[f"grip_{comp}"] for b in blocks]))) < 1e-6
    with pytest.raises(ValueError, match="6 finite raw values"):
        rig.streams.set_grip_tare([1.0, 2.0])


def test_silenced_node_is_lost_within_200_to_300_ms_and_the_gap_is_exact(connect):
    sim, rig = connect()
    collect(rig, 1.0)
    k_silent = rig.clock.k
    sim.rig.inject(FaultRequest(kind="node_silent", node="seat_accelerometer"))
    # the accelerometer's last frame carries samples up to the last k0 + 2 below k_silent
    last_frame_k = (k_silent - 3) - (k_silent - 3) % 3 + 2
    lost_at = None
    for _ in range(40):
        rig.clock.advance(10)
        if rig.layer.nodes()["seat_accelerometer"].state == "lost":
            lost_at = rig.clock.k
            break
    assert lost_at is not None
    assert 0.2 * 512 <= lost_at - last_frame_k <= 0.3 * 512
    assert rig.layer.nodes()["encoder"].state == "ok"
    k_back = rig.clock.k + 100
    rig.clock.advance(100)
    sim.rig.inject(FaultRequest(kind="node_silent", node="seat_accelerometer", on=False))
    _, gaps = collect(rig, 1.5)
    # triplets are sent when their third sample is taken: frames with k0 + 2 in
    # [k_silent, k_back) are missing, i.e. samples from the first such k0 to the last + 2
    first = k_silent - 2 + (-(k_silent - 2)) % 3
    last = (k_back - 3) - (k_back - 3) % 3
    assert [(g.k0, g.n, g.missing) for g in gaps] == [(first, last + 3 - first, ("acc",))]
    assert rig.layer.nodes()["seat_accelerometer"].state == "ok"


def test_garbage_is_counted_and_ignored_and_node_faults_reported(connect):
    sim, rig = connect()
    sim.rig.inject(FaultRequest(kind="garbage", rate_per_s=300.0))
    sim.rig.inject(FaultRequest(kind="node_fault", node="encoder", error=1))
    blocks, gaps = collect(rig, 2.0)
    assert gaps == []
    c = rig.layer.counters
    assert c["unknown"] > 50 and c["malformed"] > 50
    assert sum(b.n for b in blocks) >= 2 * 512 - 300
    enc = rig.layer.nodes()["encoder"]
    assert (enc.state, enc.error) == ("fault", "sensor_open")


def test_virtual_clock_grants_exactly(connect):
    sim, rig = connect()
    k0 = rig.clock.k
    rig.clock.advance(777)
    assert rig.clock.k == k0 + 777 == sim.rig.k == rig.layer.k_now


def test_pipelined_clock_grants_one_step_ahead_and_data_stops_at_its_clock(connect):
    """Inside ``pipelined()`` the rig simulates the next step while the host works; what the
    host polls still ends at the CLOCK of the step it is at, and leaving waits for the rig."""
    sim, rig = connect()
    clock, step = rig.clock, rig.clock.step_n
    rig.streams.poll()
    with clock.pipelined():
        for _ in range(5):
            clock.advance(step)
            deadline = time.monotonic() + 5.0  # the rig finishes the step granted ahead
            while sim.rig.k < clock.k + step and time.monotonic() < deadline:
                time.sleep(0.005)
            assert sim.rig.k == clock.k + step
            # the next step's frames are in the layer (read by its thread, or here on demand)
            assert rig.layer.wait_clock(clock.k + step, 5.0)
            blocks = [b for b in rig.streams.poll(until_clock_k=clock.k) if b.n]
            assert blocks and blocks[-1].k0 + blocks[-1].n <= clock.k
        ahead = rig.layer.take_data().of(icd.ENC_DATA)[0]  # what the fence held back
        assert ahead.size and ahead.max() >= clock.k
    assert clock.k == sim.rig.k  # the step granted ahead was waited for on the way out
    with pytest.raises(ValueError, match="whole steps"):
        with clock.pipelined():
            clock.advance(step // 2)


def test_a_failed_grant_still_files_the_step_just_completed(connect, monkeypatch):
    """The pipelined clock grants before it files: if the grant fails (the link is lost), the
    frames of the step whose CLOCK was read are filed all the same, up to that CLOCK."""
    _, rig = connect()
    clock, step = rig.clock, rig.clock.step_n
    k0 = clock.k
    rig.layer.take_data()
    send = rig.layer.send

    def lost(aid: int, data: bytes) -> None:
        if aid == icd.SIM_GRANT:
            raise RigLinkLost("link lost (test)")
        send(aid, data)

    with pytest.raises(RigLinkLost), clock.pipelined():
        clock.advance(step)
        monkeypatch.setattr(rig.layer, "send", lost)
        clock.advance(step)
    assert clock.k == k0 + 2 * step == rig.layer.k_now  # the second step completed
    k_enc = rig.layer.take_data().of(icd.ENC_DATA)[0]
    assert k_enc.max() == (clock.k - 3) // 3 * 3  # its last whole triplet (k ≡ 0 mod 3)


def test_a_pipelined_step_prepares_the_next_before_its_clock_and_releases_after_it(connect,
                                                                                     monkeypatch):
    """Inside ``pipelined()`` the next step's hooks and flushes run while the rig still works
    on the step granted (before its CLOCK is read); the releases (MAVLink, whose link is not
    ordered with the grants) run once that CLOCK is read, right before the next grant; then
    the step is filed."""
    _, rig = connect()
    clock, layer, step = rig.clock, rig.layer, rig.clock.step_n
    events: list[tuple] = []
    wait_clock, send, file_read = layer.wait_clock, layer.send, layer.file_read

    def waited(k: int, timeout: float, **kwargs) -> bool:
        reached = wait_clock(k, timeout, **kwargs)
        events.append(("clock", k))
        return reached

    def sent(aid: int, data: bytes) -> None:
        if aid == icd.SIM_GRANT:
            events.append(("grant", icd.decode_grant(data)))
        send(aid, data)

    def filed() -> None:
        events.append(("file",))
        file_read()

    monkeypatch.setattr(layer, "wait_clock", waited)
    monkeypatch.setattr(layer, "send", sent)
    monkeypatch.setattr(layer, "file_read", filed)
    clock.add_hook(lambda k_from, k_to: events.append(("hook", k_from, k_to)))
    clock.add_flush(lambda: events.append(("flush",)))
    clock.add_release(lambda: events.append(("hold",)), lambda held: events.append(("release",)))
    k0 = clock.k
    with clock.pipelined():
        clock.advance(step)  # grants the first step and the one after it
        events.clear()
        clock.advance(step)
        a, b = k0 + 2 * step, k0 + 3 * step
        assert events == [("hook", a, b), ("flush",), ("hold",), ("clock", a), ("release",),
                          ("grant", b), ("file",)]
    assert clock.k == b == layer.k_now


def test_a_corrupt_index_is_forgotten_at_the_nodes_next_report():
    """A node's last report is its latest, not its largest: a STATUS claiming a sample far
    ahead does not keep the node alive once it has reported again and gone silent."""
    layer = CanLayer(QuietBus(), 512.0, node_lost_s=0.2)
    status_id = icd.STATUS_BASE + icd.NODE_IDS["encoder"]

    def feed(k_now: int, *status_k: int) -> None:
        payloads = [icd.Clock(k_now, 512, icd.HubState.RUNNING).encode(),
                    *(icd.Status(icd.NodeState.OK, 0, k).encode() for k in status_k)]
        rows = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(-1, 8)
        layer._ingest_array(frames_array(np.array([icd.CLOCK] + [status_id] * len(status_k)),
                                         rows))
    try:
        feed(1000, 60_000)  # 115 s ahead of the rig's clock
        assert layer.last_seen_k["encoder"] == 60_000
        feed(1051, 1051)
        assert layer.last_seen_k["encoder"] == 1051
        feed(1051 + 102)
        assert layer.nodes()["encoder"].state is NodeStatus.OK
        feed(1051 + 103)  # 0.2 s of silence
        assert layer.nodes()["encoder"].state is NodeStatus.LOST
    finally:
        layer.close()


class _SentBus(QuietBus):
    """Keeps every batch sent, as (identifier, payload) lists."""

    def __init__(self) -> None:
        super().__init__()
        self.batches: list[list[tuple[int, bytes]]] = []

    def send_many(self, msgs) -> None:
        self.batches.append([(m.arbitration_id, bytes(m.data)) for m in msgs])

    def send(self, msg, timeout=None) -> None:
        self.send_many([msg])


@pytest.mark.parametrize("on_demand", [True, False])
def test_frames_wait_for_the_grant_or_a_wait_in_virtual_time_only(on_demand):
    bus = _SentBus()
    layer = CanLayer(bus, 512.0, read_on_demand=on_demand)
    hb = icd.HostHeartbeat(7, int(icd.HostState.RUNNING)).encode()
    drive = np.arange(16, dtype=np.uint8).reshape(2, 8)
    try:
        layer.send(icd.HOST_HB, hb)
        layer.send_rows(icd.SHK_DRIVE, drive)
        assert len(bus.batches) == (0 if on_demand else 2)
        layer.send(icd.SIM_GRANT, icd.encode_grant(51))
        sent = [f for batch in bus.batches for f in batch]
        assert sent == [(icd.HOST_HB, hb), (icd.SHK_DRIVE, drive[0].tobytes()),
                        (icd.SHK_DRIVE, drive[1].tobytes()),
                        (icd.SIM_GRANT, icd.encode_grant(51))]  # in order, lengths kept
        assert len(bus.batches) == (1 if on_demand else 3)  # the drive rows: one batch
        layer.send(icd.SHK_CMD, icd.ShakerCmd(1, 3).encode())
        assert layer.wait_ack(3, 0.01) is None  # no rig: the wait ends, the command went out
        assert bus.batches[-1] == [(icd.SHK_CMD, icd.ShakerCmd(1, 3).encode())]
    finally:
        layer.close()
        bus.shutdown()


class _BatchBus(QuietBus):
    """Delivers the frame arrays a test queued, one per read (``recv_array``)."""

    def __init__(self) -> None:
        super().__init__()
        self.queued: list[np.ndarray] = []

    def recv_array(self, timeout_s: float) -> np.ndarray:
        if self.queued:
            return self.queued.pop(0)
        time.sleep(min(timeout_s, 0.01))
        return frames_array(np.zeros(0, dtype=int), np.zeros((0, 8), dtype=np.uint8))


def _batch(k_now: int, *, estop: bool, clock_len: int = 8) -> np.ndarray:
    """ENC_DATA for the three samples from ``k_now − 51``, SAFETY, then the CLOCK."""
    enc = icd.encode_triplets(np.array([k_now - 51]), np.array([[10, 20, 30]]))[0]
    rows = np.stack([enc,
                     np.frombuffer(icd.Safety(estop, False, True, False, k_now).encode(),
                                   np.uint8),
                     np.frombuffer(icd.Clock(k_now, 512, icd.HubState.RUNNING).encode(),
                                   np.uint8)])
    return frames_array(np.array([icd.ENC_DATA, icd.SAFETY, icd.CLOCK]), rows,
                        np.array([8, 8, clock_len]))


def test_a_deferred_clock_wait_files_nothing_until_file_read_then_the_same_as_at_once():
    """A virtual clock grants the next step before it files the last one's frames: the wait
    ends when the CLOCK is read, the batch is filed by ``file_read`` (or by the next ordinary
    wait, first), and what is filed is what an ordinary wait would have filed."""
    deferred, direct = _BatchBus(), _BatchBus()
    layers = CanLayer(deferred, 512.0, read_on_demand=True), CanLayer(
        direct, 512.0, read_on_demand=True)
    lay, ref = layers
    try:
        for bus in (deferred, direct):
            bus.queued += [_batch(51, estop=False), _batch(102, estop=True),
                           _batch(999, estop=False, clock_len=4)]  # a CLOCK too short: no k_now
        assert ref.wait_clock(102, 1.0) and ref.k_now == 102
        assert lay.wait_clock(102, 1.0, defer=True)
        assert lay.k_now is None and lay.safety is None  # read, not filed
        assert len(lay.take_data().k) == 0
        lay.file_read()
        assert lay.k_now == 102 and lay.safety.estop
        # the first batch's data came before any CLOCK: unsynced, both ways
        assert ref.take_data().k.tolist() == lay.take_data().k.tolist() == [51]
        # the malformed CLOCK does not count, deferred or not
        assert not lay.wait_clock(999, 0.05, defer=True)
        assert lay.k_now == 102 and not ref.wait_clock(999, 0.05)
        assert lay.wait_ack(1, 0.01) is None  # an ordinary wait files what was read first
        assert not lay.safety.estop and lay.counters == ref.counters
        assert lay.counters["malformed"] == lay.counters["unsynced"] == 1
        assert lay.take_data().k.tolist() == ref.take_data().k.tolist() == [948]
    finally:
        for layer, bus in zip(layers, (deferred, direct)):
            layer.close()
            bus.shutdown()
