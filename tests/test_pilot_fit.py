"""The pilot-model fit: known parameters found back from noisy FRFs, inside their 95 %
intervals as often as a 95 % interval should be, and a fit the solver did not finish is not
called converged."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.band import DEFAULT_BAND_HZ
from analysis.lever import LeverParams
from analysis.pilot_fit import FIT_PARAMETERS, fit_pilot
from analysis.pilot_model import PilotParams, PilotTask, h_adm, h_b2fol

F_HZ = np.arange(DEFAULT_BAND_HZ[0], DEFAULT_BAND_HZ[1] + 1e-9, 0.2)
NOISE_REL = 0.03  # each line's complex standard deviation, relative to |H|


def _noisy(h: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``h`` with circular complex Gaussian noise of variance (NOISE_REL·|H|)² per line."""
    var = (NOISE_REL * np.abs(h)) ** 2
    noise = rng.normal(size=h.size) + 1j * rng.normal(size=h.size)
    return h + np.sqrt(var / 2) * noise, var


def test_the_truth_lies_inside_the_95_percent_intervals_90_to_99_percent_of_the_time():
    arm = LeverParams().grip_arm_m
    truth = PilotParams.reference(task=PilotTask.POSITION)
    adm0, b2fol0 = h_adm(F_HZ, truth, arm), h_b2fol(F_HZ, truth, arm)
    start = truth.scaled({"k_a_n_per_m": 1.3, "b_a_ns_per_m": 0.8, "spine_hz": 1.1,
                          "k_p_n_per_m": 0.7})
    rng = np.random.default_rng(2026)
    inside = {name: 0 for name in FIT_PARAMETERS}
    n = 200
    for _ in range(n):
        (adm, v_adm), (b2, v_b2) = _noisy(adm0, rng), _noisy(b2fol0, rng)
        fit = fit_pilot(F_HZ, adm, v_adm, b2, v_b2, arm, start)
        assert fit.converged, fit.stop
        for name, p in fit.parameters.items():
            inside[name] += p.ci95[0] <= getattr(truth, name) <= p.ci95[1]
    share = {name: k / n for name, k in inside.items()}
    assert all(0.90 <= s <= 0.99 for s in share.values()), share


def test_a_fit_stopped_before_it_is_done_is_not_converged():
    arm = LeverParams().grip_arm_m
    truth = PilotParams.reference(task=PilotTask.RELAX)
    rng = np.random.default_rng(1)
    (adm, v_adm), (b2, v_b2) = (_noisy(h, rng) for h in (h_adm(F_HZ, truth, arm),
                                                         h_b2fol(F_HZ, truth, arm)))
    start = truth.scaled({"k_a_n_per_m": 3.0, "spine_hz": 0.7})
    stalled = fit_pilot(F_HZ, adm, v_adm, b2, v_b2, arm, start, max_iterations=1)
    assert not stalled.converged and "function evaluations" in stalled.stop
    done = fit_pilot(F_HZ, adm, v_adm, b2, v_b2, arm, start)
    assert done.converged
    assert done.parameters["k_a_n_per_m"].value == pytest.approx(truth.k_a_n_per_m, rel=0.1)


def test_the_covariance_is_never_scaled_below_the_estimators_variances():
    """With noise smaller than the variances say (χ²_red ≪ 1), the intervals stay those of
    the variances: scaled by max(χ²_red, 1), as the impedance fit's."""
    arm = LeverParams().grip_arm_m
    truth = PilotParams.reference(task=PilotTask.POSITION)
    adm, b2 = h_adm(F_HZ, truth, arm), h_b2fol(F_HZ, truth, arm)
    var_adm, var_b2 = (NOISE_REL * np.abs(adm)) ** 2, (NOISE_REL * np.abs(b2)) ** 2
    exact = fit_pilot(F_HZ, adm, var_adm, b2, var_b2, arm, truth)  # no noise at all
    rng = np.random.default_rng(3)
    (n_adm, _), (n_b2, _) = _noisy(adm, rng), _noisy(b2, rng)
    noisy = fit_pilot(F_HZ, n_adm, var_adm, n_b2, var_b2, arm, truth)
    assert exact.chi2_reduced < 1e-6 and 0.5 < noisy.chi2_reduced < 2.0
    ratio = np.diag(exact.covariance) / np.diag(noisy.covariance)
    np.testing.assert_allclose(ratio, 1.0 / max(noisy.chi2_reduced, 1.0), rtol=0.1)
