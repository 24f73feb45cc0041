"""FRF of a periodic excitation from whole periods: no window, no leakage, noise from scatter.

Each period of ``n = record_s·fs`` samples gives, on the excited lines ``k``, the DFT spectra
``X_p[k]`` and ``Y_p[k]`` (amplitude-scaled: a cosine of amplitude A gives |X| = A). Over the
``P`` periods kept (nonparametric noise model of Pintelon & Schoukens, ch. 2 and 7):

- means ``X̄``, ``Ȳ``; sample variances ``s²_X``, ``s²_Y`` and covariance ``s_YX`` (divisor P−1);
- ``Ĝ = Ȳ / X̄`` (errors-in-variables: both are noisy, neither is the reference);
- ``σ²_Ĝ = |Ĝ|²/P · (s²_Y/|Ȳ|² + s²_X/|X̄|² − 2 Re(s_YX/(Ȳ X̄*)))``, the linearised variance
  of the ratio of means;
- 95 % circle ``|G − Ĝ| ≤ r``, ``r² = σ²_Ĝ · F(2, 2P−2; 0.95)``: the estimated variance has
  2P−2 real degrees of freedom, as for a circular complex mean;
- coherence over periods ``|Σ X*Y|² / (Σ|X|² Σ|Y|²)``.

**Transients.** A period whose output differs from the next one by more than the noise lets
the response still settle: period ``p`` is kept from the first ``p`` whose distance
``d_p = ‖Y_{p+1} − Y_p‖`` (over the excited lines) and every later one is at most twice the
median of all distances or at most ``steady_tol`` of ``‖Ȳ‖``; the periods before are
discarded. The median stands for the noise floor (transients are few, noise is in every
distance), and the relative floor keeps a noise-free response from being judged by round-off.

**Distortion.** On unexcited lines of the band the output averaged over periods is nonlinear
distortion plus noise/√P; its level is given per line as ``20 log10(|Ȳ_u| / rms|Ȳ_excited|)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from analysis import strict_json
from analysis.frf_base import (
    Channel,
    CircleBounds,
    complex_from_dict,
    complex_to_dict,
    record_samples,
    scatter_radius,
)

__all__ = ["PeriodSpectra", "PeriodicAccumulator", "PeriodicFRF", "steady_start"]


def steady_start(y_periods: NDArray[np.complex128], steady_tol: float = 0.01) -> int:
    """Index of the first period kept (see the module docstring); ``y_periods`` is
    periods × lines of one output on the excited lines."""
    y = np.asarray(y_periods)
    if y.shape[0] < 3:
        return 0
    d = np.linalg.norm(np.diff(y, axis=0), axis=1)
    floor = max(2.0 * float(np.median(d)), steady_tol * float(np.linalg.norm(y.mean(axis=0))))
    above = np.flatnonzero(d > floor)
    first = 0 if above.size == 0 else int(above[-1]) + 1
    return min(first, y.shape[0] - 2)  # keep at least two periods for a variance


class PeriodSpectra:
    """Cuts aligned blocks of ``channels`` signals into whole periods of ``n`` samples (from
    sample 0) and gives each completed period's amplitude spectra on ``lines`` (a cosine of
    amplitude A gives |X| = A), channels × lines."""

    def __init__(self, n: int, channels: int, lines: NDArray[np.int64]) -> None:
        self.n, self.lines = n, lines
        self._pending = np.empty((channels, n))
        self._fill = 0

    def add(self, *blocks: ArrayLike) -> list[NDArray[np.complex128]]:
        """The spectra of the periods these blocks (one per channel) complete."""
        data = np.array([np.asarray(b, dtype=float) for b in blocks])
        if data.ndim != 2 or data.shape[0] != self._pending.shape[0]:
            raise ValueError(f"{self._pending.shape[0]} 1-D blocks of one length expected")
        if not np.all(np.isfinite(data)):
            raise ValueError("blocks must be finite")
        done, i = [], 0
        while i < data.shape[1]:
            take = min(self.n - self._fill, data.shape[1] - i)
            self._pending[:, self._fill:self._fill + take] = data[:, i:i + take]
            self._fill += take
            i += take
            if self._fill == self.n:
                done.append(np.fft.rfft(self._pending, axis=1)[:, self.lines] * (2.0 / self.n))
                self._fill = 0
        return done


@dataclass(frozen=True, eq=False)
class PeriodicFRF(CircleBounds):
    """A periodic-excitation FRF; the same reading interface as :class:`~analysis.frf.FRF`.

    ``x_mean``/``y_mean`` are the period-averaged spectra on ``freq_hz`` (the excited lines),
    ``sxx``/``syy``/``sxy`` the means over periods of ``|X|²``, ``|Y|²`` and ``X* Y``;
    ``n_averages`` periods were kept after ``periods_discarded`` transient ones.
    ``distortion_freq_hz``/``y_unexcited`` are the unexcited lines of the band and the output
    averaged there; ``y_excited_rms`` the rms of ``|Ȳ|`` over the excited lines.
    """

    freq_hz: NDArray[np.float64]
    x_mean: NDArray[np.complex128]
    y_mean: NDArray[np.complex128]
    sxx: NDArray[np.float64]
    syy: NDArray[np.float64]
    sxy: NDArray[np.complex128]
    n_averages: int
    periods_discarded: int
    fs_hz: float
    record_s: float
    distortion_freq_hz: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    y_unexcited: NDArray[np.complex128] = field(default_factory=lambda: np.zeros(0, complex))
    input: Channel = field(default_factory=lambda: Channel("x"))
    output: tuple[Channel, ...] = field(default_factory=lambda: (Channel("y"),))

    estimator = "periodic"
    n_outputs = 1
    overlap = 0.0
    window = "rectangular"

    @property
    def n_effective(self) -> float:
        return float(self.n_averages)

    @property
    def hv(self) -> NDArray[np.complex128]:
        """``Ȳ / X̄``."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.y_mean / self.x_mean

    h1 = hv
    h2 = hv

    def _variances(self) -> tuple[NDArray, NDArray, NDArray]:
        p = self.n_averages
        c = p / (p - 1) if p > 1 else np.inf
        s2x = np.clip(c * (self.sxx - np.abs(self.x_mean) ** 2), 0.0, None)
        s2y = np.clip(c * (self.syy - np.abs(self.y_mean) ** 2), 0.0, None)
        # s_YX = mean over periods of (Y−Ȳ)(X−X̄)*, from the stored X*Y
        syx = c * (self.sxy - np.conj(self.x_mean) * self.y_mean)
        return s2x, s2y, syx

    @property
    def variance(self) -> NDArray[np.float64]:
        """``σ²_Ĝ`` per line (infinite with fewer than two periods)."""
        if self.n_averages < 2:
            return np.full(self.freq_hz.shape, np.inf)
        s2x, s2y, syx = self._variances()
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = (s2y / np.abs(self.y_mean) ** 2 + s2x / np.abs(self.x_mean) ** 2
                   - 2.0 * np.real(syx / (self.y_mean * np.conj(self.x_mean))))
        return np.abs(self.hv) ** 2 * np.clip(rel, 0.0, None) / self.n_averages

    @property
    def coherence(self) -> NDArray[np.float64]:
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.where(self.sxx * self.syy > 0,
                         np.abs(self.sxy) ** 2 / (self.sxx * self.syy), 0.0)
        return np.clip(g, 0.0, 1.0)

    def ci95_radius(self) -> NDArray[np.float64]:
        return scatter_radius(self.variance, self.n_averages)

    @property
    def distortion_db(self) -> NDArray[np.float64]:
        """Output level on each unexcited line against the excited lines' rms, dB."""
        ref = float(np.sqrt(np.mean(np.abs(self.y_mean) ** 2))) if self.y_mean.size else 0.0
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(np.abs(self.y_unexcited) / ref) if ref > 0 else \
                np.full(self.y_unexcited.shape, np.nan)

    @property
    def distortion_level_db(self) -> float | None:
        """Power mean of :attr:`distortion_db` over the unexcited lines (None without any)."""
        if self.y_unexcited.size == 0:
            return None
        return float(10.0 * np.log10(np.mean(10.0 ** (self.distortion_db / 10.0))))

    def to_dict(self) -> dict[str, Any]:
        """The FRF JSON layout of :meth:`FRF.to_dict`, plus the periodic estimator's keys.

        ``gxx``/``gyy``/``gxy`` are one-sided densities ``(T/2)·mean(|X|²)`` etc. of the
        amplitude spectra, comparable with a Welch estimate's.
        """
        lo, hi = self.gain_ci95
        density = self.record_s / 2.0
        return {
            "estimator": self.estimator,
            "freq_hz": self.freq_hz.tolist(),
            "hv": complex_to_dict(self.hv), "h1": complex_to_dict(self.hv),
            "h2": complex_to_dict(self.hv),
            "coherence": self.coherence.tolist(),
            "gain_ci95": {"lo": lo.tolist(), "hi": hi.tolist()},
            "phase_ci95_deg": self.phase_ci95_deg.tolist(),
            "n_averages": self.n_averages, "n_effective": self.n_effective,
            "periods_discarded": self.periods_discarded,
            "fs_hz": self.fs_hz, "record_s": self.record_s, "overlap": 0.0,
            "window": self.window,
            "input": self.input.to_dict(), "output": self.output[0].to_dict(),
            "gxx": (density * self.sxx).tolist(), "gyy": (density * self.syy).tolist(),
            "gxy": complex_to_dict(density * self.sxy),
            "x_mean": complex_to_dict(self.x_mean), "y_mean": complex_to_dict(self.y_mean),
            "distortion_freq_hz": self.distortion_freq_hz.tolist(),
            "distortion_db": [None if not np.isfinite(v) else float(v)
                              for v in self.distortion_db],
            "y_unexcited": complex_to_dict(self.y_unexcited),
        }

    def to_json(self) -> str:
        return strict_json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> PeriodicFRF:
        """Rebuild from :meth:`to_dict`; ``ValueError`` says which key is wrong."""
        required = ("freq_hz", "x_mean", "y_mean", "gxx", "gyy", "gxy", "n_averages",
                    "fs_hz", "record_s")
        missing = [k for k in required if k not in doc]
        if missing:
            raise ValueError(f"periodic FRF JSON: missing key(s) {', '.join(missing)}")
        freq = np.asarray(doc["freq_hz"], dtype=float)
        density = float(doc["record_s"]) / 2.0
        arrays = {"x_mean": complex_from_dict(doc["x_mean"], "x_mean"),
                  "y_mean": complex_from_dict(doc["y_mean"], "y_mean"),
                  "gxx": np.asarray(doc["gxx"], dtype=float),
                  "gyy": np.asarray(doc["gyy"], dtype=float),
                  "gxy": complex_from_dict(doc["gxy"], "gxy")}
        for key, arr in arrays.items():
            if arr.shape != freq.shape:
                raise ValueError(f"periodic FRF JSON: '{key}' has {arr.size} values for "
                                 f"{freq.size} lines of 'freq_hz'")
        unexcited = doc.get("y_unexcited") or {"re": [], "im": []}
        return cls(
            freq_hz=freq, x_mean=arrays["x_mean"], y_mean=arrays["y_mean"],
            sxx=arrays["gxx"] / density, syy=arrays["gyy"] / density,
            sxy=arrays["gxy"] / density, n_averages=int(doc["n_averages"]),
            periods_discarded=int(doc.get("periods_discarded", 0)),
            fs_hz=float(doc["fs_hz"]), record_s=float(doc["record_s"]),
            distortion_freq_hz=np.asarray(doc.get("distortion_freq_hz", []), dtype=float),
            y_unexcited=complex_from_dict(unexcited, "y_unexcited"),
            input=Channel(**doc.get("input", {"name": "x"})),
            output=(Channel(**doc.get("output", {"name": "y"})),),
        )


class PeriodicAccumulator:
    """Streaming periodic estimator: feed aligned blocks; periods are cut at sample 0.

    Parameters
    ----------
    fs_hz : sample rate, Hz.
    record_s : the excitation's period, s (a whole number of samples).
    excited_lines, unexcited_lines : DFT line indices of the period (``k/record_s`` Hz).
    steady_tol : relative floor of the transient test (module docstring).
    input_response : as :class:`~analysis.frf.WelchAccumulator`'s: the input channel's
        known response, divided out of its spectrum on the excited lines.
    """

    def __init__(self, fs_hz: float, record_s: float, excited_lines: ArrayLike,
                 unexcited_lines: ArrayLike = (), *, steady_tol: float = 0.01,
                 input: Channel | None = None, output: Channel | None = None,
                 input_response: Callable[[NDArray[np.float64]], NDArray[np.complex128]]
                 | None = None) -> None:
        n = record_samples(record_s, fs_hz)
        self.fs_hz, self.record_s, self.n = float(fs_hz), float(record_s), n
        self.excited = np.asarray(excited_lines, dtype=int)
        self.unexcited = np.asarray(unexcited_lines, dtype=int)
        if self.excited.size == 0:
            raise ValueError("a periodic estimate needs at least one excited line")
        for name, ks in (("excited", self.excited), ("unexcited", self.unexcited)):
            if ks.size and (ks.min() < 1 or ks.max() >= n // 2):
                raise ValueError(f"{name} lines must be inside (0, n/2) for n = {n}")
        self.steady_tol = steady_tol
        self._input_inverse = (1.0 if input_response is None
                               else 1.0 / np.asarray(input_response(self.excited / record_s)))
        self.input = input or Channel("x")
        self.output = output or Channel("y")
        self._pending = np.empty((2, n))
        self._fill = 0
        self._x: list[NDArray[np.complex128]] = []
        self._y: list[NDArray[np.complex128]] = []
        self._yu: list[NDArray[np.complex128]] = []

    @property
    def freq_hz(self) -> NDArray[np.float64]:
        return self.excited / self.record_s

    @property
    def n_periods(self) -> int:
        """Whole periods received (kept or not)."""
        return len(self._x)

    @property
    def n_averages(self) -> int:
        """Periods the estimate keeps now."""
        return self.n_periods - self._start() if self.n_periods else 0

    def _start(self) -> int:
        return steady_start(np.array(self._y), self.steady_tol) if self._y else 0

    def add(self, x_block: ArrayLike, y_block: ArrayLike) -> int:
        """Append aligned samples; returns the number of periods completed by this block."""
        x = np.asarray(x_block, dtype=float)
        y = np.asarray(y_block, dtype=float)
        if x.shape != y.shape or x.ndim != 1:
            raise ValueError(f"input and output blocks must be 1-D of one length, got "
                             f"{x.shape} and {y.shape}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError("blocks must be finite")
        done, i = 0, 0
        while i < x.size:
            take = min(self.n - self._fill, x.size - i)
            self._pending[0, self._fill:self._fill + take] = x[i:i + take]
            self._pending[1, self._fill:self._fill + take] = y[i:i + take]
            self._fill += take
            i += take
            if self._fill == self.n:
                spec = np.fft.rfft(self._pending, axis=1) * (2.0 / self.n)
                self._x.append(spec[0, self.excited] * self._input_inverse)
                self._y.append(spec[1, self.excited])
                self._yu.append(spec[1, self.unexcited])
                self._fill = 0
                done += 1
        return done

    def result(self) -> PeriodicFRF:
        if not self._x:
            raise ValueError("no whole period received yet")
        start = self._start()
        x, y, yu = (np.array(a[start:]) for a in (self._x, self._y, self._yu))
        return PeriodicFRF(
            freq_hz=self.freq_hz, x_mean=x.mean(axis=0), y_mean=y.mean(axis=0),
            sxx=np.mean(np.abs(x) ** 2, axis=0), syy=np.mean(np.abs(y) ** 2, axis=0),
            sxy=np.mean(np.conj(x) * y, axis=0), n_averages=x.shape[0],
            periods_discarded=start, fs_hz=self.fs_hz, record_s=self.record_s,
            distortion_freq_hz=self.unexcited / self.record_s,
            y_unexcited=yu.mean(axis=0) if yu.size else np.zeros(self.unexcited.size, complex),
            input=self.input, output=(self.output,))
