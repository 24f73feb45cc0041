from __future__ import annotations

import itertools

import can
import pytest

from sim_hw.pacing import EmbeddedSimRig
from sim_hw.rig import SimRigConfig
from tests.sim.host import Host, free_port

_names = itertools.count()


@pytest.fixture
def make_sim():
    """Start embedded simulated rigs (virtual time) with a struct-level host attached, on the
    in-process frame-array bus (``interface="virtual"``: python-can's own virtual bus)."""
    started: list[tuple[EmbeddedSimRig, can.BusABC]] = []

    def make(config: SimRigConfig = SimRigConfig(), *, setup=None, mavlink: bool = False,
             interface: str = "bdft_inproc"):
        channel = f"test-rig-{next(_names)}"
        port = free_port(2)
        sim = EmbeddedSimRig(config, channel=channel, mavlink_port=port, setup=setup,
                             interface=interface)
        sim.__enter__()
        bus = can.Bus(interface=interface, channel=channel)
        started.append((sim, bus))
        return sim, Host(bus, port if mavlink else None)

    yield make
    for sim, bus in started:
        bus.shutdown()
        sim.close()
        assert sim.runner.error is None, sim.runner.error
