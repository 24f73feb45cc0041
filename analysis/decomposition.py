"""Decomposition of biodynamic feedthrough into lever and pilot parts (science.md §1).

Sign convention: every quantity positive up, every torque taken on the lever in the +θ sense.
For a linear system these identities are then exact::

    1/H_FDFT = 1/H_CD − 1/H_ADM      →  H_ADM  = 1 / (1/H_CD − 1/H_FDFT)     (eq. 4)
    H_BDFT   = H_FDFT · (H_B2FOL + H_CDFT)                                   (eq. 2)

H_ADM is then negative-real at low frequency (≈ −1/(L_e² k_arm)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from analysis.band import DEFAULT_BAND_HZ
from analysis.frf import FRF

__all__ = [
    "DEFAULT_BANDS_HZ",
    "BandError",
    "Comparison",
    "Decomposition",
    "compare",
    "decompose",
]

_SPLIT_HZ = 4.0  # the paper's reconstruction departs from the direct measurement above it


def _band(lo_hz: float, hi_hz: float) -> tuple[str, float, float]:
    return f"{lo_hz:g}-{hi_hz:g} Hz", lo_hz, hi_hz


#: Bands over which reconstruction errors are summarised: (name, low, high), Hz, ends included:
#: below and above 4 Hz, and the whole excitation band.
DEFAULT_BANDS_HZ: tuple[tuple[str, float, float], ...] = (
    _band(DEFAULT_BAND_HZ[0], _SPLIT_HZ), _band(_SPLIT_HZ, DEFAULT_BAND_HZ[1]),
    _band(*DEFAULT_BAND_HZ))

FrfLike = ArrayLike | FRF


def _as_frf_array(
    h: FrfLike, name: str, freq_hz: NDArray[np.float64] | None
) -> tuple[NDArray[np.complex128], NDArray[np.float64] | None]:
    """An FRF's complex values (``hv`` of an estimate) and the grid it carries, if any."""
    if hasattr(h, "hv"):  # an estimate, Welch (FRF) or periodic
        if h.n_outputs != 1:
            raise ValueError(f"{name}: expected a single-output FRF, got {h.n_outputs} outputs")
        values, grid = h.hv, h.freq_hz
    else:
        values, grid = np.asarray(h, dtype=complex), None
    if values.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array over frequency, got shape {values.shape}")
    if grid is not None and freq_hz is not None:
        if grid.shape != freq_hz.shape or not np.allclose(grid, freq_hz, rtol=0, atol=1e-9):
            raise ValueError(f"{name}: frequency grid does not match the others")
    return values, grid


def _common_grid(
    named: dict[str, FrfLike], freq_hz: ArrayLike | None
) -> tuple[dict[str, NDArray[np.complex128]], NDArray[np.float64] | None]:
    grid = None if freq_hz is None else np.asarray(freq_hz, dtype=float)
    values: dict[str, NDArray[np.complex128]] = {}
    for name, h in named.items():
        values[name], own = _as_frf_array(h, name, grid)
        if grid is None and own is not None:
            grid = own
    n = {name: v.size for name, v in values.items()}
    if len(set(n.values())) != 1:
        raise ValueError(f"FRFs are on different grids (lines per FRF: {n})")
    if grid is not None and grid.size != next(iter(n.values())):
        raise ValueError(f"freq_hz has {grid.size} lines, the FRFs {next(iter(n.values()))}")
    return values, grid


@dataclass(frozen=True, eq=False)
class Decomposition:
    """Pilot admittance and reconstructed H_BDFT on a common grid."""

    h_adm: NDArray[np.complex128]
    h_bdft: NDArray[np.complex128]
    h_cd: NDArray[np.complex128]
    h_fdft: NDArray[np.complex128]
    h_b2fol: NDArray[np.complex128]
    h_cdft: NDArray[np.complex128]
    freq_hz: NDArray[np.float64] | None = None


def decompose(
    h_cd: FrfLike,
    h_fdft: FrfLike,
    h_b2fol: FrfLike,
    h_cdft: FrfLike | complex,
    *,
    freq_hz: ArrayLike | None = None,
) -> Decomposition:
    """H_ADM (eq. 4 inverted) and the reconstructed H_BDFT (eq. 2) from the three measured FRFs.

    Parameters
    ----------
    h_cd : θ/T of the free lever, pilot off, rad/(N m).
    h_fdft : θ/T with the pilot holding the lever, rad/(N m).
    h_b2fol : grip torque per seat acceleration with the lever locked, N m/(m/s²).
    h_cdft : lever torque per seat acceleration, pilot off: a scalar (``−S cos θ0``) or an array.
    freq_hz : the common grid, if the FRFs are plain arrays; FRF objects carry their own.

    FRF estimates (:class:`~analysis.frf.FRF`) contribute their ``hv``; their grids must
    agree. Plain arrays must all have the same length.
    """
    named: dict[str, FrfLike] = {"h_cd": h_cd, "h_fdft": h_fdft, "h_b2fol": h_b2fol}
    values, grid = _common_grid(named, freq_hz)
    if isinstance(h_cdft, FRF) or np.ndim(h_cdft) > 0:
        values_cdft, grid = _common_grid({**named, "h_cdft": h_cdft}, grid)
        cdft = values_cdft["h_cdft"]
    else:
        cdft = np.full(values["h_cd"].shape, complex(h_cdft))  # type: ignore[arg-type]
    cd, fdft, b2fol = values["h_cd"], values["h_fdft"], values["h_b2fol"]
    with np.errstate(divide="ignore", invalid="ignore"):
        h_adm = 1.0 / (1.0 / cd - 1.0 / fdft)
    return Decomposition(
        h_adm=h_adm,
        h_bdft=fdft * (b2fol + cdft),
        h_cd=cd,
        h_fdft=fdft,
        h_b2fol=b2fol,
        h_cdft=cdft,
        freq_hz=grid,
    )


@dataclass(frozen=True)
class BandError:
    """Reconstruction error over one band (only lines with enough coherence count)."""

    low_hz: float
    high_hz: float
    n_lines: int
    n_flagged: int
    max_abs_mag_db: float
    rms_mag_db: float
    max_abs_phase_deg: float
    rms_phase_deg: float


@dataclass(frozen=True, eq=False)
class Comparison:
    """Per-line and per-band error of a reconstructed H_BDFT against the direct one."""

    freq_hz: NDArray[np.float64]
    mag_err_db: NDArray[np.float64]
    phase_err_deg: NDArray[np.float64]
    valid: NDArray[np.bool_]
    bands: dict[str, BandError]


def compare(
    direct: FrfLike,
    reconstructed: FrfLike,
    freq_hz: ArrayLike,
    coherence: ArrayLike | None = None,
    *,
    coherence_min: float = 0.5,
    bands_hz: tuple[tuple[str, float, float], ...] = DEFAULT_BANDS_HZ,
) -> Comparison:
    """Error of ``reconstructed`` against ``direct``, line by line and over bands.

    ``mag_err_db = 20 log10(|rec|/|dir|)``; ``phase_err_deg`` is the phase of ``rec/dir``
    wrapped to (−180°, 180°]. Lines whose ``coherence`` (of the direct measurement, say) is
    below ``coherence_min`` are flagged (``valid`` false) and left out of the band summaries.
    A band with no valid line reports NaN errors.
    """
    grid = np.asarray(freq_hz, dtype=float)
    values, _ = _common_grid({"direct": direct, "reconstructed": reconstructed}, grid)
    d, r = values["direct"], values["reconstructed"]
    if coherence is None:
        valid = np.ones(grid.shape, dtype=bool)
    else:
        coh = np.asarray(coherence, dtype=float)
        if coh.shape != grid.shape:
            raise ValueError(f"coherence has {coh.size} lines, freq_hz {grid.size}")
        valid = coh >= coherence_min
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = r / d
        mag_db = 20.0 * np.log10(np.abs(ratio))
    phase_deg = np.degrees(np.angle(ratio))
    phase_deg = np.where(phase_deg <= -180.0, phase_deg + 360.0, phase_deg)
    valid = valid & np.isfinite(mag_db)

    bands: dict[str, BandError] = {}
    for name, lo, hi in bands_hz:
        in_band = (grid >= lo - 1e-9) & (grid <= hi + 1e-9)
        use = in_band & valid
        if np.any(use):
            m, p = mag_db[use], phase_deg[use]
            stats = (
                float(np.max(np.abs(m))),
                float(np.sqrt(np.mean(m**2))),
                float(np.max(np.abs(p))),
                float(np.sqrt(np.mean(p**2))),
            )
        else:
            stats = (float("nan"),) * 4
        bands[name] = BandError(
            lo, hi, int(np.sum(in_band)), int(np.sum(in_band & ~valid)), *stats
        )
    return Comparison(grid, mag_db, phase_deg, valid, bands)
