"""``bench rig dump``: a readable live decode of the CAN bus and the MAVLink link.

For the person commissioning a rig — what ``candump`` piped through a DBC decoder shows, with
the rig's calibration applied. :func:`describe_frame` is a pure function of one frame;
:func:`dump` reads a bus (and optionally a MAVLink link) for a number of wall seconds.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable

import can

import icd
from drivers.shaker import interlock_names
from icd.calibration import Calibration

__all__ = ["DumpSummary", "describe_frame", "describe_mavlink", "dump", "parse_ids"]

_TRIPLETS: dict[int, tuple[str, str, str]] = {  # id → (signal, scale attribute, unit)
    icd.ENC_DATA: ("lever_angle", "angle_rad_per_count", "rad"),
    icd.FORCE_DATA: ("stinger_force", "force_n_per_count", "N"),
    icd.ACC_DATA: ("seat_accel", "accel_m_s2_per_count", "m/s²"),
    icd.SHK_DRIVE: ("drive_voltage", "drive_v_per_count", "V"),
}


def parse_ids(spec: str) -> set[int]:
    """``"0x100,ENC_DATA,clock"`` → identifiers; raises ``ValueError`` naming a bad item."""
    by_name = {name.lower(): aid for aid, name in icd.FRAME_NAMES.items()}
    out = set()
    for item in filter(None, (x.strip() for x in spec.split(","))):
        if item.lower() in by_name:
            out.add(by_name[item.lower()])
            continue
        try:
            out.add(int(item, 0))
        except ValueError:
            raise ValueError(f"--ids: {item!r} is neither a frame name "
                             f"({', '.join(sorted(icd.FRAME_NAMES.values()))}) nor an "
                             f"identifier like 0x100") from None
    return out


def describe_frame(aid: int, data: bytes, cal: Calibration = Calibration()) -> str:
    """One line: identifier, name and decoded signals in engineering units."""
    name = icd.FRAME_NAMES.get(aid)
    head = f"0x{aid:03X} {name or '?':<24}"
    if name is None:
        return f"{head} unknown identifier, data {data.hex(' ')}"
    if len(data) != 8:
        return f"{head} MALFORMED: {len(data)} bytes, the ICD says 8 ({data.hex(' ')})"
    if aid in _TRIPLETS:
        sig, scale_attr, unit = _TRIPLETS[aid]
        k16, *raw = icd.decode_triplet(data)
        scale = getattr(cal, scale_attr)
        vals = ", ".join(f"{r * scale:+.5g}" for r in raw)
        return f"{head} k0={k16:5d}  {sig} [{vals}] {unit}"
    if aid in (icd.FT6_A, icd.FT6_B):
        k16, *raw = icd.decode_triplet(data)
        first = 0 if aid == icd.FT6_A else 3
        chans = ", ".join(f"ch{first + i}={r:+d}" for i, r in enumerate(raw))
        return f"{head} k={k16:5d}  raw counts {chans}"
    if aid == icd.SHK_MON:
        k16, drive, current, _ = icd.decode_triplet(data)
        return (f"{head} k={k16:5d}  drive {drive * cal.drive_v_per_count:+.3f} V, "
                f"coil {current * cal.current_a_per_count:+.3f} A")
    if aid == icd.CLOCK:
        c = icd.Clock.decode(data)
        return f"{head} k_now={c.k_now} fs={c.fs_hz} Hz hub {icd.state_name(icd.HubState, c.hub_state)}"
    if aid == icd.SAFETY:
        s = icd.Safety.decode(data)
        return (f"{head} e-stop {'PRESSED' if s.estop else 'released'}, lever "
                f"{'locked' if s.lever_locked else 'free'}, stinger "
                f"{'attached' if s.shaker_attached else 'detached'}, grip "
                f"{'contact' if s.grip_contact else 'no contact'}, k_now={s.k_now}")
    if icd.STATUS_BASE < aid <= icd.STATUS_BASE + len(icd.NODE_IDS):
        st = icd.Status.decode(data)
        return (f"{head} {icd.state_name(icd.NodeState, st.state)}, error "
                f"{icd.state_name(icd.NodeError, st.error)}, k_now={st.k_now}")
    if aid == icd.HOST_HB:
        h = icd.HostHeartbeat.decode(data)
        return f"{head} counter={h.counter} host {icd.state_name(icd.HostState, h.host_state)}"
    if aid == icd.SHK_CMD:
        c = icd.ShakerCmd.decode(data)
        return f"{head} {icd.state_name(icd.ShakerCommand, c.cmd)} seq={c.seq}"
    if aid == icd.SHK_ACK:
        a = icd.ShakerAck.decode(data)
        return (f"{head} {icd.state_name(icd.ShakerCommand, a.cmd)} seq={a.seq} "
                f"{icd.state_name(icd.AckResult, a.result)}, module {icd.state_name(icd.ModuleState, a.module_state)}")
    if aid == icd.SHK_BUF:
        b = icd.ShakerBuffer.decode(data)
        locks = interlock_names(b.interlocks) or ("none",)
        return (f"{head} k_end={b.k_end} underruns={b.underruns} module "
                f"{icd.state_name(icd.ModuleState, b.module_state)} interlocks {'+'.join(locks)}")
    return f"{head} k_until={icd.decode_grant(data)}"  # SIM_GRANT


def describe_mavlink(msg: Any) -> str:
    """One line for a MAVLink message: type, source and fields."""
    fields = {k: v for k, v in msg.to_dict().items() if k != "mavpackettype"}
    if msg.get_type() == "HEARTBEAT":
        from icd.mavlink import platform_state_name

        fields = {"state": platform_state_name(msg.custom_mode), "base_mode": msg.base_mode}
    body = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                    for k, v in fields.items())
    return f"MAV {msg.get_srcSystem()}/{msg.get_srcComponent()} {msg.get_type():<26} {body}"


@dataclass
class DumpSummary:
    can_frames: Counter = field(default_factory=Counter)
    mavlink_messages: Counter = field(default_factory=Counter)


def dump(bus: can.BusABC, seconds: float, write: Callable[[str], None], *,
         mav: Any = None, ids: set[int] | None = None,
         cal: Calibration = Calibration()) -> DumpSummary:
    """Decode what arrives for ``seconds`` of wall time; ``ids`` filters the CAN lines."""
    summary = DumpSummary()
    t0 = time.monotonic()
    end = t0 + seconds
    while (now := time.monotonic()) < end:
        msg = bus.recv(timeout=min(0.02, end - now))
        if msg is not None:
            summary.can_frames[msg.arbitration_id] += 1
            if ids is None or msg.arbitration_id in ids:
                write(f"{time.monotonic() - t0:8.3f}  "
                      f"{describe_frame(msg.arbitration_id, bytes(msg.data), cal)}")
        while mav is not None and (m := mav.recv_match(blocking=False)) is not None:
            if m.get_type() == "BAD_DATA":
                continue
            summary.mavlink_messages[m.get_type()] += 1
            write(f"{time.monotonic() - t0:8.3f}  {describe_mavlink(m)}")
    return summary
