"""Pacing and transports of the simulated rig: virtual time (SIM_GRANT) or real time.

:class:`SimRigRunner` moves frames between a :class:`~sim_hw.rig.SimRig` and its links — a
python-can bus or a socketcand server for CAN, a pymavlink UDP connection for the platform —
in a thread of its own.

- Virtual time: the rig waits for SIM_GRANT. It reads every host frame in arrival order (they
  were sent before the grant), drains the MAVLink socket, simulates up to ``k_until``, sends
  every frame due, then a CLOCK frame with ``k_now = k_until``. Nothing moves without a grant.
- Real time: every few milliseconds it simulates up to the sample the wall clock has reached.

A host frame is stamped with the rig sample at which the rig reads it: in virtual time that is
the start of the next granted span, so a host should grant spans no longer than its heartbeat
period.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable, Literal, Protocol

from icd import mavlink as mav_icd  # selects MAVLink 2 before pymavlink.mavutil loads

import can  # noqa: E402
from numpy.typing import NDArray  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from icd.frame_ring import concat_frames, frames_waiting  # noqa: E402
from icd.defaults import MAVLINK_PORT  # noqa: E402
from sim_hw.rig import SimRig, SimRigConfig  # noqa: E402

__all__ = ["BusLink", "CanLink", "EmbeddedSimRig", "SimRigRunner", "open_platform_link"]

log = logging.getLogger(__name__)

Mode = Literal["virtual", "realtime"]


class CanLink(Protocol):
    def recv_frames(self, timeout: float) -> NDArray:
        """The host's frames waiting (after up to ``timeout`` s for the first), as a frame
        array."""
    def send_many(self, msgs: list[can.Message]) -> None: ...
    def shutdown(self) -> None: ...


class BusLink:
    """A python-can bus as the rig's CAN link (one that carries frame arrays takes the rig's
    frames as arrays: :meth:`send_frames`)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        if hasattr(bus, "send_array"):
            self.send_frames = bus.send_array

    def recv_frames(self, timeout: float) -> NDArray:
        recv_array = getattr(self.bus, "recv_array", None)
        if recv_array is not None:
            return recv_array(timeout)
        return frames_waiting(self.bus.recv, timeout)

    def send_many(self, msgs: list[can.Message]) -> None:
        batch = getattr(self.bus, "send_many", None)
        if batch is not None:
            batch(msgs)
            return
        for m in msgs:
            self.bus.send(m)

    def shutdown(self) -> None:
        self.bus.shutdown()


def open_platform_link(port: int, host: str = "127.0.0.1"):
    """The platform's MAVLink endpoint: ``udpin`` on loopback, system 1, component 1."""
    return mavutil.mavlink_connection(
        f"udpin:{host}:{port}", source_system=mav_icd.PLATFORM_SYSTEM,
        source_component=mav_icd.PLATFORM_COMPONENT, dialect="common")


class SimRigRunner:
    """Runs a rig against its links in a background thread until :meth:`stop`; in virtual
    time what the platform sends goes out with each flush of CAN frames, just before them."""

    def __init__(self, rig: SimRig, can_link: CanLink, mav_conn, mode: Mode = "virtual",
                 tick_s: float = 0.005) -> None:
        self.rig, self.can, self.mav = rig, can_link, mav_conn
        self._mav_out = mav_icd.DatagramPerFlush(mav_conn, packed=mode == "virtual")
        mav_conn.mav.file = self._mav_out  # the MAVLink encoder the rig's platform sends with
        self.mode: Mode = mode
        self.tick_s = tick_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"sim-rig-{mode}", daemon=True)
        self.error: BaseException | None = None
        self._epoch_k0: float | None = None  # real time: the epoch time of sample 0

    def start(self) -> SimRigRunner:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def _drain_mavlink(self, arrival_k: Callable[[], float] | None = None) -> None:
        """Every datagram waiting, each parsed whole (a host may pack a step's packets into
        one); the messages of a datagram arrived together."""
        while True:
            data = self.mav.recv()
            if not data:
                return
            at = None if arrival_k is None else arrival_k()
            self.rig.handle_mavlink(mav_icd.parse_datagram(self.mav.mav, data), at)

    def _flush(self, clock: bool = False) -> None:
        """Send what the platform wrote, every frame the rig produced, then (``clock``) the
        CLOCK frame closing a grant."""
        self._mav_out.flush()
        if hasattr(self.can, "send_frames"):  # a link that takes frame arrays
            frames, _ = self.rig.take_frame_array()
            if clock:
                frames = concat_frames([frames, self.rig.clock_frame_array()])
            self.can.send_frames(frames)
            return
        msgs = self.rig.take_frames()
        self.can.send_many([*msgs, self.rig.clock_frame()] if clock else msgs)

    def _run(self) -> None:
        try:
            if self.mode == "virtual":
                self._run_virtual()
            else:
                self._run_realtime()
        except BaseException as exc:  # noqa: BLE001 - reported through .error and the log
            self.error = exc
            log.exception("simulated rig stopped on an error")

    def _run_virtual(self) -> None:
        while not self._stop.is_set():
            frames = self.can.recv_frames(0.05)
            while len(frames):
                used, k_until = self.rig.handle_frames(frames)
                frames = frames[used:]
                if k_until is None:
                    if self.rig.has_frames:  # an ACK answers at once
                        self._flush()
                    continue
                self._drain_mavlink()
                if k_until > self.rig.k:
                    self.rig.advance(k_until - self.rig.k)
                self._flush(clock=True)

    def sample_time_s(self, k: int) -> float | None:
        """Real time: the wall-clock time (epoch seconds) at which this rig simulates sample
        ``k``, as a real rig would measure it; None in virtual time or before the start."""
        if self._epoch_k0 is None:
            return None
        return self._epoch_k0 + k / self.rig.fs_hz

    def _run_realtime(self) -> None:
        t0 = time.monotonic()
        k_start = self.rig.k
        fs = self.rig.fs_hz
        self._epoch_k0 = time.time() - (time.monotonic() - t0) - k_start / fs

        def wall_k() -> float:  # the platform's own clock: arrivals are stamped on it
            return k_start + (time.monotonic() - t0) * fs

        while not self._stop.is_set():
            frames = self.can.recv_frames(0.0)
            while len(frames):  # grants mean nothing in real time
                frames = frames[self.rig.handle_frames(frames)[0]:]
            self._drain_mavlink(wall_k)
            target = k_start + int((time.monotonic() - t0) * fs)
            if target > self.rig.k:
                self.rig.advance(target - self.rig.k)
            self._flush()
            self._stop.wait(self.tick_s)


class EmbeddedSimRig:
    """The simulated rig in this process: a python-can bus and MAVLink on loopback.

    ``with EmbeddedSimRig(channel="rig0", mavlink_port=14560) as sim:`` starts it; a host opens
    ``can.Bus(interface="virtual", channel="rig0")`` and ``udpout:127.0.0.1:14560``.
    ``interface="bdft_inproc"`` uses the in-process frame-array bus instead (about 3× faster).
    """

    def __init__(self, config: SimRigConfig = SimRigConfig(), *, channel: str = "bdft-sim",
                 mavlink_port: int = MAVLINK_PORT, mode: Mode = "virtual", setup=None,
                 interface: str = "virtual") -> None:
        self.channel = channel
        self.interface = interface
        self.mavlink_port = mavlink_port
        self._bus = can.Bus(interface=interface, channel=channel, receive_own_messages=False)
        self._mav = open_platform_link(mavlink_port)
        self.rig = SimRig(config, self._mav.mav, setup)
        self.runner = SimRigRunner(self.rig, BusLink(self._bus), self._mav, mode)

    def __enter__(self) -> EmbeddedSimRig:
        self.runner.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.runner.stop()
        self._bus.shutdown()
        self._mav.close()
