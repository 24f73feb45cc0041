"""CAN frames of the rig interface control document (rig-icd.md §3): identifiers, layouts, codec.

The one place that knows frame identifiers and byte layouts; the drivers (host side) and the
simulated rig (rig side) both use it, so they cannot drift apart. Little-endian, classic 8-byte
frames, 11-bit identifiers. Raw values only: calibration to engineering units belongs to the
configuration, never to the codec. Per-frame dataclasses for control frames; a numpy codec
(:data:`TRIPLET_DTYPE`, :func:`encode_triplets`, :func:`unwrap_k16_array`) for the data frames
that come by the thousand.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum, IntFlag

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ACC_DATA", "CLOCK", "ENC_DATA", "IMU_ACC", "IMU_GYR", "OPTIONAL_NODES", "HOST_WATCHDOG_S", "FORCE_DATA", "FRAME_NAMES", "FT6_A", "FT6_B", "HOST_HB", "NODE_IDS",
    "SAFETY", "SHK_ACK", "SHK_BUF", "SHK_CMD", "SHK_DRIVE", "SHK_MON", "SIM_GRANT",
    "INT16_MAX", "INT16_MIN", "STATUS_BASE", "TRIPLET_DTYPE", "DATA_IDS", "HOST_IDS", "RIG_IDS", "AckResult", "Clock", "HostHeartbeat", "HostState", "HubState", "Interlock",
    "MODULE_TRANSITIONS", "ModuleState", "NodeError", "NodeState", "Safety", "ShakerAck", "ShakerBuffer", "ShakerCmd",
    "ShakerCommand", "Status", "decode_grant", "decode_triplet", "encode_grant",
    "encode_triplet", "encode_triplets", "state_name", "transition_problem", "unwrap_k16", "unwrap_k16_array",
]

CLOCK = 0x080
SAFETY = 0x0A0
ENC_DATA = 0x100
FORCE_DATA = 0x101
ACC_DATA = 0x102
FT6_A = 0x103
FT6_B = 0x104
SHK_MON = 0x105
IMU_ACC = 0x106
IMU_GYR = 0x107
STATUS_BASE = 0x180  # STATUS of node n is STATUS_BASE + n
HOST_HB = 0x200
SHK_CMD = 0x210
SHK_ACK = 0x290
SHK_DRIVE = 0x211
SHK_BUF = 0x291
SIM_GRANT = 0x7F0

#: The shaker module faults when no HOST_HB has arrived for this long (ICD §5).
HOST_WATCHDOG_S = 0.25

#: Node numbers of the STATUS frames.
NODE_IDS: dict[str, int] = {
    "encoder": 1,
    "stinger_load_cell": 2,
    "grip_load_cell": 3,
    "seat_accelerometer": 4,
    "shaker_module": 5,
    "hub": 6,
    "safety": 7,
    "seat_imu": 8,
}
#: Nodes a rig may not have (a rig without a seat IMU never sends 0x188, IMU_ACC, IMU_GYR).
OPTIONAL_NODES: frozenset[str] = frozenset({"seat_imu"})

#: Frames the host sends (everything else on the bus comes from the rig).
HOST_IDS: frozenset[int] = frozenset((HOST_HB, SHK_CMD, SHK_DRIVE, SIM_GRANT))
#: Sensor data frames: k16 then three int16 each.
DATA_IDS: tuple[int, ...] = (ENC_DATA, FORCE_DATA, ACC_DATA, FT6_A, FT6_B, SHK_MON, IMU_ACC,
                             IMU_GYR)
#: Frames the rig sends.
RIG_IDS: frozenset[int] = frozenset(
    (CLOCK, SAFETY, *DATA_IDS, SHK_ACK, SHK_BUF, *(STATUS_BASE + n for n in NODE_IDS.values())))

#: Name of every frame identifier (STATUS frames as ``STATUS_<node>``), as in ``rig.dbc``.
FRAME_NAMES: dict[int, str] = {
    CLOCK: "CLOCK", SAFETY: "SAFETY", ENC_DATA: "ENC_DATA", FORCE_DATA: "FORCE_DATA",
    ACC_DATA: "ACC_DATA", FT6_A: "FT6_A", FT6_B: "FT6_B", SHK_MON: "SHK_MON",
    IMU_ACC: "IMU_ACC", IMU_GYR: "IMU_GYR",
    HOST_HB: "HOST_HB", SHK_CMD: "SHK_CMD", SHK_ACK: "SHK_ACK", SHK_DRIVE: "SHK_DRIVE",
    SHK_BUF: "SHK_BUF", SIM_GRANT: "SIM_GRANT",
    **{STATUS_BASE + n: f"STATUS_{node.upper()}" for node, n in NODE_IDS.items()},
}

#: One data frame's payload as a numpy record: ``k16`` and three int16 (FT6, SHK_MON and
#: SHK_DRIVE use the same layout for one sample's three channels).
TRIPLET_DTYPE = np.dtype([("k", "<u2"), ("v", "<i2", (3,))])

_CLOCK = struct.Struct("<IHBx")
_SAFETY = struct.Struct("<BBBBI")
_TRIPLET = struct.Struct("<Hhhh")
_STATUS = struct.Struct("<BBHI")
_HOST_HB = struct.Struct("<IB3x")
_SHK_CMD = struct.Struct("<BB6x")
_SHK_ACK = struct.Struct("<BBBB4x")
_SHK_BUF = struct.Struct("<IHBB")
_SIM_GRANT = struct.Struct("<I4x")

INT16_MIN, INT16_MAX = -32768, 32767


class HubState(IntEnum):
    BOOT = 0
    RUNNING = 1
    FAULT = 3


class NodeState(IntEnum):
    BOOT = 0
    OK = 1
    WARNING = 2
    FAULT = 3


class NodeError(IntEnum):
    NONE = 0
    SENSOR_OPEN = 1
    OVER_RANGE = 2
    INTERNAL = 3


class HostState(IntEnum):
    IDLE = 0
    RUNNING = 1
    ABORTING = 2


class ShakerCommand(IntEnum):
    DISABLE = 0
    ENABLE = 1
    RESET_FAULT = 2


class AckResult(IntEnum):
    DONE = 0
    REFUSED = 1
    FAULT = 2


class ModuleState(IntEnum):
    DISABLED = 0
    ENABLED = 1
    FAULT = 3


#: The shaker module's state machine (ICD §5): enable from disabled, disable or fault from
#: enabled, a fault whatever the state, reset fault back to disabled.
MODULE_TRANSITIONS: dict[ModuleState, frozenset[ModuleState]] = {
    ModuleState.DISABLED: frozenset({ModuleState.ENABLED, ModuleState.FAULT}),
    ModuleState.ENABLED: frozenset({ModuleState.DISABLED, ModuleState.FAULT}),
    ModuleState.FAULT: frozenset({ModuleState.DISABLED}),
}


def transition_problem(table: dict, old: IntEnum, new: IntEnum) -> str | None:
    """Why ``old`` → ``new`` breaks the state machine ``table`` (None if it does not; staying
    in a state is always allowed)."""
    if new == old or new in table.get(old, ()):
        return None
    return f"{old.name.lower()} cannot be followed by {new.name.lower()}"


class Interlock(IntFlag):
    HOST_WATCHDOG = 1
    FORCE_LIMIT = 2
    DRIVE_LIMIT = 4
    ESTOP = 8
    UNDERRUN = 16


@dataclass(frozen=True)
class Clock:
    k_now: int
    fs_hz: int
    hub_state: int

    def encode(self) -> bytes:
        return _CLOCK.pack(self.k_now & 0xFFFFFFFF, self.fs_hz, self.hub_state)

    @classmethod
    def decode(cls, data: bytes) -> Clock:
        return cls(*_CLOCK.unpack(data))


@dataclass(frozen=True)
class Safety:
    estop: bool
    lever_locked: bool
    shaker_attached: bool
    grip_contact: bool
    k_now: int

    def encode(self) -> bytes:
        return _SAFETY.pack(
            int(self.estop), int(self.lever_locked), int(self.shaker_attached),
            int(self.grip_contact), self.k_now & 0xFFFFFFFF,
        )

    @classmethod
    def decode(cls, data: bytes) -> Safety:
        e, lock, att, grip, k = _SAFETY.unpack(data)
        return cls(bool(e), bool(lock), bool(att), bool(grip), k)


@dataclass(frozen=True)
class Status:
    state: int
    error: int
    k_now: int

    def encode(self) -> bytes:
        return _STATUS.pack(self.state, self.error, 0, self.k_now & 0xFFFFFFFF)

    @classmethod
    def decode(cls, data: bytes) -> Status:
        state, error, _, k = _STATUS.unpack(data)
        return cls(state, error, k)


@dataclass(frozen=True)
class HostHeartbeat:
    counter: int
    host_state: int

    def encode(self) -> bytes:
        return _HOST_HB.pack(self.counter & 0xFFFFFFFF, self.host_state)

    @classmethod
    def decode(cls, data: bytes) -> HostHeartbeat:
        return cls(*_HOST_HB.unpack(data))


@dataclass(frozen=True)
class ShakerCmd:
    cmd: int
    seq: int

    def encode(self) -> bytes:
        return _SHK_CMD.pack(self.cmd, self.seq & 0xFF)

    @classmethod
    def decode(cls, data: bytes) -> ShakerCmd:
        return cls(*_SHK_CMD.unpack(data))


@dataclass(frozen=True)
class ShakerAck:
    cmd: int
    seq: int
    result: int
    module_state: int

    def encode(self) -> bytes:
        return _SHK_ACK.pack(self.cmd, self.seq & 0xFF, self.result, self.module_state)

    @classmethod
    def decode(cls, data: bytes) -> ShakerAck:
        return cls(*_SHK_ACK.unpack(data))


@dataclass(frozen=True)
class ShakerBuffer:
    k_end: int
    underruns: int
    module_state: int
    interlocks: int

    def encode(self) -> bytes:
        return _SHK_BUF.pack(
            self.k_end & 0xFFFFFFFF, min(self.underruns, 0xFFFF), self.module_state,
            self.interlocks,
        )

    @classmethod
    def decode(cls, data: bytes) -> ShakerBuffer:
        return cls(*_SHK_BUF.unpack(data))


def encode_grant(k_until: int) -> bytes:
    return _SIM_GRANT.pack(k_until & 0xFFFFFFFF)


def decode_grant(data: bytes) -> int:
    return _SIM_GRANT.unpack(data)[0]


def encode_triplet(k16: int, v0: int, v1: int, v2: int) -> bytes:
    """``k16`` then three int16 raw values (data, FT6, SHK_MON and SHK_DRIVE frames)."""
    return _TRIPLET.pack(k16 & 0xFFFF, v0, v1, v2)


def decode_triplet(data: bytes) -> tuple[int, int, int, int]:
    return _TRIPLET.unpack(data)


def state_name(enum: type[IntEnum], value: int) -> str:
    """The lower-case name an ICD code stands for (``"code N"`` for one the ICD does not
    define): how states and errors are spelled on the host, in the API and in recordings."""
    try:
        return enum(value).name.lower()
    except ValueError:
        return f"code {value}"


def unwrap_k16(k16: int, k_ref: int) -> int:
    """The full sample index whose low 16 bits are ``k16``, nearest to ``k_ref`` (ties, half a
    wrap away, go to the earlier index)."""
    return k_ref + ((k16 - k_ref + 0x8000) & 0xFFFF) - 0x8000


def encode_triplets(k: NDArray[np.int64], values: NDArray[np.int64]) -> NDArray[np.uint8]:
    """(n, 8) payloads of ``k mod 65536`` and three int16 values per row; ``values`` is (n, 3)."""
    rec = np.empty(k.size, dtype=TRIPLET_DTYPE)
    rec["k"] = k & 0xFFFF
    rec["v"] = values
    return rec.view(np.uint8).reshape(k.size, 8)


def unwrap_k16_array(k16: NDArray[np.integer], k_ref: NDArray[np.int64] | int) -> NDArray[np.int64]:
    """Vectorised :func:`unwrap_k16`: the full indices nearest to ``k_ref`` with low bits ``k16``."""
    ref = np.asarray(k_ref, dtype=np.int64)
    return ref + ((np.asarray(k16, dtype=np.int64) - ref + 0x8000) & 0xFFFF) - 0x8000
