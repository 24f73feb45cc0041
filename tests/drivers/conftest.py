from __future__ import annotations

import itertools

import pytest

from drivers.config import RigConfig
from drivers.rig import RigConnection
from sim_hw.model.linear import PhysicalSetup
from sim_hw.pacing import EmbeddedSimRig
from sim_hw.rig import SimRigConfig
from tests.sim.host import free_port

_names = itertools.count()


@pytest.fixture
def connect():
    """An embedded simulated rig (virtual time) and the drivers connected to it."""
    opened: list[tuple[EmbeddedSimRig, RigConnection]] = []

    def make(sim_config: SimRigConfig = SimRigConfig(), *, setup: str = "cd",
             rig_config: RigConfig = RigConfig(), interface: str = "bdft_inproc"):
        channel = f"drv-{next(_names)}"
        port = free_port(2)
        sim = EmbeddedSimRig(sim_config, channel=channel, mavlink_port=port,
                             setup=PhysicalSetup.for_test(setup), interface=interface)
        sim.__enter__()
        scheme = "inproc" if interface == "bdft_inproc" else "virtual"
        cfg = rig_config.model_copy(update={"can": f"{scheme}://{channel}",
                                            "mavlink": f"udpout:127.0.0.1:{port}"})
        rig = RigConnection.open(cfg, simulated_time=True)
        opened.append((sim, rig))
        return sim, rig

    yield make
    for sim, rig in opened:
        rig.close()
        sim.close()
        assert sim.runner.error is None, sim.runner.error
