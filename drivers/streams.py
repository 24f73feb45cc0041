"""Calibrated sensor streams aligned on the sample index.

:class:`SensorStreams` pulls the raw data frames from the :class:`~drivers.can_layer.CanLayer`,
files every sample at its index ``k`` in one ring-buffer table of all streams, and hands consumers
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
from drivers.can_layer import DATA_IDS, CanLayer, DataFrames
from icd.calibration import Calibration

__all__ = ["CHANNELS", "IMU_ANGULAR_ACCEL_CHANNELS", "IMU_FORCE_CHANNELS", "IMU_RATE_CHANNELS",
           "OPTIONAL_STREAMS", "STREAMS", "Block", "Gap", "SensorStreams"]

#: Raw streams: name → (frame ID, samples per frame).
STREAMS: dict[str, tuple[int, int]] = {
    "enc": (icd.ENC_DATA, 3),
    "force": (icd.FORCE_DATA, 3),
    "acc": (icd.ACC_DATA, 3),
    "ft6_a": (icd.FT6_A, 1),
    "ft6_b": (icd.FT6_B, 1),
    "mon": (icd.SHK_MON, 1),
    "imu_acc": (icd.IMU_ACC, 1),
    "imu_gyr": (icd.IMU_GYR, 1),
}
#: Raw streams of optional nodes (icd.OPTIONAL_NODES): kept if the rig sends them from the
#: start, left out of every block if it does not (a rig without a seat IMU).
OPTIONAL_STREAMS: frozenset[str] = frozenset({"imu_acc", "imu_gyr"})
#: The seat IMU's channels: specific force along its x, y, z (FRD, tared at neutral) and the
#: angular rate about them (rig-icd.md §4).
IMU_FORCE_CHANNELS = ("imu_fx", "imu_fy", "imu_fz")
IMU_RATE_CHANNELS = ("imu_wx", "imu_wy", "imu_wz")
#: Angular acceleration about the IMU's x, y, z: the rate's backward difference
#: ``(w[k] − w[k−1])·fs``, the derivative at ``k − ½``; an FRF estimator made exact by
#: :func:`analysis.frf.backward_difference_response`.
IMU_ANGULAR_ACCEL_CHANNELS = ("imu_ax", "imu_ay", "imu_az")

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
    **{c: ("m/s²", ("imu_acc",)) for c in IMU_FORCE_CHANNELS},
    **{c: ("rad/s", ("imu_gyr",)) for c in IMU_RATE_CHANNELS},
    **{c: ("rad/s²", ("imu_gyr",)) for c in IMU_ANGULAR_ACCEL_CHANNELS},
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


#: columns of each raw stream in the sample table (3 for the six-axis halves and the monitor,
#: 1 for the others), and the first of them
_WIDTHS = {name: 3 if per_frame == 1 else 1 for name, (_, per_frame) in STREAMS.items()}
_COLUMNS = dict(zip(_WIDTHS, np.cumsum([0, *_WIDTHS.values()]).tolist()))
_WIDTH = sum(_WIDTHS.values())
_OFFSETS = np.arange(3)


class SensorStreams:
    """Aligned, calibrated blocks from a CAN layer (see the module docstring).

    One table holds every raw stream's samples, a row per sample index (modulo its capacity)
    and a presence flag per stream, so that a step's frames are filed and its blocks cut with
    a few array operations whatever the number of streams.
    """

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
        self.capacity = cap
        self.cursor: int | None = None
        self.grip_tare = np.zeros(6)
        self.lost_samples = 0
        self._c = calibration.grip_c
        self._values = np.zeros((cap, _WIDTH), dtype=np.int16)
        self._present = np.zeros((cap, len(self.streams)), dtype=bool)
        self._hi = np.full(len(self.streams), -1, dtype=np.int64)  # highest sample filed
        self._first = np.full(len(self.streams), -1, dtype=np.int64)  # first, −1: none yet
        # per CAN layer stream (DATA_IDS order): its slot here (−1: not kept), and where a
        # frame's three values go: rows (sample offsets) and columns of the table
        aids = [STREAMS[name][0] for name in self.streams]
        self._slot = np.array([aids.index(aid) if aid in aids else -1 for aid in DATA_IDS])
        self._keeps_all = bool((self._slot >= 0).all())
        by_aid = {aid: name for name, (aid, _) in STREAMS.items()}
        triplet = np.array([STREAMS[by_aid[aid]][1] == 3 for aid in DATA_IDS])[:, None]
        first_column = np.array([_COLUMNS[by_aid[aid]] for aid in DATA_IDS])[:, None]
        self._row_offsets = np.where(triplet, _OFFSETS, 0)
        self._columns = first_column + np.where(triplet, 0, _OFFSETS)
        self._started = False  # every stream has filed a sample
        self._optional = np.array([name in OPTIONAL_STREAMS for name in self.streams])
        self._active = np.ones(len(self.streams), dtype=bool)  # decided at the start
        self._rate_before: tuple[int, NDArray[np.float64]] | None = None  # (k, last rates)

    def _file(self, until_clock_k: int | None) -> None:
        got = self.layer.take_data(until_clock_k)
        if not self._keeps_all:
            kept = self._slot[got.stream] >= 0
            got = DataFrames(got.stream[kept], got.k[kept], got.v[kept])
        if not got.k.size:
            return
        ks = got.k[:, None] + self._row_offsets[got.stream]  # (frames, 3) sample indices
        rows = ks % self.capacity
        self._values.reshape(-1)[(rows * _WIDTH + self._columns[got.stream]).ravel()] = \
            got.v.ravel()
        slots = np.broadcast_to(self._slot[got.stream][:, None], ks.shape)
        self._present.reshape(-1)[(rows * len(self.streams) + slots).ravel()] = True
        np.maximum.at(self._hi, slots.ravel(), ks.ravel())
        if not self._started:
            first = np.full_like(self._first, np.iinfo(np.int64).max)
            np.minimum.at(first, slots.ravel(), ks.ravel())
            new = (self._first < 0) & (first < np.iinfo(np.int64).max)
            self._first[new] = first[new]
            required = ~self._optional
            self._started = bool((self._first[required] >= 0).all())
            if self._started:  # an optional stream not there from the start is left out
                self._active = (self._first >= 0) | required

    def poll(self, until_clock_k: int | None = None) -> list[Block | Gap]:
        """Everything that became complete (or certainly lost) since the last call, in order;
        with ``until_clock_k``, from the frames that arrived before that CLOCK only (see
        :meth:`~drivers.can_layer.CanLayer.take_data`)."""
        self._file(until_clock_k)
        if not self._started:
            return []
        if self.cursor is None:
            self.cursor = int(self._first[self._active].max())
        hi = self._hi[self._active]
        top = int(hi.max())
        limit = int(np.maximum(hi + 1, top + 1 - self.wait_n).min())
        out: list[Block | Gap] = []
        c = self.cursor
        if limit - c > self.capacity:  # the consumer fell behind the ring: those are gone
            lost = limit - self.capacity - c
            out.append(Gap(c, lost, self.streams))
            self.lost_samples += lost
            c = limit - self.capacity
        if limit <= c:
            return out
        first = c % self.capacity
        idx = (slice(first, first + limit - c) if first + limit - c <= self.capacity
               else np.arange(c, limit) % self.capacity)
        have = self._present[idx][:, self._active]
        active = tuple(n for n, on in zip(self.streams, self._active) if on)
        complete = have.all(axis=1)
        if complete.all():
            out.append(self._block(c, idx))
        else:
            idx = np.arange(c, limit) % self.capacity
            edges = np.flatnonzero(np.diff(complete.astype(np.int8))) + 1
            starts = np.concatenate([[0], edges])
            ends = np.concatenate([edges, [complete.size]])
            for s, e in zip(starts.tolist(), ends.tolist()):
                if complete[s]:
                    out.append(self._block(c + s, idx[s:e]))
                else:
                    missing = tuple(n for n, col in zip(active, have[s:e].T)
                                    if not col.all())
                    out.append(Gap(c + s, e - s, missing))
                    self.lost_samples += e - s
        self._present[idx] = False
        self.cursor = limit
        return out

    def _block(self, k0: int, idx: NDArray[np.int64] | slice) -> Block:
        cal, data = self.cal, {}
        have = {n for n, on in zip(self.streams, self._active) if on}
        rows = self._values[idx].astype(float)
        grip_raw = None
        if "enc" in have:
            angle = rows[:, _COLUMNS["enc"]] * cal.angle_rad_per_count
            data["lever_angle"] = angle
            data["theta_cd"] = angle - cal.theta0_rad
        if "force" in have:
            force = rows[:, _COLUMNS["force"]] * cal.force_n_per_count
            data["stinger_force"] = force
            data["stinger_torque"] = force * cal.r_crank_m
        if "acc" in have:
            data["seat_accel"] = rows[:, _COLUMNS["acc"]] * cal.accel_m_s2_per_count
        if "ft6_a" in have and "ft6_b" in have:
            a = _COLUMNS["ft6_a"]
            grip_raw = rows[:, a:a + 6].T  # ft6_a's three columns, then ft6_b's
            wrench = self._c @ (grip_raw - self.grip_tare[:, None])
            for i, comp in enumerate(("fx", "fy", "fz", "mx", "my", "mz")):
                data[f"grip_{comp}"] = wrench[i]
            data["grip_torque"] = cal.grip_torque_nm(wrench)
        if "mon" in have:
            m = _COLUMNS["mon"]
            data["drive_voltage"] = rows[:, m] * cal.drive_v_per_count
            data["coil_current"] = rows[:, m + 1] * cal.current_a_per_count
        if "imu_acc" in have:
            a = _COLUMNS["imu_acc"]
            for i, name in enumerate(IMU_FORCE_CHANNELS):
                data[name] = rows[:, a + i] * cal.imu_accel_m_s2_per_count
        if "imu_gyr" in have:
            g = _COLUMNS["imu_gyr"]
            rates = rows[:, g:g + 3] * cal.imu_rate_rad_s_per_count
            n = rates.shape[0]
            # the sample before the block: the last one of the block before, if adjacent
            before = self._rate_before
            first = before[1] if before is not None and before[0] == k0 - 1 else rates[0]
            accel = np.diff(rates, axis=0, prepend=first[None, :]) * self.layer.fs_hz
            self._rate_before = (k0 + n - 1, rates[-1].copy())
            for i, (name, acc) in enumerate(zip(IMU_RATE_CHANNELS, IMU_ANGULAR_ACCEL_CHANNELS)):
                data[name], data[acc] = rates[:, i], accel[:, i]
        return Block(k0, data, grip_raw)

    @property
    def active(self) -> tuple[str, ...]:
        """The raw streams its blocks carry (an optional node's only if the rig has it; all
        of them until the streams start)."""
        return tuple(n for n, on in zip(self.streams, self._active) if on)

    def set_grip_tare(self, raw_mean: NDArray[np.float64]) -> None:
        """Tare of the grip load cell: raw counts read with the hand off (ICD §4)."""
        tare = np.asarray(raw_mean, dtype=float)
        if tare.shape != (6,) or not np.all(np.isfinite(tare)):
            raise ValueError(f"grip tare must be 6 finite raw values, got {tare!r}")
        self.grip_tare = tare
