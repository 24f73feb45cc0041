"""What a redesigned lever does to the same pilot: structural modification (science.md §7).

Measured on lever 0: ``G₀ = H_BDFT`` and ``F₀ = H_FDFT``. Lever 1 keeps the pilot's posture
(θ0, grip arm, length) and changes the lever's impedance by ``ΔZ(s) = ΔJ s² + Δc s + ΔK`` (ΔK of
the *net* stiffness) and its own feedthrough by ``ΔD = −ΔS cos θ0``. Then::

    F₁ = F₀ / (1 + F₀ ΔZ)          G₁ = (G₀ + F₀ ΔD) / (1 + F₀ ΔZ)

:func:`predict` takes that direct route; :func:`predict_via_decomposition` goes through
H_ADM and H_B2FOL (eq. 4 and eq. 2 with the new H_CD and H_CDFT) — the same algebra when G₀ is
the *reconstructed* H_BDFT (H_CD cancels out of it). Errors: first order from each input's
per-line (Re, Im) covariance (:mod:`analysis.line_errors`), checked by Monte Carlo
(:func:`monte_carlo`, JCGM 101/102); ``κ = 1/|1 + F₀ΔZ|`` is the amplification, large at the
new coupled resonance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from analysis.decomposition import decompose
from analysis.frf_base import Channel, CircleBounds, complex_from_dict, complex_to_dict
from analysis.lever import LeverParams
from analysis.line_errors import LineErrors, propagate, radius95

__all__ = ["KAPPA_FLAG", "LeverChange", "McIntervals", "PredictedFRF", "Prediction",
           "fit_impedance", "monte_carlo", "predict", "predict_via_decomposition"]

#: Lines whose amplification 1/|1 + F₀ΔZ| exceeds this are flagged.
KAPPA_FLAG = 10.0

#: the measured channels of each predicted FRF (input, (output,))
_CHANNELS = {"h_bdft": (Channel("seat_accel", "m/s²"), (Channel("theta_cd", "rad"),)),
             "h_fdft": (Channel("stinger_torque", "N m"), (Channel("theta_cd", "rad"),))}

#: What a lever change may not touch: the pilot's posture (it would change the pilot's FRFs).
_POSTURE = {"theta0_deg": "θ0", "length_m": "the lever length"}


@dataclass(frozen=True)
class LeverChange:
    """ΔJ (kg m²), Δc (N m s/rad), ΔK of the net stiffness (N m/rad), ΔS (kg m) at the
    posture's ``theta0_deg``; ``cov`` the 3 × 3 covariance of (ΔJ, Δc, ΔK) when they were
    fitted (None: exact)."""

    d_inertia_kgm2: float = 0.0
    d_damping_nms: float = 0.0
    d_stiffness_nm: float = 0.0
    d_static_moment_kgm: float = 0.0
    theta0_deg: float = 22.0
    cov: NDArray[np.float64] | None = field(default=None, compare=False)

    @classmethod
    def between(cls, old: LeverParams, new: LeverParams) -> LeverChange:
        """The change from lever ``old`` to lever ``new``; a change of posture is refused."""
        for key, what in _POSTURE.items():
            if not math.isclose(getattr(old, key), getattr(new, key), rel_tol=1e-12):
                raise ValueError(f"the new lever changes {what} ({getattr(old, key):g} → "
                                 f"{getattr(new, key):g}): that changes the pilot's posture, "
                                 "and with it the pilot's FRFs, which a prediction keeps")
        return cls(new.j_pivot_kgm2 - old.j_pivot_kgm2,
                   new.damping_nms_per_rad - old.damping_nms_per_rad,
                   new.k_net_nm_per_rad - old.k_net_nm_per_rad,
                   new.s_kgm - old.s_kgm, old.theta0_deg)

    def check_stable(self, old: LeverParams) -> None:
        """Refuse a change that leaves the lever without positive inertia or net stiffness."""
        j = old.j_pivot_kgm2 + self.d_inertia_kgm2
        k = old.k_net_nm_per_rad + self.d_stiffness_nm
        c = old.damping_nms_per_rad + self.d_damping_nms
        if k <= 0:
            raise ValueError(f"the new lever's net stiffness would be {k:.4g} N m/rad: it is "
                             "statically unstable (it falls over at θ0)")
        if j <= 0 or c < 0:
            raise ValueError(f"the new lever's inertia {j:.4g} kg m² / damping {c:.4g} "
                             "N m s/rad are not physical")

    def delta_z(self, freq_hz: ArrayLike) -> NDArray[np.complex128]:
        s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
        return self.d_inertia_kgm2 * s**2 + self.d_damping_nms * s + self.d_stiffness_nm

    @property
    def delta_d(self) -> float:
        """``ΔH_CDFT = −ΔS cos θ0`` (N m per m/s²)."""
        return -self.d_static_moment_kgm * math.cos(math.radians(self.theta0_deg))

    def delta_z_errors(self, freq_hz: ArrayLike) -> NDArray[np.float64] | None:
        """(Re, Im) covariance of ΔZ per line from the fits' ``cov`` (None if exact)."""
        if self.cov is None:
            return None
        a = _impedance_design(np.asarray(freq_hz, dtype=float))  # lines × 2 × 3
        return a @ self.cov @ np.swapaxes(a, 1, 2)

    def to_dict(self) -> dict[str, Any]:
        return {"d_inertia_kgm2": self.d_inertia_kgm2, "d_damping_nms": self.d_damping_nms,
                "d_stiffness_nm": self.d_stiffness_nm,
                "d_static_moment_kgm": self.d_static_moment_kgm,
                "theta0_deg": self.theta0_deg,
                "cov": None if self.cov is None else np.asarray(self.cov).tolist()}


def _impedance_design(freq_hz: NDArray[np.float64]) -> NDArray[np.float64]:
    """(Re Z, Im Z) = A·(J, c, K) per line: ``Z = J s² + c s + K`` at ``s = jω``."""
    w = 2 * np.pi * freq_hz
    zero, one = np.zeros_like(w), np.ones_like(w)
    return np.stack([np.stack([-w**2, zero, one], axis=-1),
                     np.stack([zero, w, zero], axis=-1)], axis=-2)


def fit_impedance(h_cd: LineErrors, freq_hz: ArrayLike
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(J, c, K) of the free lever and their 3 × 3 covariance, by weighted least squares of
    ``1/H_CD = J s² + c s + K`` on every line, each weighted by its own variance
    (``var Z = var H / |H|⁴``), the covariance scaled by the reduced χ² when it exceeds 1."""
    f = np.asarray(freq_hz, dtype=float)
    z = 1.0 / h_cd.value
    var_z = h_cd.variance / np.abs(h_cd.value) ** 4 / 2.0  # per real component
    a = _impedance_design(f).reshape(-1, 3)  # (Re, Im) of each line, stacked
    y = np.stack([z.real, z.imag], axis=-1).reshape(-1)
    w = 1.0 / np.repeat(var_z, 2)
    normal = a.T @ (w[:, None] * a)
    cov = np.linalg.inv(normal)
    theta = cov @ (a.T @ (w * y))
    dof = y.size - 3
    chi2 = float(np.sum(w * (y - a @ theta) ** 2)) / max(dof, 1)
    return theta, cov * max(chi2, 1.0)


@dataclass(frozen=True, eq=False)
class PredictedFRF(CircleBounds):
    """A predicted FRF with its first-order 95 % circle: the reading interface of the
    measured ones (``hv``, ``gain_ci95``, ``phase_ci95_deg``)."""

    freq_hz: NDArray[np.float64]
    hv: NDArray[np.complex128]
    cov: NDArray[np.float64]
    dof: NDArray[np.float64]
    name: str = ""
    input: Channel = field(default_factory=lambda: Channel("x"))
    output: tuple[Channel, ...] = field(default_factory=lambda: (Channel("y"),))

    estimator = "prediction"

    def ci95_radius(self) -> NDArray[np.float64]:
        return radius95(self.cov, self.dof)

    def to_dict(self) -> dict[str, Any]:
        lo, hi = self.gain_ci95
        return {"estimator": "prediction", "name": self.name, "freq_hz": self.freq_hz.tolist(),
                "hv": complex_to_dict(self.hv),
                "gain_ci95": {"lo": lo.tolist(), "hi": hi.tolist()},
                "phase_ci95_deg": self.phase_ci95_deg.tolist(),
                "ci95_radius": self.ci95_radius().tolist(),
                "cov": self.cov.reshape(-1, 4).tolist(), "dof": self.dof.tolist(),
                "input": self.input.to_dict(), "output": self.output[0].to_dict()}

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> PredictedFRF:
        try:
            freq = np.asarray(doc["freq_hz"], dtype=float)
            cov = np.asarray(doc["cov"], dtype=float).reshape(-1, 2, 2)
            dof = np.asarray(doc["dof"], dtype=float)
        except KeyError as exc:
            raise ValueError(f"prediction JSON: missing key {exc}") from None
        hv = complex_from_dict(doc.get("hv", {}), "hv")
        if not (hv.shape == freq.shape == dof.shape) or cov.shape[0] != freq.size:
            raise ValueError("prediction JSON: 'hv', 'cov' and 'dof' must have one entry a line")
        return cls(freq, hv, cov, dof, str(doc.get("name", "")),
                   Channel(**doc.get("input", {"name": "x"})),
                   (Channel(**doc.get("output", {"name": "y"})),))


@dataclass(frozen=True)
class McIntervals:
    """Monte Carlo of one predicted FRF: the radius holding 95 % of the draws around the
    estimate, and the 2.5/97.5 % quantiles of gain and of phase (degrees)."""

    radius95: NDArray[np.float64]
    gain_q: NDArray[np.float64]  # 2 × lines
    phase_q_deg: NDArray[np.float64]  # 2 × lines

    def to_dict(self) -> dict[str, Any]:
        return {"radius95": self.radius95.tolist(),
                "gain_q025": self.gain_q[0].tolist(), "gain_q975": self.gain_q[1].tolist(),
                "phase_q025_deg": self.phase_q_deg[0].tolist(),
                "phase_q975_deg": self.phase_q_deg[1].tolist()}


@dataclass(frozen=True)
class Prediction:
    """H_BDFT and H_FDFT of the new lever, the amplification κ per line, and (when drawn) the
    Monte Carlo intervals of each."""

    freq_hz: NDArray[np.float64]
    h_bdft: PredictedFRF
    h_fdft: PredictedFRF
    kappa: NDArray[np.float64]
    change: LeverChange
    route: str
    mc: dict[str, McIntervals] = field(default_factory=dict)

    @property
    def flagged(self) -> NDArray[np.bool_]:
        return self.kappa > KAPPA_FLAG


def _errors(x: LineErrors | ArrayLike) -> LineErrors:
    if isinstance(x, LineErrors):
        return x
    v = np.asarray(x, dtype=complex)
    return LineErrors(v, np.zeros(v.shape + (2, 2)), np.full(v.shape, np.inf))


def _delta_z_input(change: LeverChange, f: NDArray[np.float64]) -> LineErrors:
    cov = change.delta_z_errors(f)
    dz = change.delta_z(f)
    if cov is None:
        return _errors(dz)
    return LineErrors(dz, cov, np.full(f.shape, np.inf))


def predict(g0: LineErrors | ArrayLike, f0: LineErrors | ArrayLike, change: LeverChange,
            freq_hz: ArrayLike, *, joint_g0_f0: NDArray[np.float64] | None = None) -> Prediction:
    """The direct route: G₁ and F₁ from the measured H_BDFT (``g0``) and H_FDFT (``f0``) on
    ``freq_hz``, with first-order errors. ``joint_g0_f0`` is the (Re, Im) cross-covariance
    of the two when one run measured both (the combined test)."""
    f = np.asarray(freq_hz, dtype=float)
    g0, f0, dz = _errors(g0), _errors(f0), _delta_z_input(change, f)
    for name, x in (("H_BDFT", g0), ("H_FDFT", f0)):
        if x.value.shape != f.shape:
            raise ValueError(f"{name} has {x.value.size} lines for {f.size} frequencies")
    dd = change.delta_d
    den = 1.0 + f0.value * dz.value
    f1 = f0.value / den
    g1 = (g0.value + f0.value * dd) / den
    joint = None if joint_g0_f0 is None else {(0, 1): joint_g0_f0}
    cov_g, dof_g = propagate([1.0 / den, (dd - g0.value * dz.value) / den**2,
                              -f0.value * g1 / den], [g0, f0, dz], joint)
    cov_f, dof_f = propagate([1.0 / den**2, -(f0.value / den) ** 2], [f0, dz])
    return Prediction(f, PredictedFRF(f, g1, cov_g, dof_g, "h_bdft", *_CHANNELS["h_bdft"]),
                      PredictedFRF(f, f1, cov_f, dof_f, "h_fdft", *_CHANNELS["h_fdft"]),
                      1.0 / np.abs(den), change, "direct")


def predict_via_decomposition(h_cd0: ArrayLike, f0: LineErrors | ArrayLike,
                              h_b2fol: LineErrors | ArrayLike, lever0: LeverParams,
                              change: LeverChange, freq_hz: ArrayLike) -> Prediction:
    """The route through the decomposition: H_ADM from H_CD and H_FDFT (eq. 4), the new lever's
    H_CD and H_CDFT, then eq. 4 backwards for F₁ and eq. 2 for G₁. H_CD cancels from the result,
    so its errors are those of H_FDFT and H_B2FOL."""
    f = np.asarray(freq_hz, dtype=float)
    f0, b2 = _errors(f0), _errors(h_b2fol)
    dz = _delta_z_input(change, f)
    d0 = lever0.h_cdft
    d = decompose(np.asarray(h_cd0, dtype=complex), f0.value, b2.value, d0, freq_hz=f)
    h_cd1 = 1.0 / (1.0 / np.asarray(h_cd0, dtype=complex) + dz.value)
    f1 = 1.0 / (1.0 / h_cd1 - 1.0 / d.h_adm)
    d1 = d0 + change.delta_d
    g1 = f1 * (b2.value + d1)
    den = 1.0 + f0.value * dz.value
    cov_f, dof_f = propagate([1.0 / den**2, -(f0.value / den) ** 2], [f0, dz])
    cov_g, dof_g = propagate([(b2.value + d1) / den**2, f1, -f1**2 * (b2.value + d1)],
                             [f0, b2, dz])
    return Prediction(f, PredictedFRF(f, g1, cov_g, dof_g, "h_bdft", *_CHANNELS["h_bdft"]),
                      PredictedFRF(f, f1, cov_f, dof_f, "h_fdft", *_CHANNELS["h_fdft"]),
                      1.0 / np.abs(den), change, "decomposition")


def _draw(x: LineErrors, n: int, rng: np.random.Generator) -> NDArray[np.complex128]:
    """``n`` draws of ``x`` (n × lines): Gaussian shaped by its covariance, scaled per draw by
    ``sqrt(ν/χ²_ν)`` so that ``|e|²/ŝ²`` follows the same F(2, ν) as its circle."""
    chol = np.linalg.cholesky(x.cov + 1e-300 * np.eye(2))
    z = rng.standard_normal((n, x.value.size, 2))
    e = np.einsum("lab,nlb->nla", chol, z)
    dof = np.where(np.isfinite(x.dof), x.dof, 1e12)
    scale = np.sqrt(dof / rng.chisquare(dof, size=(n, x.value.size)))
    return x.value + (e[..., 0] + 1j * e[..., 1]) * scale


def _draw_pair(g: LineErrors, f: LineErrors, cross: NDArray[np.float64], n: int,
               rng: np.random.Generator) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """``n`` joint draws of ``g`` and ``f`` whose (Re, Im) cross-covariance per line is
    ``cross`` (lines × 2 × 2, ``E[δg δfᵀ]``): one Gaussian of the 4 × 4 covariance per line
    (its negative eigenvalues, an estimate's noise, clipped to zero), scaled per draw by one
    ``sqrt(ν/χ²_ν)`` with ν the smaller of the two degrees of freedom."""
    lines = g.value.size
    cov = np.zeros((lines, 4, 4))
    cov[:, :2, :2], cov[:, 2:, 2:] = g.cov, f.cov
    cov[:, :2, 2:], cov[:, 2:, :2] = cross, np.swapaxes(cross, 1, 2)
    w, v = np.linalg.eigh(cov)
    factor = v * np.sqrt(np.clip(w, 0.0, None))[:, None, :]
    e = np.einsum("lab,nlb->nla", factor, rng.standard_normal((n, lines, 4)))
    dof = np.minimum(np.where(np.isfinite(g.dof), g.dof, 1e12),
                     np.where(np.isfinite(f.dof), f.dof, 1e12))
    scale = np.sqrt(dof / rng.chisquare(dof, size=(n, lines)))
    return (g.value + (e[..., 0] + 1j * e[..., 1]) * scale,
            f.value + (e[..., 2] + 1j * e[..., 3]) * scale)


def _intervals(draws: NDArray[np.complex128], center: NDArray[np.complex128]) -> McIntervals:
    r = np.quantile(np.abs(draws - center), 0.95, axis=0)
    gain = np.quantile(np.abs(draws), [0.025, 0.975], axis=0)
    phase = np.degrees(np.angle(draws / center))
    return McIntervals(r, gain, np.degrees(np.angle(center)) + np.quantile(
        phase, [0.025, 0.975], axis=0))


def monte_carlo(g0: LineErrors, f0: LineErrors, change: LeverChange, freq_hz: ArrayLike, *,
                n: int = 10_000, seed: int = 0,
                joint_g0_f0: NDArray[np.float64] | None = None) -> dict[str, McIntervals]:
    """The direct route's G₁ and F₁ over ``n`` draws of the inputs from the distributions of
    the first-order analysis (ΔZ from its fits' Gaussian when fitted); G₀ and F₀ drawn
    together where ``joint_g0_f0`` gives their cross-covariance (one run measured both, the
    combined test), else independently."""
    f = np.asarray(freq_hz, dtype=float)
    rng = np.random.default_rng(seed)
    if joint_g0_f0 is None:
        gd, fd = _draw(g0, n, rng), _draw(f0, n, rng)
    else:
        gd, fd = _draw_pair(g0, f0, np.asarray(joint_g0_f0, dtype=float), n, rng)
    if change.cov is None:
        dz = change.delta_z(f)[None, :]
    else:
        p = rng.multivariate_normal([change.d_inertia_kgm2, change.d_damping_nms,
                                     change.d_stiffness_nm], change.cov, size=n)
        a = _impedance_design(f)
        re_im = np.einsum("lab,nb->nla", a, p)
        dz = re_im[..., 0] + 1j * re_im[..., 1]
    den = 1.0 + fd * dz
    nominal = predict(g0.value, f0.value, change, f)
    return {"h_bdft": _intervals((gd + fd * change.delta_d) / den, nominal.h_bdft.hv),
            "h_fdft": _intervals(fd / den, nominal.h_fdft.hv)}
