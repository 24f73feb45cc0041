"""Several inputs, one output, random excitation: the multi-input FRF from averaged spectra.

With ``q`` measured inputs ``x`` (the platform's axes moving at once, each with its own random
drive) and one output ``y``, per line ``Y = Σ H_i·X_i + N``. From the averaged one-sided
spectral matrices — ``G_xx[i, j] = E[X_i* X_j]`` (q × q, Hermitian), ``G_xy[i] = E[X_i* Y]``,
``G_yy = E[|Y|²]`` — the least-squares FRFs are ``H = G_xx⁻¹·G_xy`` (in row form
``H = G_yx·G_xx⁻¹``; Bendat & Piersol, *Random Data*, ch. 7). What each input explains alone,
the others' parts removed, is its **partial coherence** with the output: for the matrix of
every channel ``S = [[G_xx, G_xy], [G_yx, G_yy]]`` and ``C = S⁻¹``,
``γ²_iy·rest = |C_iy|² / (C_ii·C_yy)``; what all explain together is the **multiple coherence**
``γ²_y:x = G_yx·G_xx⁻¹·G_xy / G_yy``. Input ``i``'s spectrum left once the other inputs are
removed is ``1/(G_xx⁻¹)_ii``, so the 95 % circle of ``H_i`` over ``n`` averages is

    r_i² = 2/(2n − 2q) · F(2, 2n − 2q; 0.95) · (1 − γ²_y:x) · G_yy · (G_xx⁻¹)_ii,

Goodman's circle (:func:`~analysis.frf.goodman_radius`) for ``q = 1``. Inputs that move
together cannot be told apart: the larger their ordinary coherence
``γ²_ij = |G_ij|² / (G_ii·G_jj)``, the smaller that remaining spectrum, the larger the circle;
:func:`correlated_inputs` names the pair past a bound, for a run to refuse.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from analysis import strict_json
from analysis.band import DEFAULT_BAND_HZ
from analysis.frf import WelchAccumulator, effective_averages
from analysis.frf_base import Channel, CircleBounds, complex_from_dict, complex_to_dict

__all__ = ["MAX_INPUT_COHERENCE", "MisoEstimate", "MisoFRF", "MisoWelchAccumulator",
           "correlated_inputs", "input_coherence", "miso_estimate"]

#: inputs whose ordinary coherence passes this on the median line are too correlated to
#: separate (their remaining spectra are under 1 − 0.9 of their own)
MAX_INPUT_COHERENCE = 0.9


@dataclass(frozen=True)
class MisoEstimate:
    """Per line (rows) and input (columns): the FRFs, their 95 % radii and partial
    coherences; per line the multiple coherence."""

    h: NDArray[np.complex128]  # lines × q
    radius95: NDArray[np.float64]  # lines × q
    partial_coherence: NDArray[np.float64]  # lines × q
    multiple_coherence: NDArray[np.float64]  # lines


def miso_estimate(gxx: NDArray[np.complex128], gxy: NDArray[np.complex128],
                  gyy: NDArray[np.float64], n_averages: float, confidence: float = 0.95
                  ) -> MisoEstimate:
    """The multi-input FRFs (module docstring) from averaged spectra ``gxx`` (lines × q × q),
    ``gxy`` (lines × q) and ``gyy`` (lines) over ``n_averages`` (effective) segments;
    ``ValueError`` when there are no more averages than inputs (the matrix cannot be
    inverted)."""
    gxx = np.asarray(gxx, dtype=complex)
    gxy = np.asarray(gxy, dtype=complex)
    gyy = np.asarray(gyy, dtype=float)
    q = gxx.shape[-1]
    if gxx.shape[-2:] != (q, q) or gxy.shape != gxx.shape[:-1] or gyy.shape != gxx.shape[:-2]:
        raise ValueError(f"spectra of shapes {gxx.shape}, {gxy.shape}, {gyy.shape}: want "
                         "lines × q × q, lines × q and lines")
    if n_averages <= q:
        raise ValueError(f"{q} inputs need more than {q} averages, got {n_averages}")
    inv = np.linalg.inv(gxx)
    h = np.einsum("lij,lj->li", inv, gxy)
    explained = np.real(np.einsum("li,li->l", gxy.conj(), h))  # G_yx·G_xx⁻¹·G_xy
    with np.errstate(divide="ignore", invalid="ignore"):
        multiple = np.clip(np.where(gyy > 0, explained / gyy, 0.0), 0.0, 1.0)
    # the matrix of every channel, output last, and its inverse
    full = np.zeros((gxx.shape[0], q + 1, q + 1), dtype=complex)
    full[:, :q, :q], full[:, :q, q], full[:, q, :q] = gxx, gxy, gxy.conj()
    full[:, q, q] = gyy
    c = np.linalg.inv(full)
    diag = np.real(np.einsum("lii->li", c))
    with np.errstate(divide="ignore", invalid="ignore"):
        partial = np.abs(c[:, :q, q]) ** 2 / (diag[:, :q] * diag[:, q:])
    dof = 2.0 * n_averages - 2.0 * q
    f_crit = special.fdtri(2.0, dof, confidence)
    noise = np.clip(1.0 - multiple, 0.0, None) * gyy  # the output no input explains
    radius = np.sqrt(2.0 / dof * f_crit * noise[:, None]
                     * np.real(np.einsum("lii->li", inv)))
    return MisoEstimate(h, radius, np.clip(np.nan_to_num(partial), 0.0, 1.0), multiple)


def input_coherence(gxx: NDArray[np.complex128]) -> NDArray[np.float64]:
    """Ordinary coherence between every pair of inputs, per line (lines × q × q; 1 on the
    diagonal)."""
    gxx = np.asarray(gxx, dtype=complex)
    power = np.real(np.einsum("lii->li", gxx))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.abs(gxx) ** 2 / (power[:, :, None] * power[:, None, :])


def correlated_inputs(gxx: NDArray[np.complex128], names: Sequence[str],
                      max_coherence: float = MAX_INPUT_COHERENCE) -> str | None:
    """Why the inputs cannot be separated — the most coherent pair and its median coherence
    over the lines, where that passes ``max_coherence`` — or None."""
    coh = np.median(input_coherence(gxx), axis=0)
    np.fill_diagonal(coh, 0.0)
    i, j = np.unravel_index(int(np.argmax(coh)), coh.shape)
    if coh[i, j] <= max_coherence:
        return None
    return (f"inputs {names[i]} and {names[j]} move together (median coherence "
            f"{coh[i, j]:.3f} > {max_coherence:g}): their FRFs cannot be separated")


@dataclass(frozen=True, eq=False)
class MisoFRF(CircleBounds):
    """One input's FRF of a multi-input random estimate, with the reading interface of
    :class:`~analysis.frf.FRF`; ``coherence`` is the input's partial coherence with the
    output (the other inputs removed), ``multiple_coherence`` what all inputs explain."""

    freq_hz: NDArray[np.float64]
    h: NDArray[np.complex128]
    radius: NDArray[np.float64]
    coherence: NDArray[np.float64]
    multiple_coherence: NDArray[np.float64]
    n_averages: int
    n_effective: float
    fs_hz: float
    record_s: float
    overlap: float = 0.0
    window: str = "hann"
    input: Channel = field(default_factory=lambda: Channel("x"))
    output: tuple[Channel, ...] = field(default_factory=lambda: (Channel("y"),))

    estimator = "mimo-welch"
    n_outputs = 1
    periods_discarded = 0

    @property
    def hv(self) -> NDArray[np.complex128]:
        return self.h

    h1 = hv
    h2 = hv

    def ci95_radius(self) -> NDArray[np.float64]:
        return self.radius

    def to_dict(self) -> dict[str, Any]:
        """The FRF JSON layout, plus ``radius95`` and ``multiple_coherence`` (from which, with
        ``hv`` and ``coherence``, it is rebuilt)."""
        lo, hi = self.gain_ci95
        return {
            "estimator": self.estimator, "freq_hz": self.freq_hz.tolist(),
            "hv": complex_to_dict(self.h), "h1": complex_to_dict(self.h),
            "h2": complex_to_dict(self.h), "coherence": self.coherence.tolist(),
            "multiple_coherence": self.multiple_coherence.tolist(),
            "radius95": self.radius.tolist(),
            "gain_ci95": {"lo": lo.tolist(), "hi": hi.tolist()},
            "phase_ci95_deg": self.phase_ci95_deg.tolist(),
            "n_averages": self.n_averages, "n_effective": self.n_effective,
            "periods_discarded": 0, "fs_hz": self.fs_hz, "record_s": self.record_s,
            "overlap": self.overlap, "window": self.window,
            "input": self.input.to_dict(), "output": self.output[0].to_dict(),
            "distortion_db": None,
        }

    def to_json(self) -> str:
        return strict_json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> MisoFRF:
        keys = ("freq_hz", "hv", "radius95", "coherence", "multiple_coherence", "n_averages",
                "fs_hz", "record_s")
        missing = [k for k in keys if k not in doc]
        if missing:
            raise ValueError(f"multi-input FRF JSON: missing key(s) {', '.join(missing)}")
        freq = np.asarray(doc["freq_hz"], dtype=float)
        h = complex_from_dict(doc["hv"], "hv")
        rows = {k: np.asarray(doc[k], dtype=float)
                for k in ("radius95", "coherence", "multiple_coherence")}
        if h.shape != freq.shape or any(v.shape != freq.shape for v in rows.values()):
            raise ValueError(f"multi-input FRF JSON: 'hv', 'radius95', 'coherence' and "
                             f"'multiple_coherence' must have {freq.size} values, one per "
                             "line of 'freq_hz'")
        return cls(freq_hz=freq, h=h, radius=rows["radius95"], coherence=rows["coherence"],
                   multiple_coherence=rows["multiple_coherence"],
                   n_averages=int(doc["n_averages"]),
                   n_effective=float(doc.get("n_effective", doc["n_averages"])),
                   fs_hz=float(doc["fs_hz"]), record_s=float(doc["record_s"]),
                   overlap=float(doc.get("overlap", 0.0)), window=str(doc.get("window", "hann")),
                   input=Channel(**doc.get("input", {"name": "x"})),
                   output=(Channel(**doc.get("output", {"name": "y"})),))


class MisoWelchAccumulator(WelchAccumulator):
    """Streaming multi-input Welch estimator: the segments, window and band of
    :class:`~analysis.frf.WelchAccumulator`, the spectral matrices of ``inputs`` and one
    ``output`` summed per line; :meth:`result` gives one :class:`MisoFRF` per input.
    ``input_responses``: per input its channel's known response, or None (as the single
    input's ``input_response``)."""

    def __init__(self, fs_hz: float, record_s: float = 10.0, overlap: float = 0.0,
                 window: str = "hann", *, band_hz: tuple[float, float] = DEFAULT_BAND_HZ,
                 inputs: Sequence[Channel], output: Channel = Channel("y"),
                 input_responses: Sequence[Callable[[NDArray[np.float64]],
                                                    NDArray[np.complex128]] | None] = ()
                 ) -> None:
        q = len(inputs)
        if q < 2:
            raise ValueError("a multi-input estimate needs two inputs or more")
        # the parent's buffer holds 1 + n_outputs channels: the q inputs, then the output
        super().__init__(fs_hz, record_s, overlap, window, band_hz=band_hz, n_outputs=q,
                         input=inputs[0])
        self.inputs, self.output = tuple(inputs), (output,)
        responses = list(input_responses) + [None] * (q - len(input_responses))
        self._inverses = np.array([np.ones(self.freq_hz.size) if r is None
                                   else 1.0 / np.asarray(r(self.freq_hz)) for r in responses])
        lines = self.freq_hz.size
        self._sum_gxx = np.zeros((lines, q, q), dtype=complex)
        self._sum_gxy = np.zeros((lines, q), dtype=complex)
        self._sum_gyy_one = np.zeros(lines)

    def add(self, *signals: ArrayLike) -> int:
        """Append aligned samples of every input, then the output; returns segments
        completed."""
        if len(signals) != len(self.inputs) + 1:
            raise ValueError(f"add() takes {len(self.inputs)} inputs and the output, got "
                             f"{len(signals)} signals")
        return super().add(np.asarray(signals[0]), np.vstack([*signals[1:]]))

    def _accumulate(self, stream: NDArray[np.float64], n_seg: int) -> None:
        q = len(self.inputs)
        spec, windowed = self._segment_spectra(stream, n_seg)
        x, y = spec[:q] * self._inverses[:, None, :], spec[q]
        self._energy_x += float(np.sum(windowed[:q] ** 2))
        self._sum_gxx += np.einsum("isl,jsl->lij", x.conj(), x)
        self._sum_gxy += np.einsum("isl,sl->li", x.conj(), y)
        self._sum_gyy_one += np.sum(y.real**2 + y.imag**2, axis=0)
        self._n_segments += n_seg

    def spectra(self) -> tuple[NDArray[np.complex128], NDArray[np.complex128],
                               NDArray[np.float64]]:
        """The averaged ``(G_xx, G_xy, G_yy)`` so far (one-sided densities)."""
        if self._n_segments == 0:
            raise ValueError(f"not enough data for one segment: {self._n_samples} samples "
                             f"received, {self.nperseg} needed")
        scale = self._scale / self._n_segments
        return self._sum_gxx * scale, self._sum_gxy * scale, self._sum_gyy_one * scale

    def correlated(self, max_coherence: float = MAX_INPUT_COHERENCE) -> str | None:
        """:func:`correlated_inputs` of the inputs so far (None before a segment)."""
        if self._n_segments == 0:
            return None
        return correlated_inputs(self.spectra()[0], [c.name for c in self.inputs],
                                 max_coherence)

    @property
    def n_averages(self) -> int:
        """Segments averaged, once there are more than inputs (0 before: the spectral
        matrix cannot be inverted yet)."""
        return self._n_segments if self._n_segments > len(self.inputs) else 0

    def result(self) -> tuple[MisoFRF, ...]:
        """One FRF per input from every complete segment so far; ``ValueError`` until there
        are more segments than inputs."""
        if self.n_averages == 0:
            raise ValueError(f"{len(self.inputs)} inputs need more than {len(self.inputs)} "
                             f"segments, got {self._n_segments}")
        gxx, gxy, gyy = self.spectra()
        n_eff = effective_averages(self._n_segments, self._window, self.step)
        est = miso_estimate(gxx, gxy, gyy, n_eff)
        return tuple(MisoFRF(freq_hz=self.freq_hz.copy(), h=est.h[:, i],
                             radius=est.radius95[:, i], coherence=est.partial_coherence[:, i],
                             multiple_coherence=est.multiple_coherence,
                             n_averages=self._n_segments, n_effective=n_eff,
                             fs_hz=self.fs_hz, record_s=self.record_s, overlap=self.overlap,
                             window=self.window_name, input=channel, output=self.output)
                     for i, channel in enumerate(self.inputs))
