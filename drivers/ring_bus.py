"""``bdft_ring``: python-can interface to a rig in another process, over shared-memory rings.

The endpoint (:class:`icd.frame_ring.RingEndpoint`) is made by whoever started the rig process
and published under a channel name with :func:`icd.frame_ring.publish`; the host then opens
``can.Bus(interface="bdft_ring", channel=NAME)`` (CAN URL ``ring://NAME``). Besides the usual
``send``/``recv`` it offers :meth:`RingBus.recv_array`, every waiting frame as one SocketCAN
frame array, which :class:`~drivers.can_layer.CanLayer` ingests without a Python object per
frame. The death of the rig process surfaces as :class:`can.CanOperationError`.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Iterable

import can
from numpy.typing import NDArray

from icd import frame_ring

__all__ = ["RingBus"]


class RingBus(can.BusABC):
    """The host's end of a rig process's CAN rings (see the module docstring)."""

    def __init__(self, channel: Any = None, **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"bdft shared-memory ring {channel!r}"
        self._endpoint = frame_ring.lookup(str(channel))
        self._rx: deque[can.Message] = deque()
        self._open = True

    def _check(self) -> None:
        if not self._open:
            raise can.CanOperationError("bus is shut down")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_many((msg,))

    def send_many(self, msgs: Iterable[can.Message]) -> None:
        """Send several frames in order, as one batch."""
        self.send_array(frame_ring.frames_from_messages(list(msgs)))

    def send_array(self, frames: NDArray) -> None:
        """Send a SocketCAN frame array in order, as one batch."""
        self._check()
        try:
            self._endpoint.send(frames)
        except (frame_ring.PeerGone, TimeoutError) as exc:
            raise can.CanOperationError(f"simulated rig process: {exc}") from exc

    def recv_array(self, timeout: float | None = None) -> NDArray:
        """Every frame waiting (after up to ``timeout`` s for the first), as a frame array."""
        self._check()
        try:
            return self._endpoint.receive(timeout)
        except frame_ring.PeerGone as exc:
            raise can.CanOperationError(f"simulated rig process: {exc}") from exc

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._rx:
            self._rx.extend(frame_ring.messages_from_frames(self.recv_array(timeout)))
        return (self._rx.popleft() if self._rx else None), False

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            super().shutdown()
