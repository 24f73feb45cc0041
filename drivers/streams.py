"""Calibrated sensor streams aligned on the sample index.

:class:`SensorStreams` pulls the raw data frames from the :class:`~drivers.can_layer.CanLayer`,
files every sample at its index ``k`` in a ring buffer per stream, and hands consumers
contiguous :class:`Block` s in which every channel has every sample, in engineering units.
Samples that cannot arrive any more are reported as a :class:`Gap` with their exact first index
and length; nothing is filled in. A sample is given up for lost once every stream has moved
past it, or once the other streams are ``wait_s`` ahead of a stream that went silent.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

import icd
from icd.calibration import Calibration
from drivers.can_layer import CanLayer

__all__ = ["CHANNELS", "STREAMS", "Block", "Gap", "SensorStreams"]

#: Raw streams: name → (frame ID, samples per frame).
STREAMS: dict[str, tuple[int, int]] = {
    "enc": (icd.ENC_DATA, 3),
    "force": (icd.FORCE_DATA, 3),
    "acc": (icd.ACC_DATA, 3),
    "ft6_a": (icd.FT6_A, 1),
    "ft6_b": (icd.FT6_B, 1),
    "mon": (icd.SHK_MON, 1),
}

#: Engineering channels: name → (unit, raw streams it needs).
CHANNELS: dict[str, tuple[str, tuple[str, ...]]] = {
    "lever_angle": ("rad", ("enc",)),
    "theta_cd": ("rad", ("enc",)),
    "stinger_force": ("N", ("force",)),
    "stinger_torque": ("N m", ("force",)),
    "seat_accel": ("m/s²", ("acc",)),
    **{f"grip_{c}": ("N" if c.startswith("f") else "N m", ("ft6_a", "ft6_b"))
       for c in ("fx", "fy", "fz", "mx", "my", "mz")},
    "grip_torque": ("N m", ("ft6_a", "ft6_b")),
    "drive_voltage": ("V", ("mon",)),
    "coil_current": ("A", ("mon",)),
}


@dataclass(frozen=True)
class Block:
    """Samples ``k0 … k0+n−1`` of every channel, in engineering units."""

    k0: int
    data: dict[str, NDArray[np.float64]]
    grip_raw: NDArray[np.float64] | None = field(default=None, repr=False)

    @property
    def n(self) -> int:
        return next(iter(self.data.values())).size if self.data else 0


@dataclass(frozen=True)
class Gap:
    """Samples ``k0 … k0+n−1`` that did not arrive on ``missing`` streams."""

    k0: int
    n: int
    missing: tuple[str, ...]


class _Ring:
    def __init__(self, capacity: int, width: int) -> None:
        self.values = np.zeros((capacity, width), dtype=np.int16)
        self.present = np.zeros(capacity, dtype=bool)
        self.capacity = capacity
        self.first: int | None = None
        self.hi = -1  # highest sample index filed

    def put(self, k: NDArray[np.int64], v: NDArray[np.int16]) -> None:
        if k.size == 0:
            return
        idx = k % self.capacity
        self.values[idx] = v
        self.present[idx] = True
        self.hi = max(self.hi, int(k.max()))
        if self.first is None:
            self.first = int(k.min())


class SensorStreams:
    """Aligned, calibrated blocks from a CAN layer (see the module docstring)."""

    def __init__(self, layer: CanLayer, calibration: Calibration, *,
                 streams: tuple[str, ...] = tuple(STREAMS), wait_s: float = 0.25,
                 capacity_s: float = 64.0) -> None:
        unknown = set(streams) - set(STREAMS)
        if unknown:
            raise ValueError(f"unknown raw streams {sorted(unknown)}; known: {sorted(STREAMS)}")
        self.layer = layer
        self.cal = calibration
        self.streams = tuple(streams)
        self.wait_n = int(round(wait_s * layer.fs_hz))
        cap = int(capacity_s * layer.fs_hz)
        self._rings = {s: _Ring(cap, 3 if STREAMS[s][1] == 1 else 1) for s in self.streams}
        self.capacity = cap
        self.cursor: int | None = None
        self.grip_tare = np.zeros(6)
        self.lost_samples = 0
        self._c = calibration.grip_c

    def _file(self, until_clock_k: int | None) -> None:
        for name in self.streams:
            aid, per_frame = STREAMS[name]
            k, v = self.layer.take(aid, until_clock_k)
            ring = self._rings[name]
            if per_frame == 3:  # three samples of one value per frame
                ks = (k[:, None] + np.arange(3)).ravel()
                ring.put(ks, v.reshape(-1, 1))
            else:
                ring.put(k, v)

    def poll(self, until_clock_k: int | None = None) -> list[Block | Gap]:
        """Everything that became complete (or certainly lost) since the last call, in order;
        with ``until_clock_k``, from the frames that arrived before that CLOCK only (see
        :meth:`~drivers.can_layer.CanLayer.take`)."""
        self._file(until_clock_k)
        rings = self._rings.values()
        if any(r.first is None for r in rings):
            return []
        if self.cursor is None:
            self.cursor = max(r.first for r in rings)
        top = max(r.hi for r in rings)
        limit = min(max(r.hi + 1, top + 1 - self.wait_n) for r in rings)
        out: list[Block | Gap] = []
        c = self.cursor
        if limit - c > self.capacity:  # the consumer fell behind the ring: those are gone
            lost = limit - self.capacity - c
            out.append(Gap(c, lost, self.streams))
            self.lost_samples += lost
            c = limit - self.capacity
        if limit <= c:
            return out
        idx = np.arange(c, limit) % self.capacity
        have = np.vstack([r.present[idx] for r in rings])
        complete = have.all(axis=0)
        edges = np.flatnonzero(np.diff(complete.astype(np.int8))) + 1
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([edges, [complete.size]])
        for s, e in zip(starts.tolist(), ends.tolist()):
            if complete[s]:
                out.append(self._block(c + s, idx[s:e]))
            else:
                missing = tuple(n for n, row in zip(self.streams, have) if not row[s:e].all())
                out.append(Gap(c + s, e - s, missing))
                self.lost_samples += e - s
        for r in rings:
            r.present[idx] = False
        self.cursor = limit
        return out

    def _block(self, k0: int, idx: NDArray[np.int64]) -> Block:
        cal, data = self.cal, {}
        r = self._rings
        grip_raw = None
        if "enc" in r:
            angle = r["enc"].values[idx, 0] * cal.angle_rad_per_count
            data["lever_angle"] = angle
            data["theta_cd"] = angle - cal.theta0_rad
        if "force" in r:
            force = r["force"].values[idx, 0] * cal.force_n_per_count
            data["stinger_force"] = force
            data["stinger_torque"] = force * cal.r_crank_m
        if "acc" in r:
            data["seat_accel"] = r["acc"].values[idx, 0] * cal.accel_m_s2_per_count
        if "ft6_a" in r and "ft6_b" in r:
            grip_raw = np.vstack([r["ft6_a"].values[idx].T, r["ft6_b"].values[idx].T]).astype(
                float)
            wrench = self._c @ (grip_raw - self.grip_tare[:, None])
            for i, comp in enumerate(("fx", "fy", "fz", "mx", "my", "mz")):
                data[f"grip_{comp}"] = wrench[i]
            data["grip_torque"] = cal.grip_torque_nm(wrench)
        if "mon" in r:
            mon = r["mon"].values[idx]
            data["drive_voltage"] = mon[:, 0] * cal.drive_v_per_count
            data["coil_current"] = mon[:, 1] * cal.current_a_per_count
        return Block(k0, data, grip_raw)

    def set_grip_tare(self, raw_mean: NDArray[np.float64]) -> None:
        """Tare of the grip load cell: raw counts read with the hand off (ICD §4)."""
        tare = np.asarray(raw_mean, dtype=float)
        if tare.shape != (6,) or not np.all(np.isfinite(tare)):
            raise ValueError(f"grip tare must be 6 finite raw values, got {tare!r}")
        self.grip_tare = tare
