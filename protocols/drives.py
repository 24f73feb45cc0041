"""Drive loops: what the actuator is sent and how it is corrected, frame by frame.

A drive loop is the one thing that differs between random and periodic excitation during a run:
it synthesises the drive (:meth:`DriveLoop.take`), digests each control frame of played drive
and measured control channel (:meth:`DriveLoop.frame_done`) and is frozen for the acquisition
when the signal must stay as it is (:meth:`DriveLoop.hold`). The runner does the rest.

- :class:`RandomDrive`: band-limited random noise whose PSD the random controller corrects
  (frames of ``control.frame_s``).
- :class:`MultisineDrive`: a periodic multisine of period ``acquisition.record_s`` whose
  complex amplitude per excited line is corrected toward a low-crest-factor target on the
  *controlled* signal, one period per control frame; held fixed while acquiring, so every
  acquired period is the same periodic steady state.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from analysis.multisine import (band_lines, crest_factor, interleave, low_crest_phases,
                               multisine_lines, synthesize)
from protocols.control import ControlStatus, RandomController
from protocols.definition import Control, Excitation, TestDefinition
from protocols.random_synth import RandomSynth

__all__ = ["DriveLoop", "MultisineDrive", "RandomDrive", "drive_for", "frf_lines_hz"]

#: Seed of the random-odd line draw: the same for every test, so a campaign's FRFs share lines.
LINE_SET_SEED = 1
_FORGET = 0.5


class DriveLoop(Protocol):
    frame_n: int  #: samples per control frame
    freq_hz: NDArray[np.float64]  #: lines the control reports errors on

    def take(self, n: int) -> NDArray[np.float64]: ...
    def frame_done(self, drive: NDArray[np.float64], control: NDArray[np.float64]
                   ) -> ControlStatus: ...
    def hold(self) -> None: ...
    @property
    def at_full_level(self) -> bool: ...


class RandomDrive:
    """Random synthesiser and random controller; the control goes on while acquiring."""

    def __init__(self, excitation: Excitation, control: Control, fs_hz: float,
                 rng: np.random.Generator, drive_rms_limit: float) -> None:
        self.synth = RandomSynth(fs_hz, control.frame_s, excitation.band_hz,
                                 excitation.crest_factor, rng)
        self.controller = RandomController(fs_hz, self.synth.freq_hz, excitation, control,
                                           drive_rms_limit)
        self.synth.set_psd(self.controller.drive_psd)
        self.frame_n = int(round(control.frame_s * fs_hz))
        self.freq_hz = self.controller.freq_hz

    @property
    def at_full_level(self) -> bool:
        return self.controller.at_full_level

    def take(self, n: int) -> NDArray[np.float64]:
        return self.synth.take(n)

    def frame_done(self, drive: NDArray[np.float64], control: NDArray[np.float64]
                   ) -> ControlStatus:
        status = self.controller.frame_done(drive, control)
        self.synth.set_psd(self.controller.drive_psd)
        return status

    def hold(self) -> None:
        """Random excitation is stationary whatever the control does: nothing to freeze."""


class MultisineDrive:
    """A periodic multisine, controlled per excited line on the periodic steady state.

    Target on the controlled channel: ``T``, amplitude ``level_rms·sqrt(2/K)`` on each of the
    ``K`` excited lines (rms ``level_rms`` over the band, like the random target; with
    ``match = "peak"`` the rms is raised by ``crest_factor / design crest factor`` so that the
    peak is the random test's), phases from :func:`~analysis.multisine.low_crest_phases`.
    Period ``q`` is synthesised as ``g_q·D`` — ``D`` the full-level drive spectrum, ``g_q`` the
    ramp gain, rising from ``start_db`` over ``ramp_frames`` periods. Each measured period ``p``
    (played spectrum ``S_p`` known) adds to a least-squares estimate
    ``Ĥ = Σ w C_p S_p* / Σ w |S_p|²`` whose older periods are weighted down by ``_FORGET`` each
    (their transients are the largest); then ``D ← D·(T/(Ĥ D))^α`` (``α`` the relaxation, the
    magnitude step limited to twice ``max_step_db``). The update is absolute, so the one-period
    lag between measuring and playing (the drive is written ahead) never corrects twice. Each
    period's error is against the level it was played at. The drive's peak is held below
    ``drive_peak_limit``.

    Interleaved lines (the combined test's ``interleaved`` design): ``share`` 0 plays every
    second line of the set from the first, ``share`` 1 the others and one line beyond each end
    (:func:`~analysis.multisine.interleave`), at the same rms over the band, so each of its
    lines carries about twice the power; ``shares`` N > 2 inputs (the platform's axes in one
    run) each play every N-th line, N times the power. ``set_lines`` stays the whole set (the FRFs' lines).
    The loop is not coupled to the other actuator's: each controls its own lines, where the
    other plays nothing.

    Experiments (the combined test's ``alternating`` design): with ``signs`` of length 2 and
    ``block_periods`` E, period ``q`` belongs to experiment ``e = (q // E) % 2`` and plays
    ``signs[e]·g_q·D``. The first ``settle_periods`` of a block follow a switch: they are not
    used. The two actuators' loops are coupled (:attr:`partner`, set once both exist): each
    steady period adds, per line, the signed spectra both actuators played,
    ``x = [u_own, u_other]``, to one least-squares estimate of the controlled channel's two
    paths, ``C = G_own·u_own + G_other·u_other`` (normal equations forgotten by ``_FORGET``
    per period, and drawn toward ``[G₀, 0]`` — the initial gain, no coupling — by a ridge of
    10⁻³ of each input's energy, which decides only while one experiment alone cannot tell
    the two apart). The loop corrects its drive with ``G_own`` and judges its error on its
    own part, ``C − G_other·u_other``: the other actuator's contribution is known, not
    averaged out, so every steady period corrects, from the first block on.
    """

    def __init__(self, excitation: Excitation, control: Control, record_s: float,
                 fs_hz: float, drive_peak_limit: float, *, signs: tuple[float, ...] = (1.0,),
                 block_periods: int = 0, settle_periods: int = 1, share: int | None = None,
                 shares: int = 2) -> None:
        exc, ctl = excitation, control
        if len(signs) > 1 and not 1 <= settle_periods < block_periods:
            raise ValueError("alternating experiments need 1 ≤ settle_periods < block_periods")
        self.n = int(round(record_s * fs_hz))
        self.frame_n = self.n
        self.excited, self.unexcited = multisine_lines(self.n, fs_hz, exc.band_hz, exc.lines,
                                                       seed=LINE_SET_SEED)
        self.set_lines = self.excited
        if share is not None:
            self.excited = interleave(self.excited, shares)[share]
        self.freq_hz = self.excited * fs_hz / self.n
        phases = low_crest_phases(self.n, self.excited, np.ones(self.excited.size))
        shape = np.exp(1j * phases)
        # negated at block boundaries, or the seat's part of a combined test: start each
        # period near rest (a fault's stop at an acquisition's first step is then gentle too)
        if len(set(signs)) > 1 or (share is not None and exc.kind == "platform"):
            shape = _start_near_rest(self.n, self.excited, shape)
        self.design_crest_factor = crest_factor(synthesize(self.n, self.excited, shape))
        level_rms = exc.level_rms * (exc.crest_factor / self.design_crest_factor
                                     if exc.match == "peak" else 1.0)
        self.target = level_rms * np.sqrt(2.0 / self.excited.size) * shape
        self.ctl = ctl
        self.start_db = exc.start_db
        self.ramp_periods = max(exc.ramp_frames, 1)
        self.drive_peak_limit = drive_peak_limit
        self.signs = tuple(float(x) for x in signs)
        self.block_periods = block_periods
        self.settle_periods = settle_periods
        self.drive = self.target / ctl.initial_gain  # full-level drive spectrum D
        self.initial_gain = ctl.initial_gain
        #: the other actuator's loop of a combined test (its played spectra are known here)
        self.partner: MultisineDrive | None = None
        k = self.excited.size
        self._rr = np.zeros((k, 2, 2), dtype=complex)  # Σ x xᴴ per line, x = [u_own, u_other]
        self._ry = np.zeros((k, 2), dtype=complex)  # Σ C xᴴ per line
        self._experiments_seen: set[int] = set()
        self._cs = np.zeros(self.excited.size, dtype=complex)
        self._ss = np.zeros(self.excited.size)
        self._played: list[tuple[NDArray[np.complex128], float]] = []  # (unsigned S_q, g_q)
        self._buffer = np.zeros(0)
        self.frames = 0
        self.held = False
        self._last_full = False

    def experiment(self, period: int) -> int:
        return (period // self.block_periods) % len(self.signs) if len(self.signs) > 1 else 0

    def is_transient(self, period: int) -> bool:
        """Whether ``period`` is one of a block's first ``settle_periods`` after a switch."""
        return (len(self.signs) > 1 and period >= self.block_periods
                and period % self.block_periods < self.settle_periods)

    def level_db(self, period: int) -> float:
        """Ramp level of period ``period``, dB re the target (0 from ``ramp_frames`` on)."""
        return min(0.0, self.start_db * (1.0 - period / self.ramp_periods))

    def _limited(self, spectrum: NDArray[np.complex128]) -> NDArray[np.complex128]:
        peak = float(np.max(np.abs(synthesize(self.n, self.excited, spectrum))))
        return spectrum * (self.drive_peak_limit / peak) if peak > self.drive_peak_limit \
            else spectrum

    @property
    def at_full_level(self) -> bool:
        """Whether the last period measured was played at full level."""
        return self._last_full

    def take(self, n: int) -> NDArray[np.float64]:
        """The next ``n`` drive samples; whole periods are synthesised as they are needed."""
        parts = [self._buffer]
        have = self._buffer.size
        while have < n:
            q = len(self._played)
            if self.held and self._played:
                spectrum, gain = self._played[-1]
            else:
                gain = 10 ** (self.level_db(q) / 20)
                spectrum = self._limited(gain * self.drive)
            self._played.append((spectrum, gain))
            parts.append(synthesize(self.n, self.excited, self.signs[self.experiment(q)]
                                    * spectrum))
            have += self.n
        stream = np.concatenate(parts)
        self._buffer = stream[n:]
        return stream[:n]

    def line_spectrum(self, period: NDArray[np.float64]) -> NDArray[np.complex128]:
        """Amplitude spectrum of one period on the excited lines."""
        return np.fft.rfft(period)[self.excited] * (2.0 / self.n)

    def frame_done(self, drive: NDArray[np.float64], control: NDArray[np.float64]
                   ) -> ControlStatus:
        """Digest period ``frames`` (its played drive is known here; ``drive`` is unused)."""
        p = self.frames
        self.frames += 1
        played, gain = self._played[p]
        measured = self.line_spectrum(control)
        transient = self.is_transient(p)
        if self.partner is None:
            h, own = self._single_path(measured, played, transient)
            ready = True
        else:
            h, own = self._two_paths(p, measured, played, transient)
            ready = len(self._experiments_seen) == len(self.signs)
        wanted = self.target * gain
        with np.errstate(divide="ignore"):
            error_db = 20 * np.log10(np.abs(own) / np.abs(wanted))
        rms_error_db = float(10 * np.log10(np.sum(np.abs(own) ** 2)
                                           / np.sum(np.abs(wanted) ** 2)))
        max_err = float(np.max(np.abs(error_db)))
        full = self._last_full = gain >= 1.0 - 1e-12
        steady = full and ready and not transient
        status = ControlStatus(
            frame=self.frames, level_db=float(20 * np.log10(gain)), max_error_db=max_err,
            rms_error_db=rms_error_db,
            drive_rms=float(np.sqrt(np.sum(np.abs(played) ** 2) / 2.0)),
            converged=steady and max_err <= self.ctl.tolerance_db,
            warn=steady and max_err > self.ctl.warn_db,
            abort=steady and (max_err > self.ctl.abort_db
                              or abs(rms_error_db) > self.ctl.rms_abort_db),
            error_db=error_db,
        )
        if transient or self.held:
            return status
        alpha = self.ctl.relaxation
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(np.abs(h) > 0, self.target / (h * self.drive), 1.0)
        step_db = np.clip(alpha * 20 * np.log10(np.abs(ratio)), -2 * self.ctl.max_step_db,
                          2 * self.ctl.max_step_db)
        self.drive = self.drive * 10 ** (step_db / 20) * np.exp(1j * alpha * np.angle(ratio))
        return status

    def _single_path(self, measured: NDArray[np.complex128], played: NDArray[np.complex128],
                     transient: bool) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """One actuator: the path ``Ĥ = Σ w C S* / Σ w |S|²`` and the channel as measured."""
        if not transient:
            self._cs = _FORGET * self._cs + measured * np.conj(played)
            self._ss = _FORGET * self._ss + np.abs(played) ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            return self._cs / self._ss, measured

    def _two_paths(self, p: int, measured: NDArray[np.complex128],
                   played: NDArray[np.complex128], transient: bool
                   ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """Both actuators (class docstring): this actuator's path ``G_own`` and its own part
        of the channel, sign-corrected to the unsigned played spectrum's."""
        e = self.experiment(p)
        other_played, _ = self.partner._played[p]
        x = np.stack([self.signs[e] * played, self.partner.signs[e] * other_played], axis=1)
        if not transient:
            self._rr = _FORGET * self._rr + x[:, :, None] * np.conj(x)[:, None, :]
            self._ry = _FORGET * self._ry + measured[:, None] * np.conj(x)
            self._experiments_seen.add(e)
        # G (R + M) = r + M [G₀, 0]ᵀ, M = diag(1e-3 R_ii): a ridge of each input's energy
        mu = 1e-3 * np.real(np.diagonal(self._rr, axis1=1, axis2=2)) + 1e-30
        a = self._rr + mu[:, :, None] * np.eye(2)
        rhs = self._ry.copy()
        rhs[:, 0] += mu[:, 0] * self.initial_gain
        g = np.linalg.solve(np.swapaxes(a, 1, 2), rhs[:, :, None])[:, :, 0]
        own = self.signs[e] * (measured - g[:, 1] * x[:, 1])
        return g[:, 0], own

    def hold(self) -> None:
        """Stop correcting: every period from now on repeats the last one's drive."""
        self.held = True


def _start_near_rest(n: int, lines: NDArray[np.int64], shape: NDArray[np.complex128]
                     ) -> NDArray[np.complex128]:
    """The same multisine delayed so that its period starts where its double integral (the
    platform's heave for an acceleration) and single integral are nearest to zero, in units
    of the lowest line: a negation at a period boundary then leaves the heave servo and its
    washout almost nothing to catch up (no heave excursion, a small transient). A delay
    changes the phases only, not the crest factor."""
    w = lines / lines[0]  # angular frequencies relative to the lowest line
    position = synthesize(n, lines, -shape / w**2)
    velocity = synthesize(n, lines, -1j * shape / w)
    k0 = int(np.argmin(position**2 + velocity**2))
    return shape * np.exp(2j * np.pi * lines * k0 / n)


def drive_for(excitation: Excitation, control: Control, record_s: float, fs_hz: float,
              rng: np.random.Generator, *, drive_peak_limit: float, drive_rms_limit: float,
              signs: tuple[float, ...] = (1.0,), block_periods: int = 0,
              settle_periods: int = 1, share: int | None = None, shares: int = 2
              ) -> DriveLoop:
    """The drive loop ``excitation.signal`` asks for (``signs``: a multisine's experiments,
    ``share``: its part of the lines interleaved among ``shares`` inputs)."""
    if excitation.signal == "multisine":
        return MultisineDrive(excitation, control, record_s, fs_hz, drive_peak_limit,
                              signs=signs, block_periods=block_periods,
                              settle_periods=settle_periods, share=share, shares=shares)
    return RandomDrive(excitation, control, fs_hz, rng, drive_rms_limit)


def frf_lines_hz(d: TestDefinition, fs_hz: float) -> NDArray[np.float64]:
    """The lines the test's FRF will have: the band's lines of ``record_s`` for random
    excitation, the excited lines of the multisine otherwise."""
    n = int(round(d.acquisition.record_s * fs_hz))
    if d.excitation.signal == "multisine":
        lines, _ = multisine_lines(n, fs_hz, d.excitation.band_hz, d.excitation.lines,
                                   seed=LINE_SET_SEED)
    else:
        lines = band_lines(n, fs_hz, d.excitation.band_hz)
    return lines * fs_hz / n
