"""Set-up changes, injected faults and the loopback control endpoint."""

from __future__ import annotations

import json
import struct
import urllib.error
import urllib.request

import pytest

from sim_hw.fault_api import ControlServer
from sim_hw.rig import FaultRequest
from tests.sim.host import FS, ID_ENC, ID_SAFETY


def post(port: int, path: str, body) -> tuple[int, dict]:
    req = urllib.request.Request(f"http://127.0.0.1:{port}{path}", method="POST",
                                 data=json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


@pytest.fixture
def control(make_sim):
    sim, host = make_sim()
    server = ControlServer(sim.rig)
    yield sim, host, server.port
    server.shutdown()


def safety_bits(host):
    return [struct.unpack("<BBBBI", d)[:4] for _, d in host.frames[ID_SAFETY]]


def test_setup_change_is_followed_by_a_safety_frame(control):
    sim, host, port = control
    host.grant(FS + 10)
    n_before = len(host.frames[ID_SAFETY])
    code, state = post(port, "/setup", {"hand_on_grip": True, "lever_locked": True})
    assert code == 200 and state["setup"]["lever_locked"] is True
    host.grant(FS + 20)  # no 10 Hz tick in [522, 532): the change itself sends SAFETY
    assert len(host.frames[ID_SAFETY]) == n_before + 1
    assert safety_bits(host)[-1] == (0, 1, 1, 1)
    code, state = post(port, "/estop", {"pressed": True})
    host.grant(FS + 30)
    assert len(host.frames[ID_SAFETY]) == n_before + 2
    assert safety_bits(host)[-1] == (1, 1, 1, 1)


def test_control_endpoint_rejects_bad_requests(control):
    sim, host, port = control
    code, body = post(port, "/setup", {"hand_on_grip": "sometimes"})
    assert code == 400 and "hand_on_grip" in json.dumps(body)
    code, body = post(port, "/fault", {"kind": "node_silent", "node": "flux_capacitor"})
    assert code == 400 and "unknown node" in body["error"]
    code, body = post(port, "/fault", {"kind": "meteor"})
    assert code == 400
    code, body = post(port, "/nowhere", {})
    assert code == 404
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/state", timeout=5) as r:
        assert json.loads(r.read())["k"] == 0


def test_silent_node_stops_sending(control):
    sim, host, port = control
    host.grant(FS)
    n_enc = len(host.frames[ID_ENC])
    assert post(port, "/fault", {"kind": "node_silent", "node": "encoder"})[0] == 200
    host.grant(2 * FS)
    assert len(host.frames[ID_ENC]) == n_enc
    assert len(host.frames[0x181]) == 10  # its STATUS stopped too
    post(port, "/fault", {"kind": "node_silent", "node": "encoder", "on": False})
    host.grant(3 * FS)
    assert len(host.frames[ID_ENC]) > n_enc + 160


def test_node_fault_status_and_garbage_frames(make_sim):
    sim, host = make_sim()
    sim.rig.inject(FaultRequest(kind="node_fault", node="grip_load_cell", error=2))
    sim.rig.inject(FaultRequest(kind="garbage", rate_per_s=200.0))
    host.grant(2 * FS)
    state, err, _, _ = struct.unpack("<BBHI", host.frames[0x183][-1][1])
    assert (state, err) == (3, 2)
    unknown = sum(len(v) for aid, v in host.frames.items() if aid in (0x123, 0x3FF, 0x555, 0x6AB))
    short = sum(1 for v in host.frames.values() for _, d in v if len(d) != 8)
    assert unknown + short > 200  # ≈ 400 expected in 2 s
    assert unknown > 0 and short > 0


def test_rig_counts_bad_host_frames(make_sim):
    sim, host = make_sim()
    host.send(0x211, b"\x01\x02")  # SHK_DRIVE with 2 bytes
    host.send(0x333, bytes(8))
    host.grant(51)
    assert sim.rig.counters["malformed"] == 1 and sim.rig.counters["unknown"] == 1


def test_amplifier_fault_trips_the_module(make_sim):
    sim, host = make_sim()
    host.grant(51)
    assert host.shaker_cmd(1, 1)[2] == 0
    sim.rig.inject(FaultRequest(kind="amplifier"))
    host.grant(FS)
    _, _, state, _ = struct.unpack("<IHBB", host.frames[0x291][-1][1])
    assert state == 3
    assert host.shaker_cmd(2, 2)[2] == 2  # reset refused while the amplifier is faulty
    sim.rig.inject(FaultRequest(kind="amplifier", on=False))
    assert host.shaker_cmd(2, 3)[2] == 0
