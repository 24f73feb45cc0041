"""``bdft_inproc``: a python-can bus between threads of one process, without copies.

python-can's ``virtual`` interface deep-copies every message for every receiver and wakes a
``queue.Queue`` per frame; at the rig's ≈ 2 200 frames per rig second that caps a virtual-time
test near 25× real time. This backend hands the same :class:`can.Message` objects to every
other bus on the channel (senders must not mutate a message after sending it, which python-can
code does not do) and delivers a batch under one lock. It is registered as the python-can
interface ``bdft_inproc``: ``can.Bus(interface="bdft_inproc", channel="rig")``.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any, Iterable

import can

__all__ = ["InProcBus"]

_channels: dict[str, list[InProcBus]] = {}
_channels_lock = threading.Lock()


class InProcBus(can.BusABC):
    """One endpoint of an in-process CAN channel (see the module docstring)."""

    def __init__(self, channel: Any = "default", receive_own_messages: bool = False,
                 **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"bdft in-process channel {channel!r}"
        self._name = str(channel)
        self._own = receive_own_messages
        self._rx: deque[can.Message] = deque()
        self._ready = threading.Condition()
        self._open = True
        with _channels_lock:
            _channels.setdefault(self._name, []).append(self)

    def _deliver(self, msgs: list[can.Message]) -> None:
        with self._ready:
            self._rx.extend(msgs)
            self._ready.notify()

    def send_many(self, msgs: Iterable[can.Message]) -> None:
        """Deliver several frames, in order, to every other endpoint of the channel."""
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        batch = list(msgs)
        if not batch:
            return
        with _channels_lock:
            peers = list(_channels.get(self._name, ()))
        for peer in peers:
            if peer is not self or self._own:
                peer._deliver(batch)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_many((msg,))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        try:
            return self._rx.popleft(), False
        except IndexError:
            pass
        with self._ready:
            if not self._rx:
                self._ready.wait(timeout)
            return (self._rx.popleft() if self._rx else None), False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """As :meth:`can.BusABC.recv`, without its per-frame logging when no filter is set."""
        if self._filters is None:
            return self._recv_internal(timeout)[0]
        return super().recv(timeout)

    def recv_many(self, timeout: float | None = None) -> list[can.Message]:
        """Every frame waiting (after up to ``timeout`` s for the first), in order."""
        first = self.recv(timeout)
        if first is None:
            return []
        out = [first]
        rx = self._rx
        while rx:
            out.append(rx.popleft())
        if self._filters is not None:
            out = [m for m in out if self._matches_filters(m)]
        return out

    def shutdown(self) -> None:
        if not self._open:
            return
        self._open = False
        with _channels_lock:
            peers = _channels.get(self._name, [])
            if self in peers:
                peers.remove(self)
            if not peers:
                _channels.pop(self._name, None)
        super().shutdown()
