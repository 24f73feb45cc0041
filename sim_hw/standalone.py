"""The simulated rig as its own process: socketcand, MAVLink UDP and the control endpoint.

``bench sim-rig`` runs :func:`serve` until SIGINT or SIGTERM, then closes every socket and
returns, leaving no thread or port behind.
"""

from __future__ import annotations

import logging
import signal
import time

from sim_hw.fault_api import ControlServer
from sim_hw.model.linear import PhysicalSetup
from sim_hw.rig import SimRig, SimRigConfig
from sim_hw.pacing import Mode, SimRigRunner, open_platform_link
from sim_hw.socketcand import SocketcandServer

__all__ = ["StandaloneRig", "serve"]

log = logging.getLogger(__name__)


class StandaloneRig:
    """Every server of the standalone rig, started together and stopped together."""

    def __init__(self, config: SimRigConfig, *, mode: Mode, can_port: int, mavlink_port: int,
                 control_port: int, setup: PhysicalSetup | None = None,
                 host: str = "127.0.0.1") -> None:
        self.can = SocketcandServer(host, can_port)
        self.mav = open_platform_link(mavlink_port, host)
        self.rig = SimRig(config, self.mav.mav, setup)
        self.control = ControlServer(self.rig, host, control_port)
        self.runner = SimRigRunner(self.rig, self.can, self.mav, mode).start()

    def close(self) -> None:
        self.runner.stop()
        self.control.shutdown()
        self.can.shutdown()
        self.mav.close()


def serve(config: SimRigConfig, *, mode: Mode, can_port: int, mavlink_port: int,
          control_port: int, setup: PhysicalSetup | None = None) -> None:
    """Run until SIGINT/SIGTERM (see module docstring)."""
    # A signal handler runs between two bytecodes of the main thread, possibly while that thread
    # holds an Event's internal lock, so it only appends to a list: Event.set() could deadlock.
    received: list[int] = []
    previous = {s: signal.signal(s, lambda signum, _frame: received.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    rig = StandaloneRig(config, mode=mode, can_port=can_port, mavlink_port=mavlink_port,
                        control_port=control_port, setup=setup)
    print(
        f"sim-rig {mode}: socketcand 127.0.0.1:{rig.can.port} channel can0, MAVLink udpin "
        f"127.0.0.1:{mavlink_port}, control http://127.0.0.1:{rig.control.port}",
        flush=True,
    )
    try:
        while not received:
            time.sleep(0.1)
            if not rig.runner.alive:
                raise RuntimeError(f"rig runner stopped: {rig.runner.error!r}")
    finally:
        rig.close()
        for s, h in previous.items():
            signal.signal(s, h)
        print("sim-rig stopped", flush=True)
