"""Host side of the shaker output module (rig-icd.md §5).

Commands wait for their SHK_ACK (matched by sequence number) and raise a clear error on a
refusal, a fault or a timeout. Drive is written ahead of the play position from numpy arrays in
volts, after the service's own limit check; the module's buffer level, underruns and interlocks
come from SHK_BUF.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

import icd
from icd.defaults import DRIVE_V_PER_COUNT
from drivers.can_layer import CanLayer
from drivers.config import SafetyLimits

__all__ = ["ShakerDriver", "ShakerError", "ShakerLimitError", "ShakerStatus"]


class ShakerError(RuntimeError):
    """The shaker module refused, faulted or did not answer."""


class ShakerLimitError(ShakerError):
    """Drive outside the service's limits; nothing was sent."""


@dataclass(frozen=True)
class ShakerStatus:
    state: str  # disabled / enabled / fault
    k_end: int
    underruns: int
    interlocks: tuple[str, ...]


def interlock_names(bits: int) -> tuple[str, ...]:
    """Names of the SHK_BUF interlock bits that are set."""
    return tuple(f.name.lower() for f in icd.Interlock if bits & f)


class ShakerDriver:
    """Commands and drive for the shaker output module on a CAN layer."""

    def __init__(self, layer: CanLayer, limits: SafetyLimits, *, drive_v_per_count: float = DRIVE_V_PER_COUNT,
                 ack_timeout_s: float = 0.5) -> None:
        self.layer = layer
        self.limits = limits
        self.v_per_count = drive_v_per_count
        self.ack_timeout_s = ack_timeout_s
        self._seq = 0

    def _command(self, cmd: icd.ShakerCommand) -> icd.ShakerAck:
        self._seq = (self._seq + 1) & 0xFF
        seq = self._seq
        self.layer.send(icd.SHK_CMD, icd.ShakerCmd(int(cmd), seq).encode())
        ack = self.layer.wait_ack(seq, self.ack_timeout_s)
        name = cmd.name.lower()
        if ack is None:
            raise ShakerError(f"shaker module did not acknowledge {name} within "
                              f"{self.ack_timeout_s} s")
        if ack.result == icd.AckResult.REFUSED:
            raise ShakerError(f"shaker module refused {name}: {self._why_refused()}")
        if ack.result == icd.AckResult.FAULT:
            status = self.status()
            raise ShakerError(f"shaker module is in fault, {name} not done; interlocks: "
                              f"{', '.join(status.interlocks) if status else 'unknown'}")
        return ack

    def _why_refused(self) -> str:
        s = self.layer.safety
        if s is None:
            return "no SAFETY frame received"
        reasons = []
        if s.estop:
            reasons.append("e-stop pressed")
        if not s.shaker_attached:
            reasons.append("stinger not attached")
        return ", ".join(reasons) or "host heartbeat not seen by the module"

    def enable(self) -> None:
        self._command(icd.ShakerCommand.ENABLE)

    def disable(self) -> None:
        self._command(icd.ShakerCommand.DISABLE)

    def reset_fault(self) -> None:
        self._command(icd.ShakerCommand.RESET_FAULT)

    def write(self, k0: int, volts: ArrayLike) -> None:
        """Send drive samples for ``k0, k0+1, …`` (volts); checked against the limits first."""
        v = np.asarray(volts, dtype=float)
        peak = float(np.max(np.abs(v))) if v.ndim == 1 and v.size else 0.0
        if v.ndim != 1 or not np.isfinite(peak):  # a NaN or an infinity makes the peak one
            raise ShakerLimitError("drive must be a 1-D array of finite volts")
        if peak > self.limits.drive_v:
            i = int(np.argmax(np.abs(v)))
            raise ShakerLimitError(f"drive {v[i]:+.3f} V at sample {k0 + i} exceeds the "
                                   f"limit of ±{self.limits.drive_v} V; nothing sent")
        n = v.size
        pad = (-n) % 3
        if pad:  # whole triplets: the last value repeated
            v = np.concatenate([v, np.full(pad, v[-1] if n else 0.0)])
        counts = np.rint(v / self.v_per_count).astype(np.int16)
        frames = (n + pad) // 3
        self.layer.send_rows(icd.SHK_DRIVE, icd.encode_triplets(
            k0 + 3 * np.arange(frames), counts.reshape(frames, 3)))

    def status(self) -> ShakerStatus | None:
        b = self.layer.shaker_buffer
        if b is None:
            return None
        # the state from the latest of SHK_BUF and SHK_ACK: a disable is acknowledged before
        # the next SHK_BUF (which, in virtual time, comes only with the next grant)
        state = icd.state_name(icd.ModuleState, self.layer.shaker_module_state)
        return ShakerStatus(state, b.k_end, b.underruns, interlock_names(b.interlocks))
