"""The in-process python-can backend, which carries frame arrays."""

from __future__ import annotations

import threading

import can
import pytest

from sim_hw.pacing import EmbeddedSimRig
from tests.sim.host import ID_CLOCK, ID_FT6A, Host, free_port


def test_frames_reach_every_other_endpoint_in_order():
    a = can.Bus(interface="bdft_inproc", channel="t-inproc")
    b = can.Bus(interface="bdft_inproc", channel="t-inproc")
    c = can.Bus(interface="bdft_inproc", channel="t-inproc")
    try:
        msgs = [can.Message(arbitration_id=0x100 + i, data=bytes([i]), is_extended_id=False)
                for i in range(5)]
        a.send_many(msgs)
        assert a.recv(0.0) is None  # no echo of its own frames
        frames = b.recv_array(0.1)
        assert (frames["can_id"] == [0x100 + i for i in range(5)]).all()
        assert frames["len"].tolist() == [1] * 5 and frames["data"][:, 0].tolist() == [0, 1, 2, 3, 4]
        assert [c.recv(0.1).arbitration_id for _ in range(5)] == [0x100 + i for i in range(5)]
        assert b.recv(0.01) is None
        b.set_filters([{"can_id": 0x102, "can_mask": 0x7FF}])
        a.send_many(msgs)
        assert [b.recv(0.1).arbitration_id, b.recv(0.01)] == [0x102, None]
    finally:
        for bus in (a, b, c):
            bus.shutdown()
    with pytest.raises(can.CanOperationError):
        a.send(msgs[0])


def test_recv_waits_for_a_frame_from_another_thread():
    a = can.Bus(interface="bdft_inproc", channel="t-inproc-wait")
    b = can.Bus(interface="bdft_inproc", channel="t-inproc-wait")
    try:
        timer = threading.Timer(0.05, a.send, args=(can.Message(arbitration_id=0x7, data=b""),))
        timer.start()
        m = b.recv(2.0)
        assert m is not None and m.arbitration_id == 0x7
    finally:
        a.shutdown()
        b.shutdown()


def test_embedded_rig_on_the_inproc_bus_sends_the_same_frames():
    with EmbeddedSimRig(channel="t-inproc-rig", mavlink_port=free_port(2),
                        interface="bdft_inproc") as sim:
        bus = can.Bus(interface="bdft_inproc", channel="t-inproc-rig")
        host = Host(bus)
        host.grant(512, span=512)
        bus.shutdown()
    assert len(host.frames[ID_FT6A]) == 512 and len(host.frames[ID_CLOCK]) == 11
