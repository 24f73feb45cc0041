"""Band-limited random excitation, synthesised continuously.

Frames of random-phase multisine (lines on the frame's frequency grid, amplitudes from the
wanted PSD) are windowed with a sine window and overlap-added at 50 %: the squared windows
sum to one, so the stream is stationary with the wanted PSD and has no discontinuity. The
crest factor of each frame is limited by clipping in time and restoring the band's amplitudes
in frequency, a few times over.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["RandomSynth"]


class RandomSynth:
    """A continuous drive stream whose PSD follows :meth:`set_psd` frame by frame."""

    def __init__(self, fs_hz: float, frame_s: float, band_hz: tuple[float, float],
                 crest_factor: float, rng: np.random.Generator, crest_iterations: int = 4):
        self.fs_hz = fs_hz
        self.n = int(round(frame_s * fs_hz))
        if self.n % 2:
            raise ValueError("the frame must hold an even number of samples")
        self.hop = self.n // 2
        self.df = fs_hz / self.n
        f = np.fft.rfftfreq(self.n, 1.0 / fs_hz)
        self.lines = np.flatnonzero((f >= band_hz[0] - 1e-9) & (f <= band_hz[1] + 1e-9))
        self.freq_hz = f[self.lines]
        self.window = np.sin(np.pi * (np.arange(self.n) + 0.5) / self.n)
        self.crest = crest_factor
        self.crest_iterations = crest_iterations
        self.rng = rng
        self.psd = np.zeros(self.lines.size)
        self._tail = np.zeros(self.hop)
        self._out = np.zeros(0)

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
            out = self._tail + frame[: self.hop]
            self._tail = frame[self.hop:].copy()
            self._out = np.concatenate([self._out, out])
        head, self._out = self._out[:n], self._out[n:]
        return head
