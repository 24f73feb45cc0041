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

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy import special

__all__ = ["MAX_INPUT_COHERENCE", "MisoEstimate", "correlated_inputs", "input_coherence",
           "miso_estimate"]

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
                  gyy: NDArray[np.float64], n_averages: int, confidence: float = 0.95
                  ) -> MisoEstimate:
    """The multi-input FRFs (module docstring) from averaged spectra ``gxx`` (lines × q × q),
    ``gxy`` (lines × q) and ``gyy`` (lines) over ``n_averages`` segments; ``ValueError`` when
    there are no more averages than inputs (the matrix cannot be inverted)."""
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
