"""MAVLink conventions of the motion platform (rig-icd.md §6), shared by host and rig.

Identities, the platform's states (its HEARTBEAT ``custom_mode``), the heave setpoint's frame
and type mask, the commands used, and the one rule that turns rig samples into MAVLink time
stamps and back: nearest millisecond (or microsecond) out, nearest sample in. Importing this
module selects MAVLink 2 and the common dialect for pymavlink, as the ICD requires.
"""

from __future__ import annotations

import math
import os
import threading
from enum import IntEnum

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MAVLINK_DIALECT", "common")  # mavutil's default: else it loads "all"

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

import numpy as np  # noqa: E402

from icd.frames import state_name  # noqa: E402

__all__ = ["ATTITUDE_TYPE_MASK", "euler_from_quaternion", "quaternion_from_euler",
           "CMD_CLEAR_FAULT", "CMD_ENGAGE", "DatagramPerFlush", "HEAVE_FRAME", "HEAVE_TYPE_MASK", "HOST_COMPONENT",
           "HOST_SYSTEM", "PLATFORM_COMPONENT", "PLATFORM_SYSTEM", "SETPOINT_STALL_S",
           "PLATFORM_TRANSITIONS", "PlatformState", "k_from_ms", "ms_from_k", "mavlink", "platform_state_name",
           "us_from_k"]

PLATFORM_SYSTEM, PLATFORM_COMPONENT = 1, 1
HOST_SYSTEM, HOST_COMPONENT = 255, 190

#: SET_POSITION_TARGET_LOCAL_NED: use position, velocity and acceleration; ignore yaw, yaw rate
HEAVE_TYPE_MASK = 0x0C00
#: SET_ATTITUDE_TARGET (§6.1): use the attitude and the body rates; ignore thrust
ATTITUDE_TYPE_MASK = 0x40
HEAVE_FRAME = mavlink.MAV_FRAME_LOCAL_NED

#: COMMAND_LONG param1 = 1 engages, 0 parks
CMD_ENGAGE = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
#: COMMAND_LONG from fault back to parked
CMD_CLEAR_FAULT = mavlink.MAV_CMD_USER_1

#: While engaged, a larger gap between two setpoint *arrivals* parks the platform.
SETPOINT_STALL_S = 0.1


class PlatformState(IntEnum):
    """The platform's state, sent as its HEARTBEAT's ``custom_mode``."""

    OFF = 0
    PARKED = 1
    ENGAGING = 2
    ENGAGED = 3
    PARKING = 4
    FAULT = 5


#: The platform's state machine (ICD §6): engage from parked, park from engaging or engaged, a
#: fault whatever the state, clear fault back to parked; off only at power-up.
PLATFORM_TRANSITIONS: dict[PlatformState, frozenset[PlatformState]] = {
    PlatformState.OFF: frozenset({PlatformState.PARKED, PlatformState.FAULT}),
    PlatformState.PARKED: frozenset({PlatformState.ENGAGING, PlatformState.FAULT}),
    PlatformState.ENGAGING: frozenset({PlatformState.ENGAGED, PlatformState.PARKING,
                                       PlatformState.FAULT}),
    PlatformState.ENGAGED: frozenset({PlatformState.PARKING, PlatformState.FAULT}),
    PlatformState.PARKING: frozenset({PlatformState.PARKED, PlatformState.FAULT}),
    PlatformState.FAULT: frozenset({PlatformState.PARKED}),
}


def quaternion_from_euler(roll_rad, pitch_rad, yaw_rad):
    """``q = (w, x, y, z)`` of ``R = Rz(yaw)·Ry(pitch)·Rx(roll)`` (MAVLink's order), for
    scalars or arrays (then shape (4, n))."""
    cr, sr = np.cos(np.multiply(roll_rad, 0.5)), np.sin(np.multiply(roll_rad, 0.5))
    cp, sp = np.cos(np.multiply(pitch_rad, 0.5)), np.sin(np.multiply(pitch_rad, 0.5))
    cy, sy = np.cos(np.multiply(yaw_rad, 0.5)), np.sin(np.multiply(yaw_rad, 0.5))
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def euler_from_quaternion(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a unit quaternion ``(w, x, y, z)``, rad (normalised first)."""
    w, x, y, z = (float(v) for v in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def platform_state_name(custom_mode: int) -> str:
    """Lower-case state name of a HEARTBEAT ``custom_mode`` (``"code N"`` if unknown)."""
    return state_name(PlatformState, custom_mode)


def ms_from_k(k: int, fs_hz: float) -> int:
    """``time_boot_ms`` of rig sample ``k``: the nearest millisecond of ``1000·k/fs``."""
    return int(round(1000.0 * k / fs_hz))


def us_from_k(k: int, fs_hz: float) -> int:
    """``time_usec`` of rig sample ``k``: the nearest microsecond."""
    return int(round(1_000_000.0 * k / fs_hz))


def k_from_ms(ms: int, fs_hz: float) -> int:
    """The rig sample a ``time_boot_ms`` stands for: the nearest sample (exact inverse of
    :func:`ms_from_k` whenever ``fs ≤ 1000 Hz``)."""
    return int(round(ms * fs_hz / 1000.0))


class DatagramPerFlush:
    """Where a pymavlink encoder writes (``conn.mav.file``). Packed (virtual time), the packets
    written between two :meth:`flush` calls (or taken with :meth:`take`, sent later with
    :meth:`send`) leave as one UDP datagram — a MAVLink stream the
    peer parses whole, read at the grant either way; unpacked (real time), each packet is a
    datagram of its own as it is written, as real equipment sends them (pymavlink's
    ``recv_match`` reads a new datagram for each message it returns: behind several packets
    per datagram its backlog grows for as long as datagrams come)."""

    def __init__(self, conn, packed: bool) -> None:
        self.conn = conn
        self.packed = packed
        self._packets: list[bytes] = []
        self._lock = threading.Lock()  # several threads may send on one link

    def write(self, buf: bytes | bytearray) -> None:
        if not self.packed:
            self.conn.write(buf)
            return
        with self._lock:
            self._packets.append(bytes(buf))

    def take(self) -> bytes:
        """What was written since the last take or flush, to be sent with :meth:`send`."""
        with self._lock:
            data, self._packets = b"".join(self._packets), []
        return data

    def send(self, data: bytes) -> None:
        """Send ``data`` (from :meth:`take`) as one datagram, if any."""
        if data:
            self.conn.write(data)

    def flush(self) -> None:
        """Send what was written since the last flush, as one datagram."""
        self.send(self.take())


_V2_MAGIC, _V2_HEADER, _V2_CRC, _V2_SIGNATURE, _V2_SIGNED = 0xFD, 10, 2, 13, 0x01


def split_packets(data: bytes) -> list[tuple[int, bytes]] | None:
    """The MAVLink 2 packets of a datagram, by their framing alone: ``(msgid, packet)`` each,
    in order; None if the datagram holds anything else (a v1 packet, a partial one), which
    then goes to the parser whole."""
    out, i, n = [], 0, len(data)
    while i < n:
        if data[i] != _V2_MAGIC or i + _V2_HEADER > n:
            return None
        size = _V2_HEADER + data[i + 1] + _V2_CRC + (
            _V2_SIGNATURE if data[i + 2] & _V2_SIGNED else 0)
        if i + size > n:
            return None
        out.append((data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16, data[i:i + size]))
        i += size
    return out


def parse_datagram(mav: mavlink.MAVLink, data: bytes,
                   latest_only: frozenset[int] = frozenset()) -> list:
    """Every valid message in one datagram (several packets, or the rest of a stream), in
    order, decoded by pymavlink (a packet whose checksum or length is wrong is dropped). A
    datagram of whole MAVLink 2 packets is split by their framing and each packet decoded at
    once (``MAVLink.decode``); anything else goes through pymavlink's byte-stream parser. Of
    the message ids in ``latest_only`` (telemetry whose latest value is all a reader keeps)
    only each one's last packet is decoded; the earlier ones are skipped unread."""
    packets = split_packets(data)
    if packets is None:
        return [m for m in mav.parse_buffer(data) or () if m.get_type() != "BAD_DATA"]
    if latest_only:
        last = {msgid: j for j, (msgid, _) in enumerate(packets) if msgid in latest_only}
        packets = [(msgid, p) for j, (msgid, p) in enumerate(packets)
                   if last.get(msgid, j) == j]
    messages = []
    for _, packet in packets:
        try:
            messages.append(mav.decode(bytearray(packet)))
        except mavlink.MAVError:
            continue
    return messages
