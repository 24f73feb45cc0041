"""One MCAP file per run: every sample, the drive, telemetry, control, states and results.

Every channel has a JSON Schema and JSON messages, so the standard ``mcap`` reader and
Foxglove decode everything. Raw sample blocks keep their sample index ``k0``; ``/plot/*``
topics carry one decimated scalar per block for plotting. Metadata records hold the subject,
protocol, calibration and software version; the protocol and rig configuration go in as
attachments. The writer closes its chunk and flushes the file at least every ``flush_s`` of
wall time, so a killed process loses at most about that much; :func:`recover` rebuilds a
truncated file from the records that survived.

Encoding and writing happen on a writer thread of the recorder's own, in the order the calls
were made (one FIFO queue), so they overlap with the run's waits on the rig. Calls are handed
to it in batches, at most ``hand_over_s`` of wall time apart (a run makes several calls per
step, and waking a thread for each costs more than the call); :meth:`RunRecorder.close`
drains the queue before it finishes the file, and an error on the writer thread is raised by
a later call.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import orjson
from numpy.typing import NDArray
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from analysis import strict_json
from protocols.version import SOFTWARE_VERSION

__all__ = ["RunRecorder", "TOPICS", "read_channel", "recover"]

_NUMBER_ARRAY = {"type": "array", "items": {"type": "number"}}
#: channels whose mean per block also goes to /plot/means (a quick look in Foxglove)
_PLOTTED = ("theta_cd", "stinger_force", "seat_accel", "grip_torque", "drive_voltage")
TOPICS: dict[str, dict[str, Any]] = {
    "/raw/block": {"type": "object", "properties": {
        "k0": {"type": "integer"}, "n": {"type": "integer"},
        "channels": {"type": "object", "additionalProperties": _NUMBER_ARRAY}},
        "required": ["k0", "n", "channels"]},
    "/raw/gap": {"type": "object", "properties": {
        "k0": {"type": "integer"}, "n": {"type": "integer"},
        "missing": {"type": "array", "items": {"type": "string"}}}},
    "/drive": {"type": "object", "properties": {
        "k0": {"type": "integer"}, "kind": {"type": "string"}, "values": _NUMBER_ARRAY}},
    "/platform": {"type": "object", "properties": {
        "k": {"type": "integer"}, "state": {"type": ["string", "null"]},
        "heave_m": {"type": ["number", "null"]}, "heave_vel_m_s": {"type": ["number", "null"]},
        "accel_m_s2": {"type": ["number", "null"]}}},
    "/control": {"type": "object", "properties": {
        "frame": {"type": "integer"}, "level_db": {"type": "number"},
        "max_error_db": {"type": "number"}, "rms_error_db": {"type": "number"},
        "drive_rms": {"type": "number"}, "converged": {"type": "boolean"},
        "warn": {"type": "boolean"}, "abort": {"type": "boolean"}, "error_db": _NUMBER_ARRAY}},
    "/state": {"type": "object", "properties": {
        "k": {"type": "integer"}, "state": {"type": "string"}, "detail": {"type": "string"}}},
    "/operator": {"type": "object", "properties": {
        "k": {"type": "integer"}, "step": {"type": "string"}, "confirmed_by": {"type": "string"}}},
    "/frf": {"type": "object", "properties": {"freq_hz": _NUMBER_ARRAY}},
    "/pilot_display": {"type": "object", "properties": {  # what the pilot was shown, and when
        "k": {"type": "array", "items": {"type": "integer"}}, "collective": _NUMBER_ARRAY,
        "target": _NUMBER_ARRAY, "low": _NUMBER_ARRAY, "up": _NUMBER_ARRAY},
        "required": ["k", "collective", "target", "low", "up"]},
    "/plot/means": {"type": "object", "properties": {
        "k": {"type": "integer"}, **{name: {"type": "number"} for name in _PLOTTED}}},
}


def _json(message: dict[str, Any]) -> bytes:
    """``message`` as strict JSON: a number that is not finite (a sample a node did not send)
    is ``null`` in its place, which any MCAP reader and Foxglove parse (``NaN`` they do not).
    orjson writes the same shortest round-trip numbers as json, ~15× faster, and null for
    NaN and ±inf; what it cannot serialise goes through :func:`analysis.strict_json.dumps`."""
    try:
        return orjson.dumps(message, option=orjson.OPT_SERIALIZE_NUMPY)
    except TypeError:
        return strict_json.dumps(message).encode()


class RunRecorder:
    """Writes one run's MCAP file (see the module docstring)."""

    def __init__(self, path: str | Path, fs_hz: float, *, flush_s: float = 1.0,
                 hand_over_s: float = 0.02) -> None:
        self.path = Path(path)
        self.fs_hz = fs_hz
        self.flush_s = flush_s
        self.hand_over_s = hand_over_s
        self._file: BinaryIO = open(self.path, "wb")
        self.writer = Writer(self._file, chunk_size=256 * 1024,
                             compression=CompressionType.ZSTD)
        self.writer.start(profile="", library=f"bdft-bench/{SOFTWARE_VERSION}")
        self._channels: dict[str, int] = {}
        for topic, schema in TOPICS.items():
            sid = self.writer.register_schema(
                name=topic.strip("/").replace("/", "."), encoding="jsonschema",
                data=json.dumps(schema).encode())
            self._channels[topic] = self.writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid)
        self._seq = 0
        self._last_flush = time.monotonic()
        self.closed = False
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._batch: list[Callable[[], Any]] = []  # calls not yet handed to the writer
        self._handed = time.monotonic()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._drain, daemon=True,
                                        name=f"recorder {self.path.name}")
        self._thread.start()
        #: called with every block as it is recorded, on the caller's thread (the run's
        #: exposure meter: what was recorded is measured even if the file is lost later)
        self.block_taps: list[Callable[[int, dict[str, np.ndarray]], None]] = []

    def _drain(self) -> None:
        while True:
            batch = self._queue.get()
            if batch is None:
                return
            for job in batch:
                if self._error is not None:
                    break
                try:
                    job()
                except BaseException as exc:  # noqa: BLE001 - raised again by a later call
                    self._error = exc

    def _submit(self, job: Callable[[], Any]) -> None:
        if self._error is not None:
            raise RuntimeError(f"recording {self.path}: {self._error}") from self._error
        if self.closed:
            raise RuntimeError(f"recording {self.path} is closed")
        self._batch.append(job)
        now = time.monotonic()
        if now - self._handed >= self.hand_over_s:
            self._hand_over(now)

    def _hand_over(self, now: float) -> None:
        if self._batch:
            self._queue.put(self._batch)
            self._batch = []
        self._handed = now

    def _t_ns(self, k: int) -> int:
        return int(k * 1e9 / self.fs_hz)

    def write(self, topic: str, k: int, message: dict[str, Any]) -> None:
        """Queue ``message`` (JSON-able, numpy arrays allowed at its top level) on ``topic``."""
        self._submit(lambda: self._add(topic, k, _json(message)))

    def _add(self, topic: str, k: int, data: bytes) -> None:
        self._seq += 1
        t = self._t_ns(max(k, 0))
        self.writer.add_message(self._channels[topic], log_time=t, publish_time=t, data=data,
                                sequence=self._seq)
        if time.monotonic() - self._last_flush >= self.flush_s:
            self._flush()

    def block(self, k0: int, data: dict[str, np.ndarray]) -> None:
        """Queue the samples ``k0 …`` of each channel (equal-length arrays, not changed
        afterwards: they are read on the writer thread) and their plotted means."""
        channels = dict(data)
        for tap in self.block_taps:
            tap(k0, channels)
        self._submit(lambda: self._add_block(k0, channels))

    def _add_block(self, k0: int, data: dict[str, np.ndarray]) -> None:
        names = list(data)
        values = np.vstack([np.asarray(v, dtype=np.float64) for v in data.values()])
        rounded = np.round(values, 7)
        message = {"k0": k0, "n": values.shape[1], "channels": dict(zip(names, rounded))}
        self._add("/raw/block", k0, _json(message))  # a missing sample: null in its place
        plotted = [(name, names.index(name)) for name in _PLOTTED if name in data]
        if plotted:
            means = values[[i for _, i in plotted]].mean(axis=1).tolist()
            self._add("/plot/means", k0, _json({"k": k0, **{name: v for (name, _), v in
                                                           zip(plotted, means)}}))

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        record = {k: v if isinstance(v, str) else strict_json.dumps(v) for k, v in data.items()}
        self._submit(lambda: self.writer.add_metadata(name, record))

    def attach(self, name: str, media_type: str, data: bytes) -> None:
        now = time.time_ns()
        self._submit(lambda: self.writer.add_attachment(
            create_time=now, log_time=now, name=name, media_type=media_type, data=data))

    def flush(self) -> None:
        """Write everything queued so far to the file now (then every ``flush_s``)."""
        self._submit(self._flush)
        self._hand_over(time.monotonic())

    def _flush(self) -> None:
        self.writer.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write everything queued, finish the file (summary, index) and close it."""
        if self.closed:
            return
        self._batch.append(self.writer.finish)
        self._hand_over(time.monotonic())
        self._queue.put(None)
        self.closed = True
        self._thread.join()
        self._file.close()
        if self._error is not None:
            raise RuntimeError(f"recording {self.path}: {self._error}") from self._error


def recover(path: str | Path, out: str | Path | None = None) -> tuple[Path, int]:
    """Rebuild a truncated MCAP file from the records that survived.

    Returns the path written (``NAME.recovered.mcap`` unless given) and the number of
    messages saved. Raises ``ValueError`` if the file is not an MCAP file at all.
    """
    src = Path(path)
    dst = Path(out) if out else src.with_suffix(".recovered.mcap")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    extras: list[Metadata | Attachment] = []
    with open(src, "rb") as f:
        try:
            for record in StreamReader(f, emit_chunks=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
                elif isinstance(record, (Metadata, Attachment)):
                    extras.append(record)
        except Exception as exc:  # noqa: BLE001 - a torn record raises whatever its parser hits
            if not schemas and not channels and not messages:
                raise ValueError(f"{src}: not a readable MCAP file ({exc})") from exc
    with open(dst, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library=f"bdft-bench/{SOFTWARE_VERSION} recover")
        schema_map = {sid: w.register_schema(s.name, s.encoding, s.data)
                      for sid, s in schemas.items()}
        channel_map = {cid: w.register_channel(c.topic, c.message_encoding,
                                               schema_map.get(c.schema_id, 0), c.metadata)
                       for cid, c in channels.items() if c.schema_id in schema_map
                       or c.schema_id == 0}
        saved = 0
        for m in messages:
            if m.channel_id in channel_map:
                w.add_message(channel_map[m.channel_id], m.log_time, m.data, m.publish_time,
                              m.sequence)
                saved += 1
        for e in extras:
            if isinstance(e, Metadata):
                w.add_metadata(e.name, e.metadata)
            else:
                w.add_attachment(e.create_time, e.log_time, e.name, e.media_type, e.data)
        w.finish()
    return dst, saved


def read_channel(path: str | Path, name: str) -> tuple[int, NDArray[np.float64]]:
    """One channel of a recording's ``/raw/block`` messages, in sample order: the first
    sample's index and the samples (a missing one NaN). ``ValueError`` when the recording
    holds no block with that channel."""
    from mcap.reader import make_reader

    blocks: list[tuple[int, list]] = []
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=["/raw/block"]):
            doc = orjson.loads(message.data)
            if name in doc["channels"]:
                blocks.append((int(doc["k0"]), doc["channels"][name]))
    if not blocks:
        raise ValueError(f"{path}: no {name} samples")
    blocks.sort(key=lambda b: b[0])
    k0 = blocks[0][0]
    n = blocks[-1][0] + len(blocks[-1][1]) - k0
    out = np.full(n, np.nan)
    for k, values in blocks:
        out[k - k0:k - k0 + len(values)] = np.array(values, dtype=float)
    return k0, out
