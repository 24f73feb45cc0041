"""CAN frames between two processes: shared-memory rings of SocketCAN frames.

The simulated rig runs in a process of its own (``sim_hw.process``); its CAN bus crosses to
the host through one shared-memory block holding two single-producer, single-consumer rings
(host → rig and rig → host). A record is the 16-byte SocketCAN ``struct can_frame``
(:data:`CAN_FRAME_DTYPE`: ``can_id`` with the EFF/RTR/ERR flag bits, ``len``, two reserved
bytes, ``len8_dlc``, eight data bytes), so a batch is written and read as one numpy copy and
decoded per the ICD on the other side, with no Python object per frame.

Layout of the block: for each ring a 128-byte header — ``head`` (records written, u64, at
offset 0, owned by the producer) and ``tail`` (records read, u64, at offset 64, owned by the
consumer) — followed by ``capacity`` records. A producer copies the records in, then stores
``head``; a consumer loads ``head``, copies the records out, then stores ``tail``. Aligned
8-byte stores are atomic on x86-64 and its total store order keeps these stores in program
order, which is all the protocol needs (other architectures would need fences).

Wake-ups and liveness go through one stream socket pair: after each batch the producer writes
one byte to its end; a consumer that finds its ring empty waits for the socket to become
readable. A byte is never lost (it stays in the socket until read), and end of file on the
socket means the other process is gone — that is how each side notices the other's death.
"""

from __future__ import annotations

import select
import socket
import threading
import time
from collections.abc import Callable
from multiprocessing import shared_memory

import can
import numpy as np
from numpy.typing import NDArray

__all__ = ["CAN_EFF_FLAG", "CAN_ERR_FLAG", "CAN_FRAME_DTYPE", "CAN_RTR_FLAG", "FrameRing",
           "PeerGone", "RingEndpoint", "concat_frames", "frames_array", "frames_from_messages",
           "frames_waiting", "lookup", "messages_from_frames", "publish", "ring_block_size",
           "withdraw"]

CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_FRAME_DTYPE = np.dtype([("can_id", "<u4"), ("len", "u1"), ("pad", "u1"), ("res0", "u1"),
                            ("len8_dlc", "u1"), ("data", "u1", (8,))])
assert CAN_FRAME_DTYPE.itemsize == 16

_HEADER = 128
_TAIL_OFFSET = 64


_published: dict[str, RingEndpoint] = {}


def publish(name: str, endpoint: RingEndpoint) -> None:
    """Make ``endpoint`` the one a bus opened on channel ``name`` in this process uses."""
    _published[name] = endpoint


def withdraw(name: str) -> None:
    _published.pop(name, None)


def lookup(name: str) -> RingEndpoint:
    try:
        return _published[name]
    except KeyError:
        raise ValueError(f"no CAN ring published as {name!r} in this process "
                         f"(known: {sorted(_published)})") from None


_PEER_GONE = "the other end of the CAN ring closed (its process ended)"


class PeerGone(ConnectionError):
    """The process at the other end of the ring closed its socket (it exited or died)."""


def frames_array(can_id: NDArray[np.integer], data: NDArray[np.uint8],
                 length: NDArray[np.integer] | int = 8) -> NDArray:
    """Standard-id frames as a :data:`CAN_FRAME_DTYPE` array (``data``: (n, 8) bytes)."""
    out = np.zeros(len(can_id), dtype=CAN_FRAME_DTYPE)
    out["can_id"] = can_id
    out["len"] = length
    out["data"] = data
    return out


def concat_frames(batches: list[NDArray]) -> NDArray:
    """Frame arrays joined in order, copied as raw records (numpy joins structured arrays
    field by field, several times slower)."""
    if len(batches) == 1:
        return batches[0]
    raw = np.concatenate([np.ascontiguousarray(b).view(np.uint8) for b in batches])
    return raw.view(CAN_FRAME_DTYPE)


def frames_from_messages(msgs: list[can.Message]) -> NDArray:
    """python-can messages as a :data:`CAN_FRAME_DTYPE` array."""
    out = np.zeros(len(msgs), dtype=CAN_FRAME_DTYPE)
    ids, lens, data = out["can_id"], out["len"], out["data"]
    for i, m in enumerate(msgs):
        flags = ((CAN_EFF_FLAG if m.is_extended_id else 0)
                 | (CAN_RTR_FLAG if m.is_remote_frame else 0)
                 | (CAN_ERR_FLAG if m.is_error_frame else 0))
        n = min(len(m.data), 8)
        ids[i] = m.arbitration_id | flags
        lens[i] = n
        data[i, :n] = np.frombuffer(bytes(m.data[:n]), dtype=np.uint8)
    return out


def frames_waiting(recv: Callable[[float], can.Message | None], timeout_s: float,
                   max_frames: int = 4096) -> NDArray:
    """The messages a python-can style ``recv(timeout)`` has waiting (after up to
    ``timeout_s`` for the first; at most ``max_frames``), as a frame array."""
    msgs: list[can.Message] = []
    msg = recv(timeout_s)
    while msg is not None:
        msgs.append(msg)
        if len(msgs) >= max_frames:
            break
        msg = recv(0.0)
    return frames_from_messages(msgs)


def messages_from_frames(frames: NDArray, timestamps_s: NDArray | None = None
                         ) -> list[can.Message]:
    """A :data:`CAN_FRAME_DTYPE` array as python-can messages (``timestamps_s``: one per
    frame, else 0)."""
    payload = frames["data"].tobytes()
    stamps = [0.0] * len(frames) if timestamps_s is None else np.asarray(timestamps_s).tolist()
    out = []
    for i, (cid, n, t) in enumerate(zip(frames["can_id"].tolist(), frames["len"].tolist(),
                                        stamps)):
        out.append(can.Message(
            timestamp=t, arbitration_id=cid & 0x1FFFFFFF, data=payload[8 * i: 8 * i + min(n, 8)],
            is_extended_id=bool(cid & CAN_EFF_FLAG),
            is_remote_frame=bool(cid & CAN_RTR_FLAG),
            is_error_frame=bool(cid & CAN_ERR_FLAG)))
    return out


def ring_block_size(capacity: int) -> int:
    """Bytes of shared memory for two rings of ``capacity`` records each."""
    return 2 * (_HEADER + capacity * CAN_FRAME_DTYPE.itemsize)


class FrameRing:
    """One direction of the block: ``index`` 0 is host → rig, 1 is rig → host."""

    def __init__(self, buf: memoryview, index: int, capacity: int) -> None:
        size = _HEADER + capacity * CAN_FRAME_DTYPE.itemsize
        base = index * size
        self.capacity = capacity
        self._head = np.ndarray((1,), np.uint64, buffer=buf, offset=base)
        self._tail = np.ndarray((1,), np.uint64, buffer=buf, offset=base + _TAIL_OFFSET)
        # copied as raw bytes: a structured-array copy goes field by field
        self._records = np.ndarray((capacity, CAN_FRAME_DTYPE.itemsize), np.uint8, buffer=buf,
                                   offset=base + _HEADER)

    def pending(self) -> int:
        return int(self._head[0]) - int(self._tail[0])

    def free(self) -> int:
        return self.capacity - self.pending()

    def put(self, frames: NDArray) -> None:
        """Copy ``frames`` in (the caller made sure they fit), then publish them."""
        n = len(frames)
        raw = np.ascontiguousarray(frames).view(np.uint8).reshape(n, CAN_FRAME_DTYPE.itemsize)
        head = int(self._head[0])
        i = head % self.capacity
        first = min(n, self.capacity - i)
        self._records[i:i + first] = raw[:first]
        if first < n:
            self._records[:n - first] = raw[first:]
        self._head[0] = head + n

    def take(self) -> NDArray:
        """Every published record, copied out, in order."""
        head, tail = int(self._head[0]), int(self._tail[0])
        n = head - tail
        if n == 0:
            return np.zeros(0, dtype=CAN_FRAME_DTYPE)
        i = tail % self.capacity
        first = min(n, self.capacity - i)
        out = np.empty((n, CAN_FRAME_DTYPE.itemsize), dtype=np.uint8)
        out[:first] = self._records[i:i + first]
        if first < n:
            out[first:] = self._records[:n - first]
        self._tail[0] = head
        return out.view(CAN_FRAME_DTYPE).reshape(n)


class RingEndpoint:
    """One process's side: it sends on one ring, receives on the other, wakes through a socket.

    ``side`` is ``"host"`` or ``"rig"``. The endpoint does not own the shared memory block:
    whoever created it unlinks it.
    """

    def __init__(self, shm: shared_memory.SharedMemory, capacity: int, sock: socket.socket,
                 side: str) -> None:
        if side not in ("host", "rig"):
            raise ValueError(f"ring side {side!r}: 'host' or 'rig'")
        self.shm = shm
        self.sock = sock
        self.sock.setblocking(False)
        out_index = 0 if side == "host" else 1
        self._tx = FrameRing(shm.buf, out_index, capacity)
        self._rx = FrameRing(shm.buf, 1 - out_index, capacity)
        self._send_lock = threading.Lock()  # one producer per ring, whatever the threads
        self.gone = False

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, frames: NDArray, timeout_s: float = 5.0) -> None:
        """Publish ``frames`` in order (waiting while the ring is full) and wake the peer."""
        if self.gone:
            raise PeerGone(_PEER_GONE)
        if not len(frames):
            return
        with self._send_lock:
            self._send(frames, timeout_s)

    def _send(self, frames: NDArray, timeout_s: float) -> None:
        deadline = None
        start = 0
        while start < len(frames):
            room = self._tx.free()
            if room == 0:
                deadline = deadline or time.monotonic() + timeout_s
                if time.monotonic() > deadline:
                    raise TimeoutError("CAN ring full: the other process stopped reading")
                self._wake()
                time.sleep(0.0005)
                continue
            chunk = frames[start:start + room]
            self._tx.put(chunk)
            start += len(chunk)
        self._wake()

    def _wake(self) -> None:
        try:
            self.sock.send(b"\x01")
        except BlockingIOError:
            pass  # the peer has wake-ups waiting already
        except OSError as exc:
            self.gone = True
            raise PeerGone(f"{_PEER_GONE}: {exc.strerror or exc}") from exc

    def receive(self, timeout_s: float | None) -> NDArray:
        """Every frame waiting, after up to ``timeout_s`` for the first; raises
        :class:`PeerGone` once the peer is gone and its frames are all read."""
        frames = self._rx.take()
        if len(frames):
            return frames
        if self.gone:
            raise PeerGone(_PEER_GONE)
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([self.sock], [], [], wait)
            if ready:
                self._drain_wakeups()
            frames = self._rx.take()
            if len(frames):
                return frames
            if self.gone:
                raise PeerGone(_PEER_GONE)
            if deadline is not None and time.monotonic() >= deadline:
                return frames

    def _drain_wakeups(self) -> None:
        try:
            while True:
                got = self.sock.recv(4096)
                if not got:
                    self.gone = True
                    return
                if len(got) < 4096:
                    return
        except BlockingIOError:
            return
        except OSError:
            self.gone = True

    def close(self) -> None:
        """Close the socket (the peer sees end of file) and unmap the block."""
        self.gone = True
        self.sock.close()
        del self._tx, self._rx  # the views must go before the mapping can close
        self.shm.close()
