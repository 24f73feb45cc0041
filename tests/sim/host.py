"""A small, independent host for the simulated rig, written from the ICD with python-can and
``struct`` only (not the project's codec), so that conformance tests check the rig against
the document rather than against shared code."""

from __future__ import annotations

import os
import socket
import struct
from collections import defaultdict

os.environ.setdefault("MAVLINK20", "1")

import can  # noqa: E402
import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

FS = 512
ID_CLOCK, ID_SAFETY = 0x080, 0x0A0
ID_ENC, ID_FORCE, ID_ACC, ID_FT6A, ID_FT6B, ID_MON = 0x100, 0x101, 0x102, 0x103, 0x104, 0x105
ID_HB, ID_CMD, ID_ACK, ID_DRIVE, ID_BUF, ID_GRANT = 0x200, 0x210, 0x290, 0x211, 0x291, 0x7F0


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def msg(aid: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=aid, data=data, is_extended_id=False)


class Host:
    """Grants rig time, keeps the heartbeat, streams shaker drive, collects every frame."""

    def __init__(self, bus: can.BusABC, mav_port: int | None = None) -> None:
        self.bus = bus
        self.k = 0
        self.hb = 0
        self.hb_k = -1
        self.heartbeat = True
        self.frames: dict[int, list[tuple[int, bytes]]] = defaultdict(list)  # id → (k_clock, data)
        self.drive_v: np.ndarray | None = None  # full drive record, volts per sample
        self.mav = None
        self.mav_msgs: list = []
        self.setpoints = None  # (z, vz, az) per sample to stream, heave up
        if mav_port is not None:
            self.mav = mavutil.mavlink_connection(
                f"udpout:127.0.0.1:{mav_port}", source_system=255, source_component=190
            )
            self.mav_heartbeat()

    # MAVLink -----------------------------------------------------------------------------------
    def mav_heartbeat(self) -> None:
        self.mav.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                    mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def mav_command(self, command: int, param1: float = 0.0) -> None:
        self.mav.mav.command_long_send(1, 1, command, 0, param1, 0, 0, 0, 0, 0, 0)

    def mav_setpoint(self, k: float, z: float, vz: float, az: float, mask: int = 0x0C00) -> None:
        self.mav.mav.set_position_target_local_ned_send(
            int(round(1000 * k / FS)), 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, mask,
            0, 0, -z, 0, 0, -vz, 0, 0, -az, 0, 0)

    def mav_drain(self) -> None:
        if self.mav is None:
            return
        while (m := self.mav.recv_match(blocking=False)) is not None:
            self.mav_msgs.append(m)

    def mav_of(self, kind: str) -> list:
        return [m for m in self.mav_msgs if m.get_type() == kind]

    # CAN -----------------------------------------------------------------------------------------
    def send(self, aid: int, data: bytes) -> None:
        self.bus.send(msg(aid, data))

    def shaker_cmd(self, cmd: int, seq: int) -> tuple[int, int, int, int]:
        self.send(ID_CMD, struct.pack("<BB6x", cmd, seq))
        while True:
            m = self.bus.recv(2.0)
            assert m is not None, "no SHK_ACK"
            self._keep(m)
            if m.arbitration_id == ID_ACK:
                return struct.unpack("<BBBB4x", bytes(m.data))

    def _keep(self, m: can.Message) -> None:
        self.frames[m.arbitration_id].append((self.k, bytes(m.data)))

    def grant(self, k_until: int, span: int = 51) -> None:
        """Advance the rig to ``k_until`` in spans, sending what each span needs first."""
        while self.k < k_until:
            end = min(k_until, self.k + span)
            if self.heartbeat:
                self.hb += 1
                self.hb_k = self.k  # the rig stamps it with the sample it reads it at
                self.send(ID_HB, struct.pack("<IB3x", self.hb, 1))
            if self.drive_v is not None:
                lead = min(self.drive_v.size, end + 3 * span)  # keep the buffer ahead of play
                k0 = self.k - self.k % 3
                for k in range(max(k0, self._drive_sent), lead - lead % 3, 3):
                    mv = np.rint(self.drive_v[k:k + 3] * 1000).astype(int)
                    self.send(ID_DRIVE, struct.pack("<Hhhh", k & 0xFFFF, *mv))
                    self._drive_sent = k + 3
            if self.mav is not None:
                if (self.k // 512) != (end // 512):
                    self.mav_heartbeat()
                if self.setpoints is not None:
                    z, vz, az = self.setpoints
                    start = max(self._sp_sent, self.k)
                    for k in range(start - start % 4, min(end + 64, z.size), 4):
                        if k >= self._sp_sent:
                            self.mav_setpoint(k, z[k], vz[k], az[k])
                            self._sp_sent = k + 4
            self.send(ID_GRANT, struct.pack("<I4x", end))
            while True:
                m = self.bus.recv(5.0)
                assert m is not None, f"rig silent while granting up to {end}"
                self._keep(m)
                # periodic CLOCKs inside the span carry k_now < end; the closing one k_now = end
                if m.arbitration_id == ID_CLOCK and len(m.data) == 8 and \
                        struct.unpack("<I", m.data[:4])[0] == end:
                    break
            self.k = end
            self.mav_drain()

    def start_drive(self, volts: np.ndarray) -> None:
        self.drive_v = volts
        self._drive_sent = 0

    def start_setpoints(self, z: np.ndarray, vz: np.ndarray, az: np.ndarray) -> None:
        self.setpoints = (z, vz, az)
        self._sp_sent = 0

    # decoding --------------------------------------------------------------------------------
    def triplets(self, aid: int) -> tuple[np.ndarray, np.ndarray]:
        """(k16 of first sample, int16 values (n, 3)) of every frame of ``aid``."""
        rows = [struct.unpack("<Hhhh", d) for _, d in self.frames[aid] if len(d) == 8]
        arr = np.array(rows, dtype=np.int64).reshape(-1, 4)
        return arr[:, 0], arr[:, 1:]

    def series(self, aid: int, k_total: int) -> np.ndarray:
        """Samples of a triplet channel (ENC/FORCE/ACC) unwrapped into one array."""
        k16, v = self.triplets(aid)
        k = np.unwrap(k16, period=65536).astype(np.int64)
        out = np.full(k_total, np.nan)
        for i in range(3):
            sel = k + i < k_total
            out[k[sel] + i] = v[sel, i]
        return out

    def per_sample(self, aid: int, k_total: int) -> np.ndarray:
        """(3, k_total) raw values of a one-sample-per-frame channel (FT6_A/B, SHK_MON)."""
        k16, v = self.triplets(aid)
        k = np.unwrap(k16, period=65536).astype(np.int64)
        out = np.full((3, k_total), np.nan)
        sel = k < k_total
        out[:, k[sel]] = v[sel].T
        return out
