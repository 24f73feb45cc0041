"""Closed-loop random control: one law for the stinger force and the seat acceleration.

Each control frame the controller adds the frame's (drive, control) pair to a Welch estimate
of the drive → control FRF ``Ĥ`` (the analysis core's accumulator), predicts the controlled
PSD as ``|Ĥ|²·G_drive`` — a low-variance estimate, where one frame's raw PSD would scatter by
several dB per line — and corrects the drive PSD toward the target with a relaxation factor
and a per-frame step limit. The level ramps up from ``start_db`` over ``ramp_frames`` frames.
Lines outside ``warn_db`` warn; outside ``abort_db`` (per line) or ``rms_abort_db`` (overall)
at full level, the run must abort. Drive RMS is held below the service's limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from analysis.frf import WelchAccumulator
from protocols.definition import Control, Excitation

__all__ = ["ControlStatus", "RandomController"]


@dataclass(frozen=True)
class ControlStatus:
    frame: int
    level_db: float
    max_error_db: float
    rms_error_db: float
    drive_rms: float
    converged: bool
    warn: bool
    abort: bool
    error_db: NDArray[np.float64]  # per line, predicted control PSD against target

    def to_dict(self) -> dict:
        return {"frame": self.frame, "level_db": self.level_db,
                "max_error_db": self.max_error_db, "rms_error_db": self.rms_error_db,
                "drive_rms": self.drive_rms, "converged": self.converged, "warn": self.warn,
                "abort": self.abort, "error_db": np.round(self.error_db, 3).tolist()}


class RandomController:
    """See the module docstring; ``freq_hz`` are the synthesiser's lines."""

    def __init__(self, fs_hz: float, freq_hz: NDArray[np.float64], excitation: Excitation,
                 control: Control, drive_rms_limit: float) -> None:
        self.ctl = control
        self.exc = excitation
        lo, hi = excitation.band_hz
        self.freq_hz = freq_hz
        self.target_psd = np.full(freq_hz.size, excitation.level_rms**2 / (hi - lo))
        self.level_db = excitation.start_db
        self._ramp_step = -excitation.start_db / max(excitation.ramp_frames, 1)
        self.drive_rms_limit = drive_rms_limit
        self.acc = WelchAccumulator(fs_hz, control.frame_s, 0.0, "hann",
                                    band_hz=(float(freq_hz[0]), float(freq_hz[-1])))
        if self.acc.freq_hz.size != freq_hz.size:
            raise ValueError("control frame grid and synthesiser grid differ")
        self.df = float(freq_hz[1] - freq_hz[0]) if freq_hz.size > 1 else 1.0
        self.drive_psd = self._limited(self.target_psd * 10 ** (self.level_db / 10)
                                       / control.initial_gain**2)
        self.frames = 0

    def _limited(self, psd: NDArray[np.float64]) -> NDArray[np.float64]:
        rms = np.sqrt(np.sum(psd) * self.df)
        if rms > self.drive_rms_limit:
            psd = psd * (self.drive_rms_limit / rms) ** 2
        return psd

    @property
    def at_full_level(self) -> bool:
        return self.level_db >= -1e-9

    def frame_done(self, drive: NDArray[np.float64], control: NDArray[np.float64]
                   ) -> ControlStatus:
        """Digest one frame of drive and measured control; return the status, update drive."""
        self.acc.add(drive, control)
        self.frames += 1
        h = self.acc.result().h1
        predicted = np.abs(h) ** 2 * self.drive_psd
        wanted = self.target_psd * 10 ** (self.level_db / 10)
        with np.errstate(divide="ignore"):
            error_db = 10 * np.log10(predicted / wanted)
        rms_error_db = float(10 * np.log10(np.sum(predicted) / np.sum(wanted)))
        max_err = float(np.max(np.abs(error_db)))
        full = self.at_full_level
        status = ControlStatus(
            frame=self.frames, level_db=self.level_db, max_error_db=max_err,
            rms_error_db=rms_error_db,
            drive_rms=float(np.sqrt(np.sum(self.drive_psd) * self.df)),
            converged=full and max_err <= self.ctl.tolerance_db,
            warn=full and max_err > self.ctl.warn_db,
            abort=full and (max_err > self.ctl.abort_db
                            or abs(rms_error_db) > self.ctl.rms_abort_db),
            error_db=error_db,
        )
        # next frame: ramp the level, move the drive toward the target
        if not full:
            self.level_db = min(0.0, self.level_db + self._ramp_step)
        wanted = self.target_psd * 10 ** (self.level_db / 10)
        with np.errstate(divide="ignore", invalid="ignore"):
            step_db = np.where(np.abs(h) > 0, 10 * np.log10(wanted / predicted), 0.0)
        step_db = np.clip(self.ctl.relaxation * step_db, -self.ctl.max_step_db,
                          self.ctl.max_step_db)
        self.drive_psd = self._limited(self.drive_psd * 10 ** (step_db / 10))
        return status
