"""``bdft_inproc``: a python-can bus between threads of one process, in frame arrays.

python-can's ``virtual`` interface deep-copies every message for every receiver and wakes a
``queue.Queue`` per frame; at the rig's ≈ 2 200 frames per rig second that caps a virtual-time
test near 25× real time. This backend carries batches as SocketCAN frame arrays
(:data:`icd.frame_ring.CAN_FRAME_DTYPE`, the layout the shared-memory rings carry) and hands the
same array to every other endpoint of the channel under one lock per batch. Besides ``send`` and
``recv`` it offers :meth:`InProcBus.send_array` and :meth:`InProcBus.recv_array`, so the host's
CAN layer ingests a batch without a Python object per frame, exactly as it does from the rig in
a process of its own. Senders must not change an array after sending it. It is registered as
the python-can interface ``bdft_inproc``: ``can.Bus(interface="bdft_inproc", channel="rig")``.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any, Iterable

import can
import numpy as np
from numpy.typing import NDArray

from icd import frame_ring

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
        self._rx: deque[NDArray] = deque()  # frame arrays, in order
        self._messages: deque[can.Message] = deque()  # frames already read as messages
        self._ready = threading.Condition()
        self._open = True
        with _channels_lock:
            _channels.setdefault(self._name, []).append(self)

    def _check(self) -> None:
        if not self._open:
            raise can.CanOperationError("bus is shut down")

    def _deliver(self, frames: NDArray) -> None:
        with self._ready:
            self._rx.append(frames)
            self._ready.notify()

    def send_array(self, frames: NDArray) -> None:
        """Deliver a SocketCAN frame array, in order, to every other endpoint of the channel."""
        self._check()
        if not len(frames):
            return
        with _channels_lock:
            peers = list(_channels.get(self._name, ()))
        for peer in peers:
            if peer is not self or self._own:
                peer._deliver(frames)

    def send_many(self, msgs: Iterable[can.Message]) -> None:
        """Deliver several frames, in order, as one batch."""
        self.send_array(frame_ring.frames_from_messages(list(msgs)))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_many((msg,))

    def recv_array(self, timeout: float | None = None) -> NDArray:
        """Every frame waiting (after up to ``timeout`` s for the first), as one frame array."""
        self._check()
        with self._ready:
            if not self._rx:
                self._ready.wait(timeout)
            batches = list(self._rx)
            self._rx.clear()
        if not batches:
            return np.zeros(0, dtype=frame_ring.CAN_FRAME_DTYPE)
        return frame_ring.concat_frames(batches)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._messages:
            self._messages.extend(frame_ring.messages_from_frames(self.recv_array(timeout)))
        return (self._messages.popleft() if self._messages else None), False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """As :meth:`can.BusABC.recv`, without its per-frame logging when no filter is set."""
        if self._filters is None:
            return self._recv_internal(timeout)[0]
        return super().recv(timeout)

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
