"""Per-line errors of complex FRF estimates: a 2 × 2 real/imaginary covariance and the degrees
of freedom it was estimated with, propagated to first order through holomorphic maps.

Every estimate of the bench gives, per line, a 95 % confidence circle of radius ``r`` from
``ν`` real degrees of freedom: Welch (Goodman: ``ν = 2·n_eff − 2``), periodic (the scatter of
``P`` periods: ``ν = 2P − 2``), two-input (the scatter of ``P`` per-average estimates: block
pairs, or the periods of the interleaved design). The error ``e`` of such an estimate is taken
as circular with total variance ``s² = E|e|²``, and ``|e|²/ŝ² ~ F(2, ν)``:
``r² = ŝ²·F(2, ν; 0.95)``. A complex derivative ``d = a + ib`` acts on (Re, Im) as the real
matrix ``[[a, −b], [b, a]]``, so first-order propagation of independent inputs is
``C_out = Σ J_k C_k J_kᵀ`` (root-sum-square on magnitudes would be wrong); the degrees of
freedom of the sum follow Welch–Satterthwaite on the traces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import special

from analysis.mimo import TWO_INPUT_ESTIMATORS

__all__ = ["LineErrors", "complex_jacobian", "joint_pair_covariance", "line_errors",
           "pair_covariance", "propagate", "radius95"]


@dataclass(frozen=True)
class LineErrors:
    """A complex value per line, its error's (Re, Im) covariance (lines × 2 × 2) and the real
    degrees of freedom that covariance was estimated with (per line; ``inf``: known)."""

    value: NDArray[np.complex128]
    cov: NDArray[np.float64]
    dof: NDArray[np.float64]

    @classmethod
    def circular(cls, value: NDArray[np.complex128], variance: NDArray[np.float64],
                 dof: float | NDArray[np.float64]) -> LineErrors:
        """A circular error of total variance ``variance`` (``E|e|²``) per line."""
        v = np.asarray(variance, dtype=float)
        cov = 0.5 * v[:, None, None] * np.eye(2)
        return cls(np.asarray(value, dtype=complex), cov,
                   np.broadcast_to(np.asarray(dof, dtype=float), v.shape).copy())

    @property
    def variance(self) -> NDArray[np.float64]:
        """Total variance ``E|e|²`` per line (the covariance's trace)."""
        return np.trace(self.cov, axis1=1, axis2=2)

    def radius95(self) -> NDArray[np.float64]:
        return radius95(self.cov, self.dof)


def radius95(cov: NDArray[np.float64], dof: NDArray[np.float64]) -> NDArray[np.float64]:
    """Radius of a 95 % confidence circle for errors of covariance ``cov`` (lines × 2 × 2)
    estimated with ``dof`` real degrees of freedom: the larger of the circular bound
    ``sqrt(tr C · F(2, ν))`` and the bound along the principal axis
    ``sqrt(λ_max · F(1, ν/2))`` (an elongated error has half the degrees of freedom there)."""
    dof = np.asarray(dof, dtype=float)
    trace = np.trace(cov, axis1=1, axis2=2)
    lam_max = np.linalg.eigvalsh(cov)[:, -1]
    with np.errstate(invalid="ignore"):
        f2 = np.where(np.isinf(dof), special.chdtri(2.0, 0.05) / 2.0,
                      special.fdtri(2.0, np.maximum(dof, 1e-9), 0.95))
        f1 = np.where(np.isinf(dof), special.chdtri(1.0, 0.05),
                      special.fdtri(1.0, np.maximum(dof / 2.0, 1e-9), 0.95))
    r = np.maximum(np.sqrt(trace * f2), np.sqrt(np.clip(lam_max, 0.0, None) * f1))
    return np.where(dof > 0, r, np.inf)


def line_errors(frf) -> LineErrors:
    """The per-line errors of any estimate of the bench (Welch, periodic, two-input): its
    95 % circle converted back to a variance with the estimator's degrees of freedom."""
    kind = getattr(frf, "estimator", "welch")
    h = np.asarray(frf.hv, dtype=complex)
    if kind == "welch":
        dof = 2.0 * float(frf.n_effective) - 2.0
    elif kind in ("periodic", *TWO_INPUT_ESTIMATORS):
        dof = 2.0 * float(frf.n_averages) - 2.0
    else:
        raise ValueError(f"no line errors for an estimate of kind {kind!r}")
    if kind in TWO_INPUT_ESTIMATORS:
        return LineErrors(h, pair_covariance(frf.h_pairs), np.full(h.shape, dof))
    if dof <= 0:
        return LineErrors.circular(h, np.full(h.shape, np.inf), 0.0)
    r = np.asarray(frf.ci95_radius(), dtype=float)
    return LineErrors.circular(h, r**2 / special.fdtri(2.0, dof, 0.95), dof)


def pair_covariance(h_pairs: NDArray[np.complex128]) -> NDArray[np.float64]:
    """(Re, Im) covariance of the mean of ``h_pairs`` (pairs × lines), lines × 2 × 2."""
    return joint_pair_covariance(h_pairs)[:, :2, :2]


def joint_pair_covariance(*h_pairs: NDArray[np.complex128]) -> NDArray[np.float64]:
    """Joint (Re, Im, Re, Im, …) covariance of the means of several estimates made from the
    same block pairs (each pairs × lines): lines × 2m × 2m."""
    x = np.concatenate([np.stack([h.real, h.imag], axis=-1) for h in h_pairs], axis=-1)
    n = x.shape[0]
    e = x - x.mean(axis=0)
    return np.einsum("pla,plb->lab", e, e) / (n - 1) / n


def complex_jacobian(d: NDArray[np.complex128]) -> NDArray[np.float64]:
    """The real 2 × 2 matrix of the complex derivative ``d`` per line: ``[[a, −b], [b, a]]``."""
    d = np.asarray(d, dtype=complex)
    return np.stack([np.stack([d.real, -d.imag], axis=-1),
                     np.stack([d.imag, d.real], axis=-1)], axis=-2)


def propagate(derivatives: list[NDArray[np.complex128] | NDArray[np.float64]],
              inputs: list[LineErrors], joint: dict[tuple[int, int], NDArray] | None = None
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """First-order covariance (lines × 2 × 2) and degrees of freedom of ``f(inputs)`` from
    the derivatives of ``f`` by each input: a complex array (a holomorphic dependence) or a
    real lines × 2 × 2 Jacobian. ``joint[(i, j)]`` is the cross-covariance (lines × 2 × 2)
    of inputs ``i`` and ``j`` where they are not independent."""
    jac = [d if np.asarray(d).ndim == 3 else complex_jacobian(d) for d in derivatives]
    terms = [j @ x.cov @ np.swapaxes(j, 1, 2) for j, x in zip(jac, inputs)]
    cov = np.sum(terms, axis=0)
    for (i, k), c in (joint or {}).items():
        cross = jac[i] @ c @ np.swapaxes(jac[k], 1, 2)
        cov = cov + cross + np.swapaxes(cross, 1, 2)
    traces = np.array([np.trace(t, axis1=1, axis2=2) for t in terms])
    dofs = np.array([x.dof for x in inputs])
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = np.sum(np.where(np.isinf(dofs), 0.0, traces**2 / dofs), axis=0)
        dof = np.where(denom > 0, np.sum(traces, axis=0) ** 2 / denom, np.inf)
    return cov, dof
