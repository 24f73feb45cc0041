"""One connection to a rig: CAN layer, streams, clock, heartbeats, shaker and platform.

``RigConnection.open(config, simulated_time=...)`` builds every driver on the transports of a
:class:`~drivers.config.RigConfig`; whether rig time is virtual is decided here, by choosing
the clock, and nowhere else.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from drivers.can_layer import CanLayer
from drivers.clock import HealthSource, HeartbeatThread, RealClock, RigClock, VirtualClock
from drivers.config import RigConfig
from drivers.platform import PlatformDriver
from drivers.shaker import ShakerDriver
from drivers.streams import SensorStreams
from drivers.transport import open_can

__all__ = ["RigConnection"]


@dataclass
class RigConnection:
    config: RigConfig
    layer: CanLayer
    streams: SensorStreams
    clock: RigClock
    health: HealthSource
    shaker: ShakerDriver
    platform: PlatformDriver | None
    _heartbeats: HeartbeatThread | None = field(default=None, repr=False)
    #: one run at a time on this rig (two rigs in one process do not refuse each other)
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    @classmethod
    def open(cls, config: RigConfig, *, simulated_time: bool,
             with_platform: bool = True) -> RigConnection:
        bus = open_can(config.can)
        layer = CanLayer(bus, config.fs_hz, config.limits.node_lost_s,
                         read_on_demand=simulated_time)
        platform = None
        try:
            if with_platform:
                platform = PlatformDriver(config.mavlink, layer, config.limits, config.fs_hz,
                                          paced=not simulated_time, setpoints=config.setpoints)
            health = HealthSource(layer, platform.heartbeat if platform else None,
                                  config.fs_hz, stall_s=None if simulated_time else 0.25)
            clock: RigClock
            heartbeats = None
            if simulated_time:
                clock = VirtualClock(layer, config.fs_hz, config.virtual_time.step_s)
                clock.add_hook(health.tick)
                if platform is not None:  # no threads: the clock's steps write and read it
                    clock.add_flush(platform.stream.flush)
                    clock.add_release(platform.hold, platform.release)
                    clock.add_after_hook(platform.receive)
                    clock.add_late_hook(platform.handle_received)
            else:
                clock = RealClock(layer, config.fs_hz)
                # the loop that advances the clock is the service's: while it steps, it is alive
                clock.add_hook(lambda k_from, k_to: health.feed())
                heartbeats = HeartbeatThread(health).start()
            if platform is not None:
                clock.add_step_limit(platform.max_grant_s)
            clock.start()
            shaker = ShakerDriver(layer, config.limits,
                                  drive_v_per_count=config.calibration.drive_v_per_count,
                                  ack_timeout_s=config.ack_timeout_s)
            streams = SensorStreams(layer, config.calibration)
        except BaseException:
            if platform is not None:
                platform.close()
            layer.close()
            bus.shutdown()
            raise
        return cls(config, layer, streams, clock, health, shaker, platform, heartbeats)

    def close(self) -> None:
        if self._heartbeats is not None:
            self._heartbeats.stop()
        if self.platform is not None:
            self.platform.close()
        self.layer.close()
        self.layer.bus.shutdown()

    def __enter__(self) -> RigConnection:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
