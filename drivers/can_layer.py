"""The host's CAN layer: one reader thread, ICD decoding, sample-index unwrapping, supervision.

A :class:`can.Notifier` runs the bus's reader thread and hands every frame to
:class:`CanLayer` (on a bus that delivers batches, ``recv_many``, the layer's own reader thread
takes whole batches instead; on one that delivers SocketCAN frame arrays, ``recv_array``, the
data frames of a batch are filed as arrays, without a Python object per frame). If the bus
fails (the rig process died), :attr:`CanLayer.link_error` says why and clock waits end at
once. Control frames (CLOCK, SAFETY, STATUS, SHK_ACK, SHK_BUF) are decoded at once; sensor
data frames are only filed, with the rig time they arrived at, and decoded in bulk
by numpy when a consumer takes them (:meth:`CanLayer.take`): that keeps the per-frame cost to a
dictionary lookup and two list appends.

Sample indices: data frames carry the low 16 bits ``k16``; each is unwrapped against the last
CLOCK's full ``k_now`` (the nearest index with those low bits). Frames that arrive before the
first CLOCK cannot be placed and are counted as ``unsynced``.

Supervision (rig-icd.md §3): a node is lost once the rig time (the last CLOCK's ``k_now``) has
moved ``node_lost_s`` past the last sample index it reported (a data frame's last sample, a
STATUS frame's ``k_now``); its STATUS state and error code are kept as reported.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from enum import StrEnum

import can
import numpy as np
from numpy.typing import NDArray

import icd
from icd.frame_ring import CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_RTR_FLAG, frames_array

__all__ = ["DATA_IDS", "NODE_FAILED", "NODE_FRAMES", "CanLayer", "NodeHealth", "NodeStatus",
           "RigLinkLost"]

#: Sensor data frames decoded in bulk; each payload is k16 + three int16.
DATA_IDS = icd.DATA_IDS

#: Which frames show that a node is alive.
NODE_FRAMES: dict[str, tuple[int, ...]] = {
    "encoder": (icd.ENC_DATA,),
    "stinger_load_cell": (icd.FORCE_DATA,),
    "grip_load_cell": (icd.FT6_A, icd.FT6_B),
    "seat_accelerometer": (icd.ACC_DATA,),
    "shaker_module": (icd.SHK_MON, icd.SHK_BUF, icd.SHK_ACK),
    "hub": (icd.CLOCK,),
    "safety": (icd.SAFETY,),
}

#: index of the last sample a data frame carries, relative to its k16
_LAST_OFFSET = {icd.ENC_DATA: 2, icd.FORCE_DATA: 2, icd.ACC_DATA: 2, icd.FT6_A: 0,
                icd.FT6_B: 0, icd.SHK_MON: 0}
_STATUS_NODE = {icd.STATUS_BASE + n: name for name, n in icd.NODE_IDS.items()}
_FRAME_NODE = {aid: name for name, ids in NODE_FRAMES.items() for aid in ids}
_FRAME_NODE.update(_STATUS_NODE)
_IS_DATA = np.zeros(0x800, dtype=bool)  # standard identifier → is a bulk data frame
_IS_DATA[list(DATA_IDS)] = True
_FLAGS = CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG


class RigLinkLost(RuntimeError):
    """The host can no longer talk to the rig: its bus failed or its hub clock stopped."""


class NodeStatus(StrEnum):
    """A node's health as the host judges it: the state its STATUS frame reports (the ICD's
    :class:`~icd.frames.NodeState`, by name), or lost (silent too long) or missing (never
    heard). A state the ICD does not define counts as a fault."""

    BOOT = "boot"
    OK = "ok"
    WARNING = "warning"
    FAULT = "fault"
    LOST = "lost"
    MISSING = "missing"

    @classmethod
    def reported(cls, code: int) -> NodeStatus:
        try:
            return cls(icd.NodeState(code).name.lower())
        except ValueError:
            return cls.FAULT


#: What ends a run: the node cannot be trusted.
NODE_FAILED = frozenset({NodeStatus.FAULT, NodeStatus.LOST, NodeStatus.MISSING})


@dataclass(frozen=True)
class NodeHealth:
    """What the host knows of one node."""

    name: str
    state: NodeStatus
    error: str  # none / sensor_open / over_range / internal
    last_k: int | None


class CanLayer(can.Listener):
    """Decodes and supervises everything the rig sends on one bus."""

    def __init__(self, bus: can.BusABC, fs_hz: float, node_lost_s: float = 0.2) -> None:
        self.bus = bus
        self.fs_hz = float(fs_hz)
        self.node_lost_n = int(round(node_lost_s * fs_hz))
        self._lock = threading.Lock()
        self._clock_changed = threading.Condition(self._lock)
        self._ack_arrived = threading.Condition(self._lock)
        self._data: dict[int, list[bytes]] = {aid: [] for aid in DATA_IDS}
        self._kref: dict[int, list[int]] = {aid: [] for aid in DATA_IDS}
        # per CLOCK k_now (the first frame with that value): how many chunks and frames of
        # each data stream had arrived before it, so a consumer can stop at that CLOCK
        self._marks: dict[int, dict[int, tuple[int, int]]] = {}
        self.k_now: int | None = None
        self.k_now_wall_s: float | None = None  # time.monotonic() when k_now last changed
        self.hub_state: int | None = None
        self.safety: icd.Safety | None = None
        self.shaker_buffer: icd.ShakerBuffer | None = None
        self.shaker_module_state: int | None = None  # latest of SHK_BUF and SHK_ACK
        self._acks: dict[int, icd.ShakerAck] = {}
        self.status: dict[str, icd.Status] = {}
        self.last_seen_k: dict[str, int] = {}
        self.counters = {"frames": 0, "malformed": 0, "unknown": 0, "unsynced": 0}
        self._handlers = {
            icd.CLOCK: self._on_clock,
            icd.SAFETY: self._on_safety,
            icd.SHK_ACK: self._on_ack,
            icd.SHK_BUF: self._on_buffer,
            **{aid: self._on_status for aid in _STATUS_NODE},
        }
        self.link_error: str | None = None
        self._stop = threading.Event()
        if hasattr(bus, "recv_array"):  # frame arrays: read and file them in our own thread
            self.notifier = None
            self._reader = threading.Thread(target=self._read_batches, daemon=True,
                                            args=(bus.recv_array, self._ingest_array),
                                            name="can-reader")
            self._reader.start()
        elif hasattr(bus, "recv_many"):  # a batching bus: read whole batches in our own thread
            self.notifier = None
            self._reader = threading.Thread(target=self._read_batches, daemon=True,
                                            args=(bus.recv_many, self._ingest),
                                            name="can-reader")
            self._reader.start()
        else:
            self.notifier = can.Notifier(bus, [self], timeout=0.05)

    def _read_batches(self, receive, handle) -> None:
        while not self._stop.is_set():
            try:
                batch = receive(0.05)
            except can.CanError as exc:
                if not self._stop.is_set():
                    self._link_failed(str(exc))
                return
            if len(batch):
                handle(batch)

    def _link_failed(self, why: str) -> None:
        with self._lock:
            self.link_error = why
            self._clock_changed.notify_all()
            self._ack_arrived.notify_all()

    # -- reader thread -----------------------------------------------------------------------

    def on_message_received(self, msg: can.Message) -> None:
        self._ingest((msg,))

    def _ingest(self, batch) -> None:
        """File or decode a batch of frames under one acquisition of the lock."""
        data_store, krefs, handlers = self._data, self._kref, self._handlers
        counters, unwrap = self.counters, icd.unwrap_k16
        with self._lock:
            counters["frames"] += len(batch)
            for msg in batch:
                aid = msg.arbitration_id
                data = msg.data
                if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
                    counters["malformed"] += 1
                    continue
                store = data_store.get(aid)
                if store is not None:
                    if len(data) != 8:
                        counters["malformed"] += 1
                    elif self.k_now is None:
                        counters["unsynced"] += 1
                    else:
                        store.append(bytes(data))
                        kref = self.k_now
                        krefs[aid].append(kref)
                        k = unwrap(data[0] | (data[1] << 8), kref)
                        self.last_seen_k[_FRAME_NODE[aid]] = k + _LAST_OFFSET[aid]
                    continue
                handler = handlers.get(aid)
                if handler is None:
                    if aid not in icd.HOST_IDS:
                        counters["unknown"] += 1
                elif len(data) != 8:
                    counters["malformed"] += 1
                else:
                    handler(aid, bytes(data))

    def _ingest_array(self, frames: NDArray) -> None:
        """:meth:`_ingest` for a SocketCAN frame array: runs of data frames are filed as arrays
        (same result as frame by frame), every other frame is handled on its own, in order."""
        ids = frames["can_id"]
        # a flag bit (or an extended identifier) makes the id fall outside the table
        is_data = (ids < 0x800) & _IS_DATA[np.minimum(ids, 0x7FF)]
        with self._lock:
            self.counters["frames"] += len(frames)
            start = 0
            for j in [*np.flatnonzero(~is_data).tolist(), len(frames)]:
                if j > start:
                    self._file_data(frames[start:j])
                if j < len(frames):
                    self._ingest_control(int(ids[j]), frames[j])
                start = j + 1

    def _ingest_control(self, can_id: int, frame) -> None:
        if can_id & _FLAGS:
            self.counters["malformed"] += 1
            return
        handler = self._handlers.get(can_id)
        if handler is None:
            if can_id not in icd.HOST_IDS:
                self.counters["unknown"] += 1
        elif frame["len"] != 8:
            self.counters["malformed"] += 1
        else:
            handler(can_id, frame["data"].tobytes())

    def _file_data(self, run: NDArray) -> None:
        good = run["len"] == 8
        self.counters["malformed"] += int(run.size - np.count_nonzero(good))
        run = run[good]
        if not run.size:
            return
        if self.k_now is None:
            self.counters["unsynced"] += int(run.size)
            return
        kref = self.k_now
        ids = run["can_id"]
        order = np.argsort(ids, kind="stable")  # by identifier, arrival order kept within
        data = run["data"][order]
        sorted_ids = ids[order]
        starts = [0, *(np.flatnonzero(np.diff(sorted_ids)) + 1).tolist(), len(order)]
        last_at: dict[str, tuple[int, int]] = {}  # node → (position, last sample)
        for lo, hi in zip(starts[:-1], starts[1:]):
            aid = int(sorted_ids[lo])
            self._data[aid].append(data[lo:hi].tobytes())
            self._kref[aid].extend([kref] * (hi - lo))
            pos = int(order[hi - 1])
            k16 = int(data[hi - 1, 0]) | (int(data[hi - 1, 1]) << 8)
            node = _FRAME_NODE[aid]
            if node not in last_at or last_at[node][0] < pos:
                last_at[node] = (pos, icd.unwrap_k16(k16, kref) + _LAST_OFFSET[aid])
        for node, (_, k) in last_at.items():
            self.last_seen_k[node] = k

    def on_error(self, exc: Exception) -> None:
        with self._lock:
            self.counters["malformed"] += 1

    def _on_clock(self, aid: int, data: bytes) -> None:
        c = icd.Clock.decode(data)
        if c.k_now not in self._marks:
            self._marks[c.k_now] = {a: (len(self._data[a]), len(self._kref[a]))
                                    for a in DATA_IDS}
            if len(self._marks) > 64:  # nobody stops at CLOCKs this old
                for k in sorted(self._marks)[:-32]:
                    del self._marks[k]
        self.k_now, self.hub_state = c.k_now, c.hub_state
        self.k_now_wall_s = time.monotonic()
        self.last_seen_k["hub"] = c.k_now
        self._clock_changed.notify_all()

    def _on_safety(self, aid: int, data: bytes) -> None:
        self.safety = icd.Safety.decode(data)
        self.last_seen_k["safety"] = self.safety.k_now

    def _on_ack(self, aid: int, data: bytes) -> None:
        ack = icd.ShakerAck.decode(data)
        self._acks[ack.seq] = ack
        self.shaker_module_state = ack.module_state
        if self.k_now is not None:
            self.last_seen_k["shaker_module"] = self.k_now
        self._ack_arrived.notify_all()

    def _on_buffer(self, aid: int, data: bytes) -> None:
        self.shaker_buffer = icd.ShakerBuffer.decode(data)
        self.shaker_module_state = self.shaker_buffer.module_state
        if self.k_now is not None:
            self.last_seen_k["shaker_module"] = self.k_now

    def _on_status(self, aid: int, data: bytes) -> None:
        node = _STATUS_NODE[aid]
        st = icd.Status.decode(data)
        self.status[node] = st
        self.last_seen_k[node] = max(self.last_seen_k.get(node, 0), st.k_now)

    # -- consumers ---------------------------------------------------------------------------

    def take(self, aid: int, until_clock_k: int | None = None
             ) -> tuple[NDArray[np.int64], NDArray[np.int16]]:
        """Every frame of data stream ``aid`` since the last call: (full k of the first sample
        of each frame, raw values (frames, 3)). With ``until_clock_k``, only the frames that
        arrived before the CLOCK frame reporting that ``k_now`` (all of them if no such CLOCK
        arrived): in virtual time, the frames of the grants up to that sample and none of a
        grant still being simulated."""
        with self._lock:
            mark = None if until_clock_k is None else self._marks.get(until_clock_k)
            if mark is None:
                payloads, krefs = self._data[aid], self._kref[aid]
                self._data[aid], self._kref[aid] = [], []
                self._shift_marks(aid, len(payloads), len(krefs))
            else:
                chunks, frames = mark[aid]
                payloads, krefs = self._data[aid][:chunks], self._kref[aid][:frames]
                del self._data[aid][:chunks], self._kref[aid][:frames]
                self._shift_marks(aid, chunks, frames)
            if until_clock_k is not None:  # consumers stop at later CLOCKs from now on
                for k in [k for k in self._marks if k < until_clock_k]:
                    del self._marks[k]
        if not payloads:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 3), dtype=np.int16)
        rec = np.frombuffer(b"".join(payloads), dtype=icd.TRIPLET_DTYPE)
        return icd.unwrap_k16_array(rec["k"], np.asarray(krefs, dtype=np.int64)), rec["v"]

    def _shift_marks(self, aid: int, chunks: int, frames: int) -> None:
        for mark in self._marks.values():
            c, f = mark[aid]
            mark[aid] = (max(0, c - chunks), max(0, f - frames))

    def wait_clock(self, k_target: int, timeout_s: float) -> bool:
        """Block until a CLOCK frame reports ``k_now ≥ k_target`` (wall-clock timeout)."""
        with self._clock_changed:
            return self._clock_changed.wait_for(
                lambda: self.link_error is not None
                or (self.k_now is not None and self.k_now >= k_target), timeout_s
            ) and self.link_error is None

    def wait_ack(self, seq: int, timeout_s: float) -> icd.ShakerAck | None:
        with self._ack_arrived:
            self._ack_arrived.wait_for(lambda: seq in self._acks or self.link_error is not None,
                                       timeout_s)
            return self._acks.pop(seq, None)

    def nodes(self) -> dict[str, NodeHealth]:
        """Health of every ICD node at the current rig time."""
        with self._lock:
            k_now = self.k_now
            out = {}
            for name in icd.NODE_IDS:
                last = self.last_seen_k.get(name)
                st = self.status.get(name)
                if last is None:
                    state = NodeStatus.MISSING
                elif k_now is not None and k_now - last > self.node_lost_n:
                    state = NodeStatus.LOST
                elif st is None:
                    state = NodeStatus.OK
                else:
                    state = NodeStatus.reported(st.state)
                error = icd.state_name(icd.NodeError, st.error) if st is not None else "none"
                out[name] = NodeHealth(name, state, error, last)
            return out

    def send(self, aid: int, data: bytes) -> None:
        if self.link_error is not None:
            raise RigLinkLost(f"CAN link to the rig lost: {self.link_error}")
        try:
            self.bus.send(can.Message(arbitration_id=aid, data=data, is_extended_id=False))
        except can.CanError as exc:
            self._link_failed(str(exc))
            raise RigLinkLost(f"CAN link to the rig lost: {exc}") from exc

    def send_rows(self, aid: int, rows: NDArray[np.uint8]) -> None:
        """Send ``len(rows)`` frames of one identifier, in order (``rows``: (n, 8) payloads),
        as one batch where the bus takes batches."""
        if self.link_error is not None:
            raise RigLinkLost(f"CAN link to the rig lost: {self.link_error}")
        send_array = getattr(self.bus, "send_array", None)
        try:
            if send_array is not None:
                send_array(frames_array(np.full(len(rows), aid), rows))
                return
            payload = np.ascontiguousarray(rows, dtype=np.uint8).tobytes()
            msgs = [can.Message(arbitration_id=aid, data=payload[8 * i: 8 * i + 8],
                                is_extended_id=False) for i in range(len(rows))]
            send_many = getattr(self.bus, "send_many", None)
            if send_many is not None:
                send_many(msgs)
            else:
                for m in msgs:
                    self.bus.send(m)
        except can.CanError as exc:
            self._link_failed(str(exc))
            raise RigLinkLost(f"CAN link to the rig lost: {exc}") from exc

    def close(self) -> None:
        self._stop.set()
        if self.notifier is not None:
            self.notifier.stop()
        else:
            self._reader.join(timeout=2.0)
