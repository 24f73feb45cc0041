"""Rig side of the shaker output module (rig-icd.md §5).

States disabled → enabled → fault. While enabled it plays the buffered drive sample ``k`` at
clock sample ``k``; the buffer reaches at most ``buffer_s`` ahead of the play position; a drive
frame for a buffered sample replaces it. Disable or fault ramps the output linearly to 0 V
over ``ramp_s`` and clears the buffer. Interlocks (host heartbeat lost, stinger force limit,
e-stop, continuous underrun) trip the fault; drive beyond the limit is clamped and flagged.

Time is the rig's sample index only; nothing here reads a wall clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from icd import HOST_WATCHDOG_S, MODULE_TRANSITIONS, AckResult, Interlock, ModuleState, ShakerCommand, \
    transition_problem
from icd.defaults import DRIVE_V_PER_COUNT

__all__ = ["ShakerModule", "ShakerModuleParams", "PlayResult"]


class ShakerModuleParams(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    buffer_s: float = Field(2.0, gt=0)
    ramp_s: float = Field(0.1, gt=0)
    underrun_trip_s: float = Field(0.25, gt=0)
    host_watchdog_s: float = Field(HOST_WATCHDOG_S, gt=0)
    force_limit_n: float = Field(400.0, gt=0)
    drive_limit_v: float = Field(10.0, gt=0)
    drive_v_per_count: float = Field(DRIVE_V_PER_COUNT, gt=0)  # the truth; the host calibrates its own


@dataclass
class PlayResult:
    """Voltages played over a span of samples; ``trip_at`` is where the module faulted."""

    volts: NDArray[np.float64]
    trip_at: int | None


class ShakerModule:
    """The shaker output module's state machine and drive buffer."""

    def __init__(self, fs_hz: float, params: ShakerModuleParams = ShakerModuleParams()) -> None:
        self.p = params
        self.fs_hz = fs_hz
        self.capacity = int(round(params.buffer_s * fs_hz))
        self._values = np.zeros(self.capacity)
        self._valid = np.zeros(self.capacity, dtype=bool)
        self._ramp_n = max(1, int(round(params.ramp_s * fs_hz)))
        self._underrun_trip_n = int(round(params.underrun_trip_s * fs_hz))
        self._watchdog_n = int(round(params.host_watchdog_s * fs_hz))
        self.state = ModuleState.DISABLED  # at power-up
        self.k_play = 0  # next sample to play
        self.underruns = 0
        self._underrun_run = 0
        self.interlocks = Interlock(0)
        self.last_output_v = 0.0
        self._ramp_from_v = 0.0
        self._ramp_left = 0
        self.last_host_hb_k: int | None = None
        self.amplifier_fault = False

    # -- host-facing -------------------------------------------------------------------------

    def _enter(self, state: ModuleState) -> None:
        """Change state as the ICD's state machine allows (anything else is a bug here)."""
        problem = transition_problem(MODULE_TRANSITIONS, self.state, state)
        if problem:
            raise RuntimeError(f"simulated shaker module: {problem}")
        self.state = state

    def host_alive(self, k: int) -> bool:
        return self.last_host_hb_k is not None and k - self.last_host_hb_k < self._watchdog_n

    def on_heartbeat(self, k: int) -> None:
        self.last_host_hb_k = k

    def command(self, cmd: int, k: int, *, estop: bool, attached: bool) -> tuple[int, int]:
        """Apply SHK_CMD; return (result, module state) for the SHK_ACK."""
        if cmd == ShakerCommand.ENABLE:
            if self.state == ModuleState.ENABLED:
                return AckResult.DONE, self.state
            if self.state == ModuleState.FAULT:
                return AckResult.FAULT, self.state
            if estop or not attached or not self.host_alive(k) or self.amplifier_fault:
                return AckResult.REFUSED, self.state
            self._enter(ModuleState.ENABLED)
            self._underrun_run = 0
            return AckResult.DONE, self.state
        if cmd == ShakerCommand.DISABLE:
            if self.state == ModuleState.ENABLED:
                self._stop(ModuleState.DISABLED)
            return AckResult.DONE, self.state
        if cmd == ShakerCommand.RESET_FAULT:
            if self.state != ModuleState.FAULT:
                return AckResult.REFUSED, self.state
            if self.amplifier_fault:
                return AckResult.FAULT, self.state
            self._enter(ModuleState.DISABLED)
            self.interlocks = Interlock(0)
            return AckResult.DONE, self.state
        return AckResult.REFUSED, self.state

    def write_drive(self, k0: int, raw: tuple[int, ...]) -> None:
        """Buffer drive samples ``k0, k0+1, …`` (raw counts); past or too-far samples drop."""
        self.write_drive_rows(np.array([k0], dtype=np.int64), np.array([raw], dtype=np.int64))

    def write_drive_rows(self, k0: NDArray[np.int64], raw: NDArray[np.integer]) -> None:
        """:meth:`write_drive` for many frames at once (``raw``: (frames, samples) counts, in
        the order they arrived: a later frame's sample replaces an earlier one's)."""
        if self.state != ModuleState.ENABLED:
            return
        ks = (k0[:, None] + np.arange(raw.shape[1])).ravel()
        volts = raw.ravel() * self.p.drive_v_per_count
        keep = (ks >= self.k_play) & (ks < self.k_play + self.capacity)
        ks, volts = ks[keep], volts[keep]
        if ks.size > 1 and not (np.diff(ks) > 0).all():  # a sample written twice (a rewrite)
            _, last = np.unique(ks[::-1], return_index=True)  # the last frame for each sample
            pick = ks.size - 1 - last
            ks, volts = ks[pick], volts[pick]
        self._values[ks % self.capacity] = volts
        self._valid[ks % self.capacity] = True

    @property
    def k_end(self) -> int:
        """First sample index at or after the play position with no drive buffered."""
        i = self.k_play % self.capacity
        ahead = np.concatenate((self._valid[i:], self._valid[:i]))  # from the play position on
        first_missing = int(np.argmin(ahead))
        return self.k_play + (first_missing if not ahead[first_missing] else self.capacity)

    # -- rig-facing --------------------------------------------------------------------------

    def trip(self, reason: Interlock) -> None:
        """Fault now (an interlock or the amplifier): ramp to 0 V and clear the buffer."""
        self.interlocks |= reason
        if self.state != ModuleState.FAULT:
            self._stop(ModuleState.FAULT)

    def amplifier_failed(self) -> None:
        self.amplifier_fault = True
        self.trip(Interlock(0))

    def _stop(self, state: ModuleState) -> None:
        self._enter(state)
        self._valid[:] = False
        self._ramp_from_v = self.last_output_v
        self._ramp_left = self._ramp_n if self.last_output_v != 0.0 else 0

    def next_event(self, k: int) -> int | None:
        """The first sample ≥ k at which a trip is already certain (watchdog or underrun)."""
        if self.state != ModuleState.ENABLED:
            return None
        events = []
        if self.last_host_hb_k is not None:
            events.append(self.last_host_hb_k + self._watchdog_n)
        end = self.k_end
        events.append(end + self._underrun_trip_n - self._underrun_run if end == k else
                      end + self._underrun_trip_n)
        return max(k, min(events))

    def play(self, n: int) -> NDArray[np.float64]:
        """Voltages for the next ``n`` samples (no trip inside the span; see next_event)."""
        k0 = self.k_play
        volts = np.zeros(n)
        if self.state == ModuleState.ENABLED:
            idx = (k0 + np.arange(n)) % self.capacity
            valid = self._valid[idx]
            volts = np.where(valid, self._values[idx], 0.0)
            self._valid[idx] = False
            over = np.abs(volts) > self.p.drive_limit_v
            if np.any(over):
                self.interlocks |= Interlock.DRIVE_LIMIT
                volts = np.clip(volts, -self.p.drive_limit_v, self.p.drive_limit_v)
            missing = ~valid
            self.underruns += int(np.sum(missing))
            if missing.any():
                self.interlocks |= Interlock.UNDERRUN
            # length of the underrun run still going at the end of the span
            last_valid = np.flatnonzero(valid)
            self._underrun_run = (
                n - 1 - int(last_valid[-1]) if last_valid.size else self._underrun_run + n
            )
        elif self._ramp_left > 0:
            steps = np.arange(1, n + 1)
            done = self._ramp_n - self._ramp_left
            frac = np.clip(1.0 - (done + steps) / self._ramp_n, 0.0, 1.0)
            volts = self._ramp_from_v * frac
            self._ramp_left = max(0, self._ramp_left - n)
        self.k_play = k0 + n
        if n:
            self.last_output_v = float(volts[-1])
        return volts

    def check(self, k: int, *, estop: bool) -> None:
        """Interlocks that depend only on time and inputs, evaluated at sample ``k``."""
        if self.state != ModuleState.ENABLED:
            return
        if estop:
            self.trip(Interlock.ESTOP)
        elif not self.host_alive(k):
            self.trip(Interlock.HOST_WATCHDOG)
        elif self._underrun_run >= self._underrun_trip_n:
            self.trip(Interlock.UNDERRUN)
