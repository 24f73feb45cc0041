"""The host's CAN layer: reading the bus, ICD decoding, sample-index unwrapping, supervision.

The layer's reader thread (in virtual time: the thread that waits for a CLOCK or an ACK,
``read_on_demand``) takes whatever the bus has as one batch of SocketCAN frames: the bus's
own frame arrays where it delivers them (``recv_array``), else the python-can messages
waiting, converted at the edge. If the bus fails (the rig process died),
:attr:`CanLayer.link_error` says why and clock waits end at once. Control frames (CLOCK,
SAFETY, STATUS, SHK_ACK, SHK_BUF) are decoded one by one, in order; the batch's sensor data
frames are decoded and filed per stream with numpy, all at once, each unwrapped against the
CLOCK it arrived after — the same result as frame by frame. A consumer takes the data
frames of every stream, in arrival order, with :meth:`CanLayer.take_data`. Reading on demand,
a clock wait may leave what it read for :meth:`CanLayer.file_read` (``defer``): it ends as
soon as the CLOCK it waits for is read, so the next grant need not wait for the filing.

Sample indices: data frames carry the low 16 bits ``k16``; each is unwrapped against the last
CLOCK's full ``k_now`` (the nearest index with those low bits). Frames that arrive before the
first CLOCK cannot be placed and are counted as ``unsynced``.

Supervision (rig-icd.md §3): a node is lost once the rig time (the last CLOCK's ``k_now``) has
moved ``node_lost_s`` past the last sample index it reported: the later of its latest data
frame's last sample and the ``k_now`` of its latest STATUS (shaker module: SHK_ACK/SHK_BUF,
at the ``k_now`` they arrived at). Each is the latest report, not the largest ever: a corrupt
index is forgotten at the node's next report. Its STATUS state and error code are kept as
reported.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from enum import StrEnum
from typing import Callable

import can
import numpy as np
from numpy.typing import NDArray

import icd
from icd.frame_ring import (CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_RTR_FLAG,
                            concat_frames, frames_array, frames_waiting, messages_from_frames)

__all__ = ["DATA_IDS", "NODE_FAILED", "NODE_FRAMES", "CanLayer", "DataFrames", "NodeHealth",
           "NodeStatus", "RigLinkLost"]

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
    "seat_imu": (icd.IMU_ACC, icd.IMU_GYR),
}

#: index of the last sample a data frame carries, relative to its k16
_LAST_OFFSET = {icd.ENC_DATA: 2, icd.FORCE_DATA: 2, icd.ACC_DATA: 2, icd.FT6_A: 0,
                icd.FT6_B: 0, icd.SHK_MON: 0, icd.IMU_ACC: 0, icd.IMU_GYR: 0}
_STATUS_NODE = {icd.STATUS_BASE + n: name for name, n in icd.NODE_IDS.items()}
_FRAME_NODE = {aid: name for name, ids in NODE_FRAMES.items() for aid in ids}
_FRAME_NODE.update(_STATUS_NODE)
_STREAMS = tuple(DATA_IDS)
_STREAM_OF = np.full(0x800, -1, dtype=np.int64)  # standard identifier → data stream, or −1
_STREAM_OF[list(_STREAMS)] = np.arange(len(_STREAMS))
_FLAGS = CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG


@dataclass(frozen=True)
class DataFrames:
    """Sensor data frames in arrival order, as arrays: ``stream`` (index into
    :data:`DATA_IDS`), ``k`` (full sample index of each frame's first sample) and ``v`` (raw
    values, (frames, 3))."""

    stream: NDArray[np.int64]
    k: NDArray[np.int64]
    v: NDArray[np.int16]

    def of(self, aid: int) -> tuple[NDArray[np.int64], NDArray[np.int16]]:
        """The frames of data stream ``aid``: (k, v)."""
        sel = self.stream == DATA_IDS.index(aid)
        return self.k[sel], self.v[sel]


_NO_DATA = DataFrames(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64),
                      np.zeros((0, 3), dtype=np.int16))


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
    ABSENT = "absent"  #: an optional node (icd.OPTIONAL_NODES) never heard: the rig has none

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


class CanLayer:
    """Decodes and supervises everything the rig sends on one bus."""

    def __init__(self, bus: can.BusABC, fs_hz: float, node_lost_s: float = 0.2, *,
                 read_on_demand: bool = False) -> None:
        """``read_on_demand``: no reader thread; the bus is read while :meth:`wait_clock` or
        :meth:`wait_ack` waits, and frames sent wait for the next SIM_GRANT or wait to go out
        in one batch. For virtual time, where a rig sends nothing that a wait has
        not asked for (a grant, a command), and the waiting thread is spared two thread
        switches per step."""
        self.bus = bus
        self.fs_hz = float(fs_hz)
        self.node_lost_n = int(round(node_lost_s * fs_hz))
        self._lock = threading.Lock()
        self._clock_changed = threading.Condition(self._lock)
        self._ack_arrived = threading.Condition(self._lock)
        # the data frames of every stream, one chunk per batch read, and how many were filed
        # and taken in all
        self._chunks: deque[DataFrames] = deque()
        self._filed = 0
        self._taken = 0
        # per CLOCK k_now (the first frame with that value): how many data frames had been
        # filed before it, so a consumer can stop at that CLOCK
        self._marks: dict[int, int] = {}
        self.k_now: int | None = None
        self.k_now_wall_s: float | None = None  # time.monotonic() when k_now last changed
        self.hub_state: int | None = None
        self.safety: icd.Safety | None = None
        self.shaker_buffer: icd.ShakerBuffer | None = None
        self.shaker_module_state: int | None = None  # latest of SHK_BUF and SHK_ACK
        self._acks: dict[int, icd.ShakerAck] = {}
        self.status: dict[str, icd.Status] = {}
        self._data_k: dict[str, int] = {}  # node → last sample of its latest data frame
        self._report_k: dict[str, int] = {}  # node → k of its latest STATUS / CLOCK / …
        self.counters = {"frames": 0, "malformed": 0, "unknown": 0, "unsynced": 0}
        self._handlers = {
            icd.CLOCK: self._on_clock,
            icd.SAFETY: self._on_safety,
            icd.SHK_ACK: self._on_ack,
            icd.SHK_BUF: self._on_buffer,
            **{aid: self._on_status for aid in _STATUS_NODE},
        }
        self.link_error: str | None = None
        #: called with each batch of data frames as it is filed, on the thread that files it
        #: (a live view that must not wait for a run's poll: the pilot's display)
        self._taps: list[Callable[[DataFrames], None]] = []
        self._clocked = False  # a CLOCK frame was just handled
        self._stop = threading.Event()
        self._receive = getattr(bus, "recv_array", None) or (
            lambda timeout_s: frames_waiting(bus.recv, timeout_s))
        self._outbox: list[NDArray] | None = [] if read_on_demand else None
        # read on demand: batches a deferred clock wait read and left for file_read(), and the
        # k_now of the last CLOCK among them
        self._unfiled: list[NDArray] = []
        self._unfiled_clock_k: int | None = None
        self._out_lock = threading.Lock()
        self._reader: threading.Thread | None = None
        if not read_on_demand:
            self._reader = threading.Thread(target=self._read_batches, daemon=True,
                                            name="can-reader")
            self._reader.start()

    def _read_batches(self) -> None:
        while not self._stop.is_set() and self._read_once(0.05):
            pass

    def _read_once(self, timeout_s: float, defer: bool = False) -> bool:
        """File what the bus has (after up to ``timeout_s`` for the first); ``defer``: keep
        it for :meth:`file_read`, noting only its last CLOCK. False once the link is lost."""
        try:
            batch = self._receive(timeout_s)
        except Exception as exc:  # noqa: BLE001 - a bus that cannot be read is a lost link
            if not self._stop.is_set():
                self._link_failed(str(exc) or type(exc).__name__)
            return False
        if not len(batch):
            return True
        if defer:
            self._unfiled.append(batch)
            clocks = np.flatnonzero((batch["can_id"] == icd.CLOCK) & (batch["len"] == 8))
            if clocks.size:  # the k_now filing will set: that of the last well-formed CLOCK
                self._unfiled_clock_k = icd.Clock.decode(
                    batch["data"][clocks[-1]].tobytes()).k_now
        else:
            self.file_read()
            self._ingest_array(batch)
        return True

    def file_read(self) -> None:
        """File, in order, the batches a deferred :meth:`wait_clock` read (reading on demand:
        a virtual clock grants the next step first, then files the last one's frames while
        the rig simulates)."""
        while self._unfiled:
            self._ingest_array(self._unfiled.pop(0))
        self._unfiled_clock_k = None

    def _link_failed(self, why: str) -> None:
        with self._lock:
            self.link_error = why
            self._clock_changed.notify_all()
            self._ack_arrived.notify_all()

    # -- reader thread -----------------------------------------------------------------------

    def _ingest_array(self, frames: NDArray) -> None:
        """File a batch of SocketCAN frames: control frames one by one in order, then every
        data frame at once, each unwrapped against the ``k_now`` it arrived after."""
        ids = frames["can_id"]
        # a flag bit (or an extended identifier) makes the id fall outside the table
        stream = np.where(ids < 0x800, _STREAM_OF[np.minimum(ids, 0x7FF)], -1)
        control_at = np.flatnonzero(stream < 0)
        with self._lock:
            self.counters["frames"] += len(frames)
            kref = [-1 if self.k_now is None else self.k_now]  # after 0, 1, … control frames
            new_clocks: dict[int, int] = {}  # k_now of a CLOCK not seen before → its position
            control = frames[control_at]
            payload = control["data"].tobytes()
            for i, (j, can_id, length) in enumerate(zip(
                    control_at.tolist(), control["can_id"].tolist(), control["len"].tolist())):
                self._clocked = False
                self._ingest_control(can_id, length, payload[8 * i: 8 * i + 8])
                if self._clocked and self.k_now not in self._marks:
                    new_clocks.setdefault(self.k_now, j)
                kref.append(-1 if self.k_now is None else self.k_now)
            filed = None
            if len(control_at) < len(frames):
                filed = self._file_data(frames, stream, control_at, np.asarray(kref),
                                        new_clocks)
            else:
                for k_now in new_clocks:
                    self._mark(k_now, self._filed)
        if filed is not None:
            for tap in self._taps:
                tap(filed)

    def _file_data(self, frames: NDArray, stream: NDArray[np.int64], control_at: NDArray,
                   kref: NDArray[np.int64], new_clocks: dict[int, int]
                   ) -> DataFrames | None:
        at = np.flatnonzero(stream >= 0)
        good = frames["len"][at] == 8
        ref = kref[np.searchsorted(control_at, at)]
        synced = ref >= 0
        self.counters["malformed"] += int(at.size - np.count_nonzero(good))
        self.counters["unsynced"] += int(np.count_nonzero(good & ~synced))
        keep = good & synced
        at, ref, stream = at[keep], ref[keep], stream[at[keep]]
        filed_before = self._filed
        chunk = None
        if at.size:
            rec = np.frombuffer(frames["data"][at].tobytes(), dtype=icd.TRIPLET_DTYPE)
            k = icd.unwrap_k16_array(rec["k"], ref)
            chunk = DataFrames(stream, k, rec["v"])
            self._chunks.append(chunk)
            self._filed += at.size
            # each stream's last frame in the batch, and of those each node's last
            last_of = np.full(len(_STREAMS), -1)
            np.maximum.at(last_of, stream, np.arange(at.size))
            last_at: dict[str, tuple[int, int]] = {}  # node → (position, last sample)
            for i, last in enumerate(last_of.tolist()):
                if last < 0:
                    continue
                aid = _STREAMS[i]
                node = _FRAME_NODE[aid]
                if node not in last_at or last_at[node][0] < last:
                    last_at[node] = (last, int(k[last]) + _LAST_OFFSET[aid])
            for node, (_, k_last) in last_at.items():
                self._data_k[node] = k_last
        for k_now, j in new_clocks.items():
            self._mark(k_now, filed_before + int(np.searchsorted(at, j)))
        return chunk

    def _mark(self, k_now: int, filed: int) -> None:
        self._marks[k_now] = filed
        if len(self._marks) > 64:  # nobody stops at CLOCKs this old
            for k in sorted(self._marks)[:-32]:
                del self._marks[k]

    def _ingest_control(self, can_id: int, length: int, data: bytes) -> None:
        if can_id & _FLAGS:
            self.counters["malformed"] += 1
            return
        handler = self._handlers.get(can_id)
        if handler is None:
            if can_id not in icd.HOST_IDS:
                self.counters["unknown"] += 1
        elif length != 8:
            self.counters["malformed"] += 1
        else:
            handler(can_id, data)

    def _on_clock(self, aid: int, data: bytes) -> None:
        c = icd.Clock.decode(data)
        self.k_now, self.hub_state = c.k_now, c.hub_state
        self._clocked = True
        self.k_now_wall_s = time.monotonic()
        self._report_k["hub"] = c.k_now
        self._clock_changed.notify_all()

    def _on_safety(self, aid: int, data: bytes) -> None:
        self.safety = icd.Safety.decode(data)
        self._report_k["safety"] = self.safety.k_now

    def _on_ack(self, aid: int, data: bytes) -> None:
        ack = icd.ShakerAck.decode(data)
        self._acks[ack.seq] = ack
        self.shaker_module_state = ack.module_state
        if self.k_now is not None:
            self._report_k["shaker_module"] = self.k_now
        self._ack_arrived.notify_all()

    def _on_buffer(self, aid: int, data: bytes) -> None:
        self.shaker_buffer = icd.ShakerBuffer.decode(data)
        self.shaker_module_state = self.shaker_buffer.module_state
        if self.k_now is not None:
            self._report_k["shaker_module"] = self.k_now

    def _on_status(self, aid: int, data: bytes) -> None:
        node = _STATUS_NODE[aid]
        st = icd.Status.decode(data)
        self.status[node] = st
        self._report_k[node] = st.k_now

    # -- consumers ---------------------------------------------------------------------------

    def add_data_tap(self, tap: Callable[[DataFrames], None]) -> None:
        """Have ``tap`` see every batch of data frames as it is filed (after, not instead of,
        :meth:`take_data`'s consumers); it runs on the filing thread and must be quick."""
        self._taps = [*self._taps, tap]

    def remove_data_tap(self, tap: Callable[[DataFrames], None]) -> None:
        self._taps = [t for t in self._taps if t != tap]

    @property
    def last_seen_k(self) -> dict[str, int]:
        """Node → the last sample index it reported (see the module docstring)."""
        with self._lock:
            return self._last_seen()

    def _last_seen(self) -> dict[str, int]:
        out = dict(self._report_k)
        for node, k in self._data_k.items():
            out[node] = max(k, out.get(node, k))
        return out

    def take_data(self, until_clock_k: int | None = None) -> DataFrames:
        """Every data frame filed since the last call, of every stream, in arrival order. With
        ``until_clock_k``, only the frames that arrived before the CLOCK frame reporting that
        ``k_now`` (all of them if no such CLOCK arrived): in virtual time, the frames of the
        grants up to that sample and none of a grant still being simulated."""
        with self._lock:
            mark = None if until_clock_k is None else self._marks.get(until_clock_k)
            want = (self._filed if mark is None else mark) - self._taken
            chunks, got = self._chunks, []
            while want > 0:
                chunk = chunks[0]
                if len(chunk.k) > want:
                    chunks[0] = DataFrames(chunk.stream[want:], chunk.k[want:], chunk.v[want:])
                    chunk = DataFrames(chunk.stream[:want], chunk.k[:want], chunk.v[:want])
                else:
                    chunks.popleft()
                got.append(chunk)
                want -= len(chunk.k)
                self._taken += len(chunk.k)
            if until_clock_k is not None:  # consumers stop at later CLOCKs from now on
                for k in [k for k in self._marks if k < until_clock_k]:
                    del self._marks[k]
        if not got:
            return _NO_DATA
        if len(got) == 1:
            return got[0]
        return DataFrames(np.concatenate([c.stream for c in got]),
                          np.concatenate([c.k for c in got]),
                          np.concatenate([c.v for c in got]))

    def wait_clock(self, k_target: int, timeout_s: float, *, defer: bool = False) -> bool:
        """Block until a CLOCK frame reports ``k_now ≥ k_target`` (wall-clock timeout).
        ``defer`` (reading on demand only): what is read is left for :meth:`file_read`, and
        the CLOCK counts as soon as it is read."""
        def reached() -> bool:  # by the CLOCKs filed, or else read and left unfiled
            k = self.k_now if self._unfiled_clock_k is None else self._unfiled_clock_k
            return k is not None and k >= k_target

        return self._wait(self._clock_changed, timeout_s, reached,
                          defer and self._reader is None) and self.link_error is None

    def wait_ack(self, seq: int, timeout_s: float) -> icd.ShakerAck | None:
        self._wait(self._ack_arrived, timeout_s, lambda: seq in self._acks)
        with self._lock:
            return self._acks.pop(seq, None)

    def _wait(self, changed: threading.Condition, timeout_s: float,
              done: Callable[[], bool], defer: bool = False) -> bool:
        """Until ``done()`` (checked under the lock) or the link is lost; False on timeout.
        Reading on demand, this thread reads the bus meanwhile."""
        def over() -> bool:
            return self.link_error is not None or done()

        if self._reader is not None:
            with changed:
                return changed.wait_for(over, timeout_s)
        if not defer:
            self.file_read()
        try:
            self.flush()  # whatever the rig must answer goes out first
        except RigLinkLost:
            pass  # link_error is set: over() holds
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                if over():
                    return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self._read_once(min(left, 0.05), defer)

    def nodes(self) -> dict[str, NodeHealth]:
        """Health of every ICD node at the current rig time."""
        with self._lock:
            k_now = self.k_now
            seen = self._last_seen()
            out = {}
            for name in icd.NODE_IDS:
                last = seen.get(name)
                st = self.status.get(name)
                if last is None:
                    state = (NodeStatus.ABSENT if name in icd.OPTIONAL_NODES
                             else NodeStatus.MISSING)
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
        """Send one frame (``data``: up to 8 bytes)."""
        payload = np.frombuffer(bytes(data).ljust(8, b"\0"), dtype=np.uint8).reshape(1, 8)
        self._send_frames(frames_array(np.array([aid]), payload, len(data)),
                          flush=aid == icd.SIM_GRANT)

    def send_rows(self, aid: int, rows: NDArray[np.uint8]) -> None:
        """Send ``len(rows)`` frames of one identifier, in order (``rows``: (n, 8) payloads)."""
        self._send_frames(frames_array(np.full(len(rows), aid), rows))

    def _send_frames(self, frames: NDArray, flush: bool = False) -> None:
        """Reading on demand (virtual time), frames wait in the outbox and go out as one batch
        with the next SIM_GRANT or before the next wait: the rig does nothing until one of
        them reaches it, and it reads frames in order, so only the number of batches changes."""
        if self.link_error is not None:
            raise RigLinkLost(f"CAN link to the rig lost: {self.link_error}")
        if self._outbox is None:
            self._transmit(frames)
            return
        with self._out_lock:
            self._outbox.append(frames)
        if flush:
            self.flush()

    def hold_outbox(self) -> list[NDArray]:
        """Take what waits in the outbox, to go out later with :meth:`release_outbox` (a
        virtual clock keeps each grant's frames for that grant)."""
        if self._outbox is None:
            return []
        with self._out_lock:
            held, self._outbox = self._outbox, []
        return held

    def release_outbox(self, held: list[NDArray]) -> None:
        """Put frames :meth:`hold_outbox` took back in the outbox, ahead of what waits there
        (they were sent first)."""
        if held and self._outbox is not None:
            with self._out_lock:
                self._outbox[:0] = held

    def flush(self) -> None:
        """Send what waits in the outbox (nothing without one)."""
        if self._outbox is None:
            return
        with self._out_lock:
            out, self._outbox = self._outbox, []
            if out:
                self._transmit(concat_frames(out))

    def _transmit(self, frames: NDArray) -> None:
        send_array = getattr(self.bus, "send_array", None)
        try:
            if send_array is not None:
                send_array(frames)
                return
            msgs = messages_from_frames(frames)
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
        if self._reader is not None:
            self._reader.join(timeout=2.0)
