"""Band-limited random excitation, synthesised continuously.

Frames of random-phase multisine (lines on the frame's frequency grid, amplitudes from the
wanted PSD) are joined by short crossfades (``crossfade`` of the frame, sine in, cosine out):
the squared weights sum to one, so the stream is stationary with the wanted PSD and has no
discontinuity, and because most of each frame is unwindowed the PSD stays sharp line by line
(a full sine window smears it over neighbouring lines, which a controller then misjudges
next to a sharp anti-resonance). The crossfades still spread a little energy below the band;
a high-pass at 0.6 × the band's lower edge removes it, so a heave command integrated to
position does not drift. The
crest factor of each frame is limited by clipping in time and restoring the band's amplitudes
in frequency, a few times over.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import signal

__all__ = ["RandomSynth"]


class RandomSynth:
    """A continuous drive stream whose PSD follows :meth:`set_psd` frame by frame."""

    def __init__(self, fs_hz: float, frame_s: float, band_hz: tuple[float, float],
                 crest_factor: float, rng: np.random.Generator, crest_iterations: int = 4,
                 crossfade: float = 0.125):
        self.fs_hz = fs_hz
        self.n = int(round(frame_s * fs_hz))
        if self.n % 2:
            raise ValueError("the frame must hold an even number of samples")
        fade = max(2, int(round(crossfade * self.n)))
        self.hop = self.n - fade
        self.df = fs_hz / self.n
        f = np.fft.rfftfreq(self.n, 1.0 / fs_hz)
        self.lines = np.flatnonzero((f >= band_hz[0] - 1e-9) & (f <= band_hz[1] + 1e-9))
        self.freq_hz = f[self.lines]
        # sin(π/2·s) with s = t − sin(2πt)/2π: the squared in/out weights still sum to one,
        # and the ramp starts and ends with zero slope, so the spectrum leaks little
        t = (np.arange(fade) + 0.5) / fade
        ramp = np.sin(0.5 * np.pi * (t - np.sin(2 * np.pi * t) / (2 * np.pi)))
        self.window = np.concatenate([ramp, np.ones(self.n - 2 * fade), ramp[::-1]])
        self._fade = fade
        self.crest = crest_factor
        self.crest_iterations = crest_iterations
        self.rng = rng
        self.psd = np.zeros(self.lines.size)
        self._tail = np.zeros(fade)
        self._out = np.zeros(0)
        self._hp = signal.butter(4, 0.6 * band_hz[0], btype="highpass", fs=fs_hz,
                                 output="sos")
        self._hp_zi = np.zeros((self._hp.shape[0], 2))

    def set_psd(self, psd: NDArray[np.float64]) -> None:
        """One-sided PSD (unit²/Hz) per line of :attr:`freq_hz` for the frames to come."""
        psd = np.asarray(psd, dtype=float)
        if psd.shape != self.lines.shape or np.any(psd < 0) or not np.all(np.isfinite(psd)):
            raise ValueError("drive PSD must be finite, non-negative, one value per line")
        self.psd = psd

    def _frame(self) -> NDArray[np.float64]:
        amp = np.sqrt(2.0 * self.df * self.psd) * (self.n / 2.0)
        spec = np.zeros(self.n // 2 + 1, dtype=complex)
        spec[self.lines] = amp * np.exp(2j * np.pi * self.rng.random(self.lines.size))
        x = np.fft.irfft(spec, self.n)
        rms = np.sqrt(np.mean(x**2))
        for _ in range(self.crest_iterations if rms > 0 else 0):
            peak = self.crest * rms
            if np.max(np.abs(x)) <= peak:
                break
            clipped = np.fft.rfft(np.clip(x, -peak, peak))
            phase = np.exp(1j * np.angle(clipped[self.lines]))
            spec = np.zeros_like(spec)
            spec[self.lines] = amp * phase
            x = np.fft.irfft(spec, self.n)
        return x * self.window

    def take(self, n: int) -> NDArray[np.float64]:
        """The next ``n`` samples of the stream."""
        while self._out.size < n:
            frame = self._frame()
            fade = self._fade
            out = frame[: self.hop].copy()
            out[:fade] += self._tail
            self._tail = frame[self.hop:].copy()
            out, self._hp_zi = signal.sosfilt(self._hp, out, zi=self._hp_zi)
            self._out = np.concatenate([self._out, out])
        head, self._out = self._out[:n], self._out[n:]
        return head
