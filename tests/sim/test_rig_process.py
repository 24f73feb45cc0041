"""The simulated rig in its own process: the frame rings, the array ingest, same results as the
in-process transport, and supervision (a killed rig ends the run; no process outlives a host)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from multiprocessing import shared_memory

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

import icd
from bench.session import open_session
from drivers.can_layer import CanLayer
from icd import frame_ring
from protocols.definition import load_definition
from protocols.runner import TestRunner
from sim_hw import spawn
from tests.conftest import QuietBus, short_frames

_CAP = 64


def _pair(capacity: int = _CAP):
    shm = shared_memory.SharedMemory(create=True, size=frame_ring.ring_block_size(capacity))
    a, b = socket.socketpair()
    host = frame_ring.RingEndpoint(shm, capacity, a, "host")
    rig = frame_ring.RingEndpoint(shared_memory.SharedMemory(name=shm.name), capacity, b, "rig")
    return shm, host, rig


def _frames(rng: np.random.Generator, n: int) -> np.ndarray:
    return frame_ring.frames_array(rng.integers(0, 0x800, n),
                                   rng.integers(0, 256, (n, 8), dtype=np.uint8),
                                   rng.integers(0, 9, n))


@given(st.lists(st.integers(0, 150), min_size=1, max_size=12), st.integers(0, 2**32 - 1))
@settings(max_examples=40, deadline=None)
def test_ring_delivers_every_frame_once_in_order_across_wraps(batches, seed):
    rng = np.random.default_rng(seed)
    shm, host, rig = _pair()
    try:
        sent, got = [], []
        for n in batches:
            f = _frames(rng, n)
            if n > _CAP:  # bigger than the ring: the writer would wait for a reader
                with pytest.raises(TimeoutError):
                    host.send(f, timeout_s=0.005)
                got.append(rig.receive(0.0))  # what fitted arrived, in order
                sent.append(f[:_CAP])
                continue
            host.send(f)
            sent.append(f)
            got.append(rig.receive(1.0 if n else 0.0))
        assert np.concatenate(got).tobytes() == np.concatenate(sent).tobytes()
    finally:
        rig.close()
        host.close()
        shm.unlink()


def test_frame_arrays_join_record_for_record():
    rng = np.random.default_rng(3)
    batches = [_frames(rng, n) for n in (5, 0, 1, 17)]
    joined = frame_ring.concat_frames(batches)
    assert joined.dtype == frame_ring.CAN_FRAME_DTYPE
    assert joined.tobytes() == np.concatenate(batches).tobytes()
    assert frame_ring.concat_frames(batches[3:]) is batches[3]


def test_threads_sending_on_one_endpoint_lose_and_repeat_nothing():
    """The host sends from several threads (run loop, heartbeats in real time): every frame
    arrives once, each thread's in its own order."""
    import threading

    shm, host, rig = _pair(8192)
    switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # threads interleave inside a send if they can
    try:
        def send(tag: int) -> None:
            for i in range(2000):
                f = frame_ring.frames_array(np.array([tag]), np.zeros((1, 8), dtype=np.uint8))
                f["data"][0, :2] = np.frombuffer(np.uint16(i).tobytes(), dtype=np.uint8)
                host.send(f)

        threads = [threading.Thread(target=send, args=(tag,)) for tag in (0x100, 0x200)]
        for t in threads:
            t.start()
        got = []
        deadline = time.monotonic() + 20.0
        while sum(len(g) for g in got) < 4000 and time.monotonic() < deadline:
            got.append(rig.receive(2.0))
        for t in threads:
            t.join()
        frames = np.concatenate(got)
        for tag in (0x100, 0x200):
            seq = frames["data"][frames["can_id"] == tag][:, :2].copy().view("<u2").ravel()
            assert seq.tolist() == list(range(2000))
    finally:
        sys.setswitchinterval(switch)
        rig.close()
        host.close()
        shm.unlink()


def test_a_closed_peer_is_seen_as_gone_after_its_last_frames():
    shm, host, rig = _pair()
    try:
        f = _frames(np.random.default_rng(1), 5)
        host.send(f)
        host.close()
        assert rig.receive(1.0).tobytes() == f.tobytes()  # nothing already sent is lost
        with pytest.raises(frame_ring.PeerGone):
            rig.receive(1.0)
        with pytest.raises(frame_ring.PeerGone):
            rig.send(f)
    finally:
        rig.close()
        shm.unlink()


def _ingest_both(frames: np.ndarray) -> tuple[CanLayer, CanLayer]:
    by_frame, by_batch = CanLayer(QuietBus(), 512.0), CanLayer(QuietBus(), 512.0)
    try:
        for i in range(len(frames)):
            by_frame._ingest_array(frames[i:i + 1])
        by_batch._ingest_array(frames)
    finally:
        for layer in (by_frame, by_batch):
            layer.close()
            layer.bus.shutdown()
    return by_frame, by_batch


_IDS = [icd.CLOCK, icd.SAFETY, icd.ENC_DATA, icd.FORCE_DATA, icd.ACC_DATA, icd.FT6_A, icd.FT6_B,
        icd.SHK_MON, icd.STATUS_BASE + 1, icd.STATUS_BASE + 4, icd.SHK_BUF, icd.SHK_ACK,
        icd.HOST_HB, 0x123]


@given(st.lists(st.tuples(st.sampled_from(_IDS), st.integers(0, 2**16 - 1),
                          st.sampled_from([8, 8, 8, 8, 3]), st.booleans()),
                min_size=1, max_size=80))
@settings(max_examples=60, deadline=None)
def test_batch_ingest_equals_frame_by_frame_ingest(spec):
    """Filing a batch at once changes nothing: same streams, references, node times, CLOCK
    marks, counters and decoded state as one frame at a time (CLOCK frames move k_now
    mid-batch)."""
    n = len(spec)
    frames = np.zeros(n, dtype=frame_ring.CAN_FRAME_DTYPE)
    k_clock = 70_000
    for i, (aid, k16, length, extended) in enumerate(spec):
        if aid == icd.CLOCK:
            k_clock += 51
            payload = icd.Clock(k_clock, 512, icd.HubState.RUNNING).encode()
        elif aid in (icd.SAFETY, icd.SHK_BUF, icd.SHK_ACK) or aid >= icd.STATUS_BASE:
            payload = bytes(8) if aid != icd.STATUS_BASE + 1 else icd.Status(1, 0, k16).encode()
        else:
            payload = icd.encode_triplet(k16, 1, -2, 3)
        frames["can_id"][i] = aid | (frame_ring.CAN_EFF_FLAG if extended and i % 5 == 0 else 0)
        frames["len"][i] = length
        frames["data"][i] = np.frombuffer(payload, dtype=np.uint8)
    a, b = _ingest_both(frames)
    assert a.counters == b.counters
    assert a.k_now == b.k_now and a.last_seen_k == b.last_seen_k
    assert a.status == b.status and a.safety == b.safety
    clocks = list(range(70_051, k_clock + 1, 51))
    for until in [*clocks[-40:], None]:  # what arrived before each CLOCK, then the rest
        da, db = a.take_data(until), b.take_data(until)
        assert np.array_equal(da.stream, db.stream)
        assert np.array_equal(da.k, db.k) and np.array_equal(da.v, db.v)


def _run(transport: str, test: str, tmp_path, on_event=None, averages: int = 4):
    with open_session(sim="fast", seed=11, transport=transport) as s:
        d = short_frames(load_definition(test).with_acquisition(averages=averages))
        result = TestRunner(s.rig, s.operator, tmp_path / transport, seed=2,
                            on_event=on_event).run(d, {"code": "S01"}, "r")
        return result, s


@pytest.mark.parametrize("test", ["cd", "bdft"])
def test_same_seed_same_result_whatever_the_transport(tmp_path, test):
    threaded, _ = _run("thread", test, tmp_path)
    separate, _ = _run("process", test, tmp_path)
    assert threaded.state == separate.state == "done"
    assert np.array_equal(threaded.frf.h1, separate.frf.h1)
    assert np.array_equal(threaded.frf.coherence, separate.frf.coherence)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead too
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.parametrize("test", ["cd", "bdft"])  # bdft: steps granted in two halves
def test_a_killed_rig_process_ends_the_run_as_a_rig_fault(tmp_path, test):
    killed: dict[str, float] = {}
    session_box = {}

    def on_event(ev):
        if ev.get("type") == "progress" and ev.get("averages") == 1 and not killed:
            killed["t"] = time.monotonic()
            os.kill(session_box["s"].sim.pid, signal.SIGKILL)

    with open_session(sim="fast", seed=11, transport="process") as s:
        session_box["s"] = s
        d = short_frames(load_definition(test).with_acquisition(averages=6))
        result = TestRunner(s.rig, s.operator, tmp_path, seed=2, on_event=on_event).run(
            d, {"code": "S01"}, "killed")
        ended = time.monotonic()
        pid = s.sim.pid
    assert result.state == "aborted"
    assert "link to the rig lost" in result.reason and "process ended" in result.reason
    assert ended - killed["t"] < 0.5
    with open(result.recording, "rb") as f:  # closed properly, the outcome says why
        outcome = {m.name: m.metadata for m in make_reader(f).iter_metadata()}["outcome"]
    assert outcome["state"] == "aborted" and "link to the rig lost" in outcome["reason"]
    assert not _alive(pid)


_HOST = """
import sys, time
from bench.session import open_session
from protocols.definition import load_definition
from protocols.runner import TestRunner
with open_session(sim="fast", seed=1, transport="process") as s:
    print(s.sim.pid, s.sim.endpoint.shm.name.lstrip("/"), flush=True)
    d = load_definition("bdft").with_acquisition(averages=60)  # acquiring after 4 frames
    def on_event(ev):
        if ev.get("type") == "progress" and ev.get("averages") == 1:
            print("acquiring", flush=True)
    TestRunner(s.rig, s.operator, sys.argv[1], seed=1, on_event=on_event).run(
        d, {"code": "S01"}, "r")
"""


@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGKILL])
def test_no_rig_process_outlives_its_host(tmp_path, how):
    host = subprocess.Popen([sys.executable, "-c", _HOST, str(tmp_path)],
                            stdout=subprocess.PIPE, text=True)
    try:
        pid, shm_name = host.stdout.readline().split()
        rig_pid = int(pid)
        assert host.stdout.readline().strip() == "acquiring"  # mid-run: the first average is in
        assert _alive(rig_pid) and host.poll() is None
        host.send_signal(how)
        host.wait(timeout=20)
        deadline = time.monotonic() + 5.0
        while _alive(rig_pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(rig_pid)
        # (its own block: another test's rig process may be starting meanwhile)
        assert not os.path.exists(f"/dev/shm/{shm_name}")
    finally:
        if host.poll() is None:
            host.kill()


def test_a_prestarted_rig_process_is_the_one_the_next_session_takes(tmp_path):
    spare = spawn.prestart()
    assert spawn.prestart() is spare  # one spare at a time
    with open_session(sim="fast", seed=3, transport="process") as s:
        assert s.sim.pid == spare.process.pid
        d = short_frames(load_definition("cd").with_acquisition(averages=2))
        result = TestRunner(s.rig, s.operator, tmp_path, seed=3).run(d, {"code": "S01"}, "r")
    assert result.state == "done"
    assert not _alive(spare.process.pid)
    with open_session(sim="fast", seed=3, transport="process") as s:  # taken once only
        assert s.sim.pid != spare.process.pid


_SPARE_HOST = """
import sys, time
from sim_hw import spawn
print(spawn.prestart().process.pid, flush=True)
time.sleep(float(sys.argv[1]))
"""


@pytest.mark.parametrize("how", ["exit", signal.SIGKILL])
def test_a_spare_rig_process_nobody_took_ends_with_its_host(how):
    host = subprocess.Popen([sys.executable, "-c", _SPARE_HOST, "0" if how == "exit" else "60"],
                            stdout=subprocess.PIPE, text=True)
    try:
        rig_pid = int(host.stdout.readline())
        if how != "exit":
            host.send_signal(how)
        assert host.wait(timeout=20) == (0 if how == "exit" else -how)
        deadline = time.monotonic() + 5.0
        while _alive(rig_pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(rig_pid)
    finally:
        if host.poll() is None:
            host.kill()
