"""Welch spectra and frequency-response-function estimators (H1, H2, Hv).

Conventions (science.md §4): ``x`` is the measured input, ``y`` the measured output(s); spectra
are one-sided densities ``G_xy = (2/T) E[X* Y]``, exactly what ``scipy.signal.csd(x, y)``
returns with ``detrend="constant"`` and ``scaling="density"``; segments of ``record_s`` seconds
have their mean removed, are windowed (periodic Hann by default) and are averaged with equal
weights.

``Hv`` is the geometric mean of ``H1`` and ``H2`` with the phase of ``H1``, computed as
``H1/|γ|``; it is *not* ``sqrt(H1*H2)``, whose principal root flips sign wherever the phase
crosses ±90°.

Two ways to get the same numbers: :func:`estimate` on finished arrays, or a
:class:`WelchAccumulator` fed blocks of any length while a test runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from analysis import strict_json
from analysis.band import DEFAULT_BAND_HZ
from analysis.frf_base import (
    Channel,
    CircleBounds,
    complex_from_dict,
    complex_to_dict,
    frf_document,
    record_samples,
)

__all__ = ["backward_difference_response", "FRF", "WelchAccumulator", "effective_averages", "estimate", "goodman_radius"]


def effective_averages(n_segments: int, window: NDArray[np.floating], step: int) -> float:
    """Number of independent averages equivalent to ``n_segments`` overlapped segments.

    Welch's variance formula for averaged periodograms of white noise::

        n_eff = K / (1 + 2 Σ_{j=1}^{K-1} (1 - j/K) ρ(j·step)²),
        ρ(s) = Σ w[n] w[n+s] / Σ w[n]²

    Without overlap ``n_eff = K``; for Hann at 50 % overlap ``n_eff ≈ 0.947 K``.
    """
    n = window.size
    k = int(n_segments)
    if k <= 0:
        return 0.0
    energy = float(np.dot(window, window))
    lags = step * np.arange(1, k)
    lags = lags[lags < n]
    if lags.size == 0:
        return float(k)
    rho = np.array([np.dot(window[: n - s], window[s:]) for s in lags]) / energy
    j = np.arange(1, lags.size + 1)
    return k / (1.0 + 2.0 * float(np.sum((1.0 - j / k) * rho**2)))


def goodman_radius(
    gain: NDArray[np.floating],
    coherence: NDArray[np.floating],
    n_eff: float,
    confidence: float = 0.95,
) -> NDArray[np.floating]:
    """Radius ``r`` of the Goodman confidence circle ``|H − Ĥ| ≤ r`` around an FRF estimate.

    ``r² = 2/(n−2) · F(2, n−2; confidence) · (1−γ²)/γ² · |Ĥ|²`` with ``n = 2·n_eff``
    (science.md §4). Infinite where fewer than two averages are available or ``γ² = 0``.
    """
    gain = np.asarray(gain, dtype=float)
    coherence = np.asarray(coherence, dtype=float)
    n = 2.0 * n_eff
    if n <= 2.0:
        return np.full_like(gain, np.inf)
    f_crit = special.fdtri(2.0, n - 2.0, confidence)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(coherence > 0, (1.0 - coherence) / coherence, np.inf)
    ratio = np.clip(ratio, 0.0, None)
    with np.errstate(invalid="ignore"):
        return np.sqrt(2.0 / (n - 2.0) * f_crit * ratio) * gain


def backward_difference_response(freq_hz: ArrayLike, fs_hz: float) -> NDArray[np.complex128]:
    """The backward difference ``(x[k] − x[k−1])·fs`` of a sampled signal relative to its
    true derivative ``jω·x``, at each frequency: ``(1 − e^{−jωT})·fs / (jω)``, ``T = 1/fs``
    (1 at DC). Its magnitude is ``sinc``-like (−0.006 dB at 7.5 Hz and 512 Hz), its phase
    the half-sample delay ``−ωT/2``. An input measured as such a difference (an angular
    acceleration from a rate gyro's samples), divided by it, is the derivative itself."""
    w = 2 * np.pi * np.asarray(freq_hz, dtype=float)
    safe = np.where(w == 0, 1.0, w)
    out = (1 - np.exp(-1j * safe / fs_hz)) * fs_hz / (1j * safe)
    return np.where(w == 0, 1.0 + 0j, out)


@dataclass(frozen=True, eq=False)
class FRF(CircleBounds):
    """FRF estimate between one input and one or several outputs, on the lines of a band.

    Arrays over frequency have the frequency on the last axis; with several outputs, ``gyy``
    and ``gxy`` (and everything derived from them) have a leading output axis. Everything but
    the averaged spectra is derived, so the object cannot disagree with itself.

    Attributes
    ----------
    freq_hz : lines of the estimate, Hz.
    gxx : input auto-spectrum, unit² / Hz.
    gyy : output auto-spectra, unit² / Hz.
    gxy : cross-spectra ``(2/T) E[X* Y]``.
    n_averages : number of segments averaged.
    n_effective : equivalent number of independent averages (overlap accounted for).
    """

    freq_hz: NDArray[np.float64]
    gxx: NDArray[np.float64]
    gyy: NDArray[np.float64]
    gxy: NDArray[np.complex128]
    n_averages: int
    n_effective: float
    fs_hz: float
    record_s: float
    overlap: float
    window: str
    input: Channel = field(default_factory=lambda: Channel("x"))
    output: tuple[Channel, ...] = field(default_factory=lambda: (Channel("y"),))

    estimator = "welch"

    @property
    def n_outputs(self) -> int:
        return 1 if self.gyy.ndim == 1 else self.gyy.shape[0]

    @property
    def h1(self) -> NDArray[np.complex128]:
        """``G_xy / G_xx``: unbiased under output noise, low under input noise."""
        return self.gxy / self.gxx

    @property
    def h2(self) -> NDArray[np.complex128]:
        """``G_yy / G_yx``: unbiased under input noise, high under output noise."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.gyy / np.conj(self.gxy)

    @property
    def coherence(self) -> NDArray[np.float64]:
        """Ordinary coherence ``γ² = |G_xy|² / (G_xx G_yy)``, 0 where the output is silent."""
        denom = self.gxx * self.gyy
        with np.errstate(divide="ignore", invalid="ignore"):
            gamma2 = np.where(denom > 0, np.abs(self.gxy) ** 2 / denom, 0.0)
        return np.clip(gamma2, 0.0, 1.0)

    @property
    def hv(self) -> NDArray[np.complex128]:
        """Geometric mean of H1 and H2 with the phase of H1: ``(G_xy/|G_xy|)·sqrt(G_yy/G_xx)``."""
        mag = np.abs(self.gxy)
        with np.errstate(divide="ignore", invalid="ignore"):
            unit_phase = np.where(mag > 0, self.gxy / mag, 0.0)
        return unit_phase * np.sqrt(self.gyy / self.gxx)

    def ci95_radius(self) -> NDArray[np.float64]:
        """Radius of the 95 % Goodman confidence circle around ``hv``."""
        return goodman_radius(np.abs(self.hv), self.coherence, self.n_effective, 0.95)

    def split(self) -> list[FRF]:
        """One single-output FRF per output, in order."""
        if self.gyy.ndim == 1:
            return [self]
        return [
            FRF(
                freq_hz=self.freq_hz,
                gxx=self.gxx,
                gyy=self.gyy[i],
                gxy=self.gxy[i],
                n_averages=self.n_averages,
                n_effective=self.n_effective,
                fs_hz=self.fs_hz,
                record_s=self.record_s,
                overlap=self.overlap,
                window=self.window,
                input=self.input,
                output=(self.output[i],),
            )
            for i in range(self.gyy.shape[0])
        ]

    def to_dict(self) -> dict[str, Any]:
        """The JSON layout of a single-output FRF (see :meth:`to_json`)."""
        if self.gyy.ndim != 1:
            raise ValueError(
                f"FRF has {self.n_outputs} outputs; serialise each of frf.split() on its own"
            )
        lo, hi = self.gain_ci95
        return {
            "estimator": "welch",
            "freq_hz": self.freq_hz.tolist(),
            "hv": complex_to_dict(self.hv),
            "h1": complex_to_dict(self.h1),
            "h2": complex_to_dict(self.h2),
            "coherence": self.coherence.tolist(),
            "gain_ci95": {"lo": lo.tolist(), "hi": hi.tolist()},
            "phase_ci95_deg": self.phase_ci95_deg.tolist(),
            "n_averages": self.n_averages,
            "n_effective": self.n_effective,
            "fs_hz": self.fs_hz,
            "record_s": self.record_s,
            "overlap": self.overlap,
            "window": self.window,
            "input": self.input.to_dict(),
            "output": self.output[0].to_dict(),
            "gxx": self.gxx.tolist(),
            "gyy": self.gyy.tolist(),
            "gxy": complex_to_dict(self.gxy),
            "periods_discarded": 0,
            "distortion_db": None,
        }

    def to_json(self) -> str:
        """Serialise a single-output FRF to a JSON document.

        Keys: ``freq_hz``, ``hv``/``h1``/``h2`` (``{"re", "im"}``), ``coherence``,
        ``gain_ci95`` (``{"lo", "hi"}`` on ``|hv|``), ``phase_ci95_deg`` (± half-width),
        ``n_averages``, ``n_effective``, ``fs_hz``, ``record_s``, ``overlap``, ``window``,
        ``input``/``output`` (``{"name", "unit"}``), and the averaged spectra ``gxx``, ``gyy``,
        ``gxy`` from which :meth:`from_json` rebuilds the estimate exactly. Several outputs:
        one document per element of :meth:`split`. Strict JSON: a bound that is not finite
        (``gain_ci95.hi`` with too few averages) is ``null``.
        """
        return strict_json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> FRF:
        """Rebuild an FRF written by :meth:`to_json`; ``ValueError`` says which key is wrong.
        :func:`analysis.frf_io.load_frf` reads every kind of estimate."""
        return cls.from_dict(frf_document(text))

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> FRF:
        """Rebuild an FRF from the layout of :meth:`to_dict`."""
        if not isinstance(doc, dict):
            raise ValueError("FRF JSON: top level must be an object")
        if doc.get("estimator", "welch") != "welch":
            raise ValueError(f"FRF JSON: estimator {doc['estimator']!r} is not 'welch'")
        required = ("freq_hz", "gxx", "gyy", "gxy", "n_averages", "fs_hz", "record_s")
        missing = [k for k in required if k not in doc]
        if missing:
            raise ValueError(f"FRF JSON: missing key(s) {', '.join(missing)}")
        freq = np.asarray(doc["freq_hz"], dtype=float)
        gxx = np.asarray(doc["gxx"], dtype=float)
        gyy = np.asarray(doc["gyy"], dtype=float)
        gxy = complex_from_dict(doc["gxy"], "gxy")
        for key, arr in (("gxx", gxx), ("gyy", gyy), ("gxy", gxy)):
            if arr.shape != freq.shape:
                raise ValueError(
                    f"FRF JSON: '{key}' has {arr.size} values for {freq.size} lines of 'freq_hz'"
                )
        n_avg = int(doc["n_averages"])
        return cls(
            freq_hz=freq,
            gxx=gxx,
            gyy=gyy,
            gxy=gxy,
            n_averages=n_avg,
            n_effective=float(doc.get("n_effective", n_avg)),
            fs_hz=float(doc["fs_hz"]),
            record_s=float(doc["record_s"]),
            overlap=float(doc.get("overlap", 0.0)),
            window=str(doc.get("window", "hann")),
            input=Channel(**doc.get("input", {"name": "x"})),
            output=(Channel(**doc.get("output", {"name": "y"})),),
        )


def _as_channels(output: Channel | Sequence[Channel] | None, n_outputs: int) -> tuple[Channel, ...]:
    if output is None:
        if n_outputs == 1:
            return (Channel("y"),)
        return tuple(Channel(f"y{i}") for i in range(n_outputs))
    chans = (output,) if isinstance(output, Channel) else tuple(output)
    if len(chans) != n_outputs:
        raise ValueError(f"{len(chans)} output channel descriptions for {n_outputs} outputs")
    return chans


def periodic_window(name: str, n: int) -> NDArray[np.float64]:
    """The periodic (DFT-even) form of window ``name``, ``n`` samples (``n ≥ 2``).

    Hann is computed here, sample for sample as ``scipy.signal.get_window("hann", n)`` does
    (``0.5 + 0.5·cos`` on ``n + 1`` points from −π to π, the last dropped), so that the
    common case does not import ``scipy.signal`` (about 1 s); any other name goes to it.
    """
    if name == "hann":
        return (0.5 + 0.5 * np.cos(np.linspace(-np.pi, np.pi, n + 1)))[:-1]
    from scipy.signal import get_window  # ≈ 1 s to import: paid only where used
    try:
        return get_window(name, n, fftbins=True).astype(float)
    except ValueError as exc:
        raise ValueError(f"window {name!r}: {exc}") from exc


class WelchAccumulator:
    """Streaming Welch estimator: feed aligned input/output blocks of any length.

    It cuts segments of ``record_s`` seconds (``overlap`` is the overlapped fraction of a
    segment), keeps the running sums of ``G_xx``, ``G_yy`` and ``G_xy`` on the band's lines
    only, and gives the same numbers as :func:`estimate` on the concatenated data.

    Parameters
    ----------
    fs_hz : sample rate, Hz.
    record_s : segment length, s; ``record_s·fs_hz`` must be a whole number of samples.
    overlap : fraction of a segment shared with the next one, in [0, 1).
    window : any window name ``scipy.signal.get_window`` accepts (periodic form).
    band_hz : lowest and highest line kept, Hz, both inside (0, fs/2); ends included.
    n_outputs : number of outputs (rows of ``y``); 1 means ``y`` blocks are 1-D.
    input_response : the input channel's known response to the quantity the FRF is of, at
        given frequencies (Hz), divided out of its spectrum (e.g.
        :func:`backward_difference_response`); None: the channel is that quantity.
    """

    def __init__(
        self,
        fs_hz: float,
        record_s: float = 10.0,
        overlap: float = 0.0,
        window: str = "hann",
        *,
        band_hz: tuple[float, float] = DEFAULT_BAND_HZ,
        n_outputs: int = 1,
        input: Channel | None = None,
        output: Channel | Sequence[Channel] | None = None,
        input_response: Callable[[NDArray[np.float64]], NDArray[np.complex128]] | None = None,
    ) -> None:
        if not np.isfinite(fs_hz) or fs_hz <= 0:
            raise ValueError(f"fs_hz must be a positive number, got {fs_hz!r}")
        if not np.isfinite(record_s) or record_s <= 0:
            raise ValueError(f"record_s must be a positive number, got {record_s!r}")
        nperseg = record_samples(record_s, fs_hz)
        if not 0.0 <= overlap < 1.0:
            raise ValueError(f"overlap must be in [0, 1), got {overlap!r}")
        lo, hi = (float(b) for b in band_hz)
        if not (0.0 < lo <= hi < fs_hz / 2.0):
            raise ValueError(
                f"band_hz={band_hz} must satisfy 0 < low <= high < fs/2 = {fs_hz / 2.0} Hz"
            )
        if n_outputs < 1:
            raise ValueError(f"n_outputs must be >= 1, got {n_outputs}")
        win = periodic_window(window, nperseg)

        self.fs_hz = float(fs_hz)
        self.record_s = float(record_s)
        self.overlap = float(overlap)
        self.window_name = str(window)
        self.n_outputs = int(n_outputs)
        self.nperseg = nperseg
        self.step = nperseg - int(round(overlap * nperseg))
        if self.step < 1:
            raise ValueError(f"overlap={overlap} leaves no step between segments")
        self._window = win
        df = self.fs_hz / nperseg
        tol = 1e-9 * df
        all_freq = np.arange(nperseg // 2 + 1) * df
        self._bins = np.flatnonzero((all_freq >= lo - tol) & (all_freq <= hi + tol))
        if self._bins.size == 0:
            raise ValueError(f"band_hz={band_hz} holds no line of the {df:g} Hz grid")
        self.freq_hz = all_freq[self._bins]
        self._input_inverse = (None if input_response is None
                               else 1.0 / np.asarray(input_response(self.freq_hz)))
        self._window_dft = np.fft.rfft(win)[self._bins]
        # one-sided density scaling of scipy.signal.csd; band lines are never DC or Nyquist
        self._scale = 2.0 / (self.fs_hz * float(np.dot(win, win)))
        self.input = input or Channel("x")
        self.output = _as_channels(output, self.n_outputs)

        n_ch = 1 + self.n_outputs
        self._pending = np.empty((n_ch, nperseg))
        self._fill = 0
        self._sum_xx = np.zeros(self._bins.size)
        self._sum_yy = np.zeros((self.n_outputs, self._bins.size))
        self._sum_xy = np.zeros((self.n_outputs, self._bins.size), dtype=complex)
        self._energy_x = 0.0  # Σ (w·x)² over the segments, the scale for "zero power"
        self._n_segments = 0
        self._n_samples = 0

    @property
    def n_averages(self) -> int:
        """Segments averaged so far."""
        return self._n_segments

    @property
    def n_samples(self) -> int:
        """Samples received so far."""
        return self._n_samples

    def samples_to_next_average(self) -> int:
        """Samples still needed to complete the next segment."""
        return self.nperseg - self._fill

    def _stack(self, x_block: ArrayLike, y_block: ArrayLike) -> NDArray[np.float64]:
        x = np.asarray(x_block, dtype=float)
        y = np.asarray(y_block, dtype=float)
        if x.ndim != 1:
            raise ValueError(f"input block must be 1-D, got shape {x.shape}")
        y2 = y[np.newaxis, :] if y.ndim == 1 else y
        if y2.ndim != 2 or y2.shape[0] != self.n_outputs:
            raise ValueError(
                f"output block must have shape ({self.n_outputs}, n) or (n,) for one output, "
                f"got {y.shape}"
            )
        if y2.shape[1] != x.size:
            raise ValueError(
                f"input and output lengths differ: {x.size} input vs {y2.shape[1]} output samples"
            )
        data = np.concatenate([x[np.newaxis, :], y2], axis=0)
        if not np.all(np.isfinite(data)):
            row, col = np.argwhere(~np.isfinite(data))[0]
            where = "input" if row == 0 else f"output {row - 1}"
            raise ValueError(
                f"non-finite sample ({data[row, col]}) in {where} at sample "
                f"{self._n_samples + col}"
            )
        return data

    def add(self, x_block: ArrayLike, y_block: ArrayLike) -> int:
        """Append aligned samples; return the number of segments completed by this block."""
        data = self._stack(x_block, y_block)
        m = data.shape[1]
        self._n_samples += m
        if self._fill + m < self.nperseg:
            self._pending[:, self._fill : self._fill + m] = data
            self._fill += m
            return 0
        if self._fill:
            stream = np.concatenate([self._pending[:, : self._fill], data], axis=1)
        else:
            stream = data
        n_seg = 1 + (stream.shape[1] - self.nperseg) // self.step
        self._accumulate(stream, n_seg)
        rest = stream[:, n_seg * self.step :]
        self._fill = rest.shape[1]
        self._pending[:, : self._fill] = rest
        return n_seg

    def _segment_spectra(self, stream: NDArray[np.float64], n_seg: int
                         ) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
        """The band's spectra of each channel's ``n_seg`` segments (channels × segments ×
        lines), each segment's mean removed, and the windowed segments."""
        # segments: (channels, n_seg, nperseg), a strided view of the stream
        segs = np.lib.stride_tricks.sliding_window_view(stream, self.nperseg, axis=1)
        segs = segs[:, : (n_seg - 1) * self.step + 1 : self.step]
        # removing each segment's mean before windowing is the same as subtracting
        # mean·DFT(window) afterwards, on the band's lines only
        windowed = segs * self._window
        spec = np.fft.rfft(windowed, axis=-1)[..., self._bins]
        spec -= segs.mean(axis=-1, keepdims=True) * self._window_dft
        return spec, windowed

    def _accumulate(self, stream: NDArray[np.float64], n_seg: int) -> None:
        spec, windowed = self._segment_spectra(stream, n_seg)
        x_spec, y_spec = spec[0], spec[1:]
        if self._input_inverse is not None:
            x_spec = x_spec * self._input_inverse
        self._energy_x += float(np.sum(windowed[0] ** 2))
        self._sum_xx += np.sum(x_spec.real**2 + x_spec.imag**2, axis=0)
        self._sum_yy += np.sum(y_spec.real**2 + y_spec.imag**2, axis=1)
        self._sum_xy += np.sum(np.conj(x_spec)[np.newaxis] * y_spec, axis=1)
        self._n_segments += n_seg

    def result(self) -> FRF:
        """The FRF of every complete segment so far (partial data is left out)."""
        if self._n_segments == 0:
            raise ValueError(
                f"not enough data for one segment: {self._n_samples} samples received, "
                f"{self.nperseg} needed ({self.record_s} s at {self.fs_hz} Hz)"
            )
        k = self._n_segments
        gxx = self._sum_xx * (self._scale / k)
        # Parseval: band power this far below the windowed energy is round-off, not signal
        if np.max(self._sum_xx) <= 1e-20 * self.nperseg * self._energy_x:
            raise ValueError("the input has zero power in the band: no FRF can be estimated")
        gyy = self._sum_yy * (self._scale / k)
        gxy = self._sum_xy * (self._scale / k)
        if self.n_outputs == 1:
            gyy, gxy = gyy[0], gxy[0]
        return FRF(
            freq_hz=self.freq_hz.copy(),
            gxx=gxx,
            gyy=gyy,
            gxy=gxy,
            n_averages=k,
            n_effective=effective_averages(k, self._window, self.step),
            fs_hz=self.fs_hz,
            record_s=self.record_s,
            overlap=self.overlap,
            window=self.window_name,
            input=self.input,
            output=self.output,
        )


def estimate(
    x: ArrayLike,
    y: ArrayLike,
    fs_hz: float,
    *,
    record_s: float = 10.0,
    overlap: float = 0.0,
    window: str = "hann",
    band_hz: tuple[float, float] = DEFAULT_BAND_HZ,
    input: Channel | None = None,
    output: Channel | Sequence[Channel] | None = None,
) -> FRF:
    """Welch estimate of the FRF from input ``x`` to output(s) ``y``.

    Parameters
    ----------
    x : input samples, 1-D.
    y : output samples, 1-D (one output) or 2-D (outputs × samples), as long as ``x``.
    fs_hz : sample rate, Hz.
    record_s : segment length, s (10 s gives 0.1 Hz lines).
    overlap : fraction of a segment shared with the next, in [0, 1).
    window : window name for ``scipy.signal.get_window`` (periodic), Hann by default.
    band_hz : lowest and highest line returned, Hz, both ends included.
    input, output : names and units recorded with the result.

    Returns
    -------
    FRF with ``h1``, ``h2``, ``hv``, ``coherence`` and 95 % bounds on the band's lines.

    Raises
    ------
    ValueError : mismatched lengths, less than one segment of data, a band outside
        (0, fs/2), non-finite samples, or an input with zero power in the band.
    """
    y_arr = np.asarray(y)
    n_outputs = 1 if y_arr.ndim == 1 else int(y_arr.shape[0])
    acc = WelchAccumulator(
        fs_hz,
        record_s,
        overlap,
        window,
        band_hz=band_hz,
        n_outputs=n_outputs,
        input=input,
        output=output,
    )
    acc.add(x, y_arr)
    return acc.result()
