"""Fit the reference pilot model (science.md §5) to one pilot's measured H_ADM and H_B2FOL.

Frequency-domain weighted least squares: the residual of each line is the complex misfit of
both FRFs, real and imaginary parts, divided by that line's standard deviation (from the
estimator's own variance), so a noisy line counts less. Least squares in parameters
scaled to order one, solved by ``scipy.optimize.least_squares`` (trust region reflective);
the fit is *converged* only when the solver met one of its tolerances, and says why it
stopped. The 95 % intervals come from the Jacobian at the solution, ``C = max(s², 1)
(JᵀJ)⁻¹`` with ``s²`` the reduced χ² (as the impedance fit's: the estimator's variances
scaled up when the misfit says they are too small, never down), evaluated through the singular
values so that a direction the data do not reach gives an infinite variance instead of a
small one.

Fitted: the intrinsic arm stiffness and damping, the hand's effective mass, the spine mode's
frequency and damping, and the reflex gains. Fixed, and reported as fixed: the torso mass
(from the subject's anthropometry, :func:`~analysis.pilot_model.torso_mass_kg`; it only enters
through ``Z_a/m_t``, a few per cent of the spine term), the reflex delay and lag (with the
reflex gains free, a free delay trades off against them and against the intrinsic stiffness:
with 2.5 % noise per line the force task's stiffness interval grows from ±33 % to ±10⁴ %).
A parameter whose 95 % interval is wider than its value (the reflex gains of a pilot told to
yield, indistinguishable from zero) is reported as not identified.

**Model error.** ``model_error_rel`` adds ``(model_error_rel·|H|)²`` to each line's
variance: the part of the error the estimator's scatter does not show (the reduced model's
own error, a sensor's calibration). It is the caller's to give (0 by default); a quantity
*derived* from measured FRFs (H_ADM from H_CD and H_FDFT) should rather get it at the source,
where it is propagated with the rest of the variance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, stats

from analysis.pilot_model import PilotParams, h_adm, h_b2fol

__all__ = ["FIT_PARAMETERS", "FittedParameter", "PilotFit", "fit_pilot"]

#: The parameters fitted, in order.
FIT_PARAMETERS = ("k_a_n_per_m", "b_a_ns_per_m", "m_a_kg", "spine_hz", "spine_zeta",
                  "k_p_n_per_m", "k_v_ns_per_m")
#: Parameters the fit holds at their given value, and why.
FIXED_PARAMETERS = {"m_t_kg": "from the subject's anthropometry (de Leva)",
                    "tau_s": "the reference model's reflex delay",
                    "reflex_lag_s": "the reference model's reflex lag"}
#: The scale of each parameter when its start value is zero (the reference relax pilot).
_TYPICAL = {"k_a_n_per_m": 300.0, "b_a_ns_per_m": 20.0, "m_a_kg": 1.9, "spine_hz": 5.5,
            "spine_zeta": 0.33, "k_p_n_per_m": 100.0, "k_v_ns_per_m": 5.0}
_RANK_TOL = 1e-9
_IDENTIFIED_REL_HALF_WIDTH = 1.0


@dataclass(frozen=True)
class FittedParameter:
    name: str
    value: float
    ci95: tuple[float, float]  #: 95 % interval, ±1.96 σ (infinite when not identified)
    identified: bool
    note: str = ""


@dataclass(frozen=True)
class PilotFit:
    """The fitted pilot, its parameters with intervals, and the misfit per band."""

    pilot: PilotParams
    parameters: dict[str, FittedParameter]
    covariance: NDArray[np.float64]  #: of :data:`FIT_PARAMETERS`, SI units squared
    chi2_reduced: float
    iterations: int  #: residual evaluations the solver made
    converged: bool  #: the solver met a tolerance (not: it ran out of evaluations)
    stop: str  #: why it stopped, as the solver says
    #: FRF name → band name → rms misfit (dB in gain, degrees in phase)
    residual: dict[str, dict[str, dict[str, float]]]
    fixed: dict[str, tuple[float, str]]

    def to_dict(self) -> dict:
        return {
            "parameters": {n: {"value": p.value, "ci95": list(p.ci95),
                               "identified": p.identified, "note": p.note}
                           for n, p in self.parameters.items()},
            "fixed": {n: {"value": v, "why": why} for n, (v, why) in self.fixed.items()},
            "covariance": self.covariance.tolist(), "names": list(FIT_PARAMETERS),
            "chi2_reduced": self.chi2_reduced, "iterations": self.iterations,
            "converged": self.converged, "stop": self.stop, "residual": self.residual,
        }


def _with(start: PilotParams, values: NDArray[np.float64]) -> PilotParams:
    return start.model_copy(update=dict(zip(FIT_PARAMETERS, map(float, values))))


def _model(freq_hz: NDArray, p: PilotParams, grip_arm_m: float) -> tuple[NDArray, NDArray]:
    return h_adm(freq_hz, p, grip_arm_m), h_b2fol(freq_hz, p, grip_arm_m)


def _residuals(x: NDArray, scale: NDArray, start: PilotParams, f: NDArray, grip_arm_m: float,
               data: tuple[NDArray, NDArray], sigma: tuple[NDArray, NDArray]) -> NDArray:
    adm, b2fol = _model(f, _with(start, x * scale), grip_arm_m)
    r = np.concatenate([(adm - data[0]) / sigma[0], (b2fol - data[1]) / sigma[1]])
    return np.concatenate([r.real, r.imag])


#: the solver's own finite differences (the covariance's Jacobian is :func:`_jacobian`'s)
_JACOBIAN = "2-point"


def _jacobian(x: NDArray, r0: NDArray, fun) -> NDArray:
    jac = np.empty((r0.size, x.size))
    for i in range(x.size):
        h = 1e-6 * max(1.0, abs(x[i]))
        step = x.copy()
        step[i] += h
        jac[:, i] = (fun(step) - r0) / h
    return jac


def _band_misfit(f: NDArray, model: NDArray, data: NDArray,
                 bands: tuple[tuple[str, float, float], ...]) -> dict[str, dict[str, float]]:
    ratio = model / data
    db, deg = 20 * np.log10(np.abs(ratio)), np.degrees(np.angle(ratio))
    out = {}
    for name, lo, hi in bands:
        m = (f >= lo - 1e-9) & (f <= hi + 1e-9)
        out[name] = {"rms_db": float(np.sqrt(np.mean(db[m] ** 2))),
                     "rms_deg": float(np.sqrt(np.mean(deg[m] ** 2)))}
    return out


def fit_pilot(freq_hz: ArrayLike, adm: ArrayLike, adm_variance: ArrayLike, b2fol: ArrayLike,
              b2fol_variance: ArrayLike, grip_arm_m: float, start: PilotParams, *,
              bands: tuple[tuple[str, float, float], ...] = (("0.5-7.5", 0.5, 7.5),),
              model_error_rel: float = 0.0, max_iterations: int = 200) -> PilotFit:
    """Fit :data:`FIT_PARAMETERS` of ``start`` to the measured FRFs.

    ``adm`` (rad/(N m)) and ``b2fol`` (N m/(m/s²)) are complex on ``freq_hz`` (Hz), each with
    the variance of its complex estimate per line (``E|Ĥ − H|²``); ``grip_arm_m`` is the
    lever's ``L_e``; ``start`` gives the start values and the fixed parameters (its
    ``m_t_kg`` should come from the subject's anthropometry).
    """
    f = np.asarray(freq_hz, dtype=float)
    data = (np.asarray(adm, dtype=complex), np.asarray(b2fol, dtype=complex))
    var = (np.asarray(adm_variance, dtype=float), np.asarray(b2fol_variance, dtype=float))
    if not all(d.shape == f.shape and v.shape == f.shape for d, v in zip(data, var)):
        raise ValueError("freq_hz, the FRFs and their variances must have one length")
    if not all(np.all(np.isfinite(v) & (v > 0)) for v in var):
        raise ValueError("every line needs a finite, positive variance to be weighted")
    var = tuple(v + (model_error_rel * np.abs(d)) ** 2 for v, d in zip(var, data))
    # each of the real and imaginary parts carries half the complex variance
    sigma = (np.sqrt(var[0] / 2), np.sqrt(var[1] / 2))
    p0 = np.array([getattr(start, n) for n in FIT_PARAMETERS])
    scale = np.array([abs(v) if v != 0 else _TYPICAL[n] for n, v in zip(FIT_PARAMETERS, p0)])

    def fun(x: NDArray) -> NDArray:
        return _residuals(x, scale, start, f, grip_arm_m, data, sigma)

    sol = optimize.least_squares(fun, p0 / scale, jac=_JACOBIAN, method="trf",
                                 x_scale=1.0, max_nfev=max_iterations * (p0.size + 1),
                                 ftol=1e-12, xtol=1e-10, gtol=1e-10)
    x, r = sol.x, sol.fun
    cost = float(r @ r)
    converged = bool(sol.success and sol.status > 0)  # 0: it ran out of evaluations
    jac = _jacobian(x, r, fun)
    dof = max(r.size - x.size, 1)
    s2 = cost / dof
    # as the impedance fit's (analysis.prediction.fit_impedance): the weights are the
    # estimator's variances, scaled up by a χ² that says they are too small, never down
    spread = max(s2, 1.0)
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    null = sv <= _RANK_TOL * sv[0]
    cov_x = (vt[~null].T / sv[~null] ** 2) @ vt[~null] * spread
    # a parameter with a component on a direction the data do not reach has no finite bound
    reached = ~np.any(np.abs(vt[null]) > 1e-6, axis=0)
    values = x * scale
    cov = cov_x * np.outer(scale, scale)
    z = stats.norm.ppf(0.975)
    params = {}
    for i, name in enumerate(FIT_PARAMETERS):
        half = z * np.sqrt(cov[i, i]) if reached[i] else np.inf
        ok = bool(np.isfinite(half) and half <= _IDENTIFIED_REL_HALF_WIDTH * abs(values[i]))
        note = "" if ok else ("the data do not reach it" if not np.isfinite(half)
                              else "95 % interval wider than the value")
        params[name] = FittedParameter(name, float(values[i]),
                                       (float(values[i] - half), float(values[i] + half)),
                                       ok, note)
    pilot = _with(start, values)
    model = _model(f, pilot, grip_arm_m)
    return PilotFit(
        pilot=pilot, parameters=params, covariance=cov, chi2_reduced=float(s2),
        iterations=int(sol.nfev), converged=converged, stop=str(sol.message),
        residual={"h_adm": _band_misfit(f, model[0], data[0], bands),
                  "h_b2fol": _band_misfit(f, model[1], data[1], bands)},
        fixed={n: (float(getattr(start, n)), why) for n, why in FIXED_PARAMETERS.items()})
