"""Lever prediction (science.md §7) against the simulated rig's exact model, its two routes,
its first-order errors against Monte Carlo, and the impedance fit of a CD measurement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.lever import LeverParams
from analysis.line_errors import LineErrors, complex_jacobian, propagate
from analysis.prediction import (LeverChange, fit_impedance, monte_carlo, predict,
                                 predict_via_decomposition)
from sim_hw.model.exact import exact_frfs
from sim_hw.model.params import RigPhysics

F = np.arange(0.5, 7.55, 0.1)
OLD = LeverParams()


def redesign(*, j=1.0, c=1.0, k=1.0, ds=0.0) -> LeverParams:
    """The default lever with its pivot inertia ×j, damping ×c, net stiffness ×k and static
    moment +ds (kg m), each alone: mass moved so that S changes, J and K kept by j_cg and k_ℓ."""
    mass = OLD.mass_kg + ds / OLD.x_cg_m
    s = mass * OLD.x_cg_m
    j_pivot = OLD.j_pivot_kgm2 * j
    k_net = OLD.k_net_nm_per_rad * k
    return OLD.model_copy(update={
        "mass_kg": mass, "j_cg_kgm2": j_pivot - mass * OLD.x_cg_m**2,
        "damping_nms_per_rad": OLD.damping_nms_per_rad * c,
        "k_lever_nm_per_rad": k_net + s * OLD.g_m_s2 * math.sin(OLD.theta0_rad)})


REDESIGNS = {"J x1.5": dict(j=1.5), "c x3": dict(c=3.0), "K x0.7": dict(k=0.7),
             "S +0.2": dict(ds=0.2), "all four": dict(j=1.5, c=3.0, k=0.7, ds=0.2)}


@pytest.mark.parametrize("name", REDESIGNS)
def test_exact_frfs_of_the_old_lever_predict_those_of_the_new(name):
    new = redesign(**REDESIGNS[name])
    old_x, new_x = exact_frfs(F, RigPhysics(lever=OLD)), exact_frfs(F, RigPhysics(lever=new))
    change = LeverChange.between(OLD, new)
    p = predict(old_x["h_bdft"], old_x["h_fdft"], change, F)
    np.testing.assert_allclose(p.h_bdft.hv, new_x["h_bdft"], rtol=1e-9)
    np.testing.assert_allclose(p.h_fdft.hv, new_x["h_fdft"], rtol=1e-9)
    # through the decomposition: the same numbers to 1e-12
    q = predict_via_decomposition(old_x["h_cd"], old_x["h_fdft"], old_x["h_b2fol"], OLD,
                                  change, F)
    np.testing.assert_allclose(q.h_bdft.hv, p.h_bdft.hv, rtol=1e-12)
    np.testing.assert_allclose(q.h_fdft.hv, p.h_fdft.hv, rtol=1e-12)
    assert np.all(p.kappa > 0) and p.kappa.shape == F.shape


def test_a_change_of_posture_or_an_unstable_lever_is_refused():
    with pytest.raises(ValueError, match="θ0"):
        LeverChange.between(OLD, OLD.model_copy(update={"theta0_deg": 25.0}))
    with pytest.raises(ValueError, match="lever length"):
        LeverChange.between(OLD, OLD.model_copy(update={"length_m": 0.6}))
    with pytest.raises(ValueError, match="statically unstable"):
        LeverChange(d_stiffness_nm=-2 * OLD.k_net_nm_per_rad).check_stable(OLD)


def _noisy(h, rel, dof, rng):
    """An estimate of ``h``: ``h`` plus a draw of a circular complex Gaussian error of total
    variance (rel·|h|)² per line, with that variance and ``dof``."""
    var = (rel * np.abs(h)) ** 2
    error = np.sqrt(var / 2) * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape))
    assert np.all(error != 0)
    return LineErrors.circular(h + error, var, dof)


def test_first_order_matches_monte_carlo_where_kappa_is_small():
    rng = np.random.default_rng(3)
    new = redesign(j=1.5, c=3.0, k=0.7, ds=0.2)
    old_x = exact_frfs(F, RigPhysics(lever=OLD))
    g0, f0 = _noisy(old_x["h_bdft"], 0.02, 118.0, rng), _noisy(old_x["h_fdft"], 0.02, 118.0, rng)
    change = LeverChange.between(OLD, new)
    p = predict(g0, f0, change, F)
    mc = monte_carlo(g0, f0, change, F, n=10_000, seed=1)
    calm = p.kappa < 10
    assert calm.sum() > 50
    for name in ("h_bdft", "h_fdft"):
        first = getattr(p, name).ci95_radius()
        ratio = mc[name].radius95[calm] / first[calm]
        assert np.all(np.abs(ratio - 1) < 0.10), (name, ratio.min(), ratio.max())


def test_a_holomorphic_map_keeps_a_circular_error_circular():
    d = np.array([2 + 1j, -0.5j])
    x = LineErrors.circular(np.ones(2, complex), np.array([1.0, 4.0]), 20.0)
    cov, dof = propagate([d], [x])
    np.testing.assert_allclose(cov, 0.5 * (np.abs(d) ** 2 * x.variance)[:, None, None]
                               * np.eye(2), rtol=1e-12)
    assert np.allclose(dof, 20.0)
    j = complex_jacobian(d)
    v = np.array([0.3, -0.7])
    np.testing.assert_allclose(j[0] @ v, [(d[0] * (0.3 - 0.7j)).real, (d[0] * (0.3 - 0.7j)).imag])


def test_the_impedance_fit_recovers_the_lever_and_its_errors_cover_it():
    rng = np.random.default_rng(5)
    h = OLD.h_cd(F)
    hits = 0
    for _ in range(200):
        e = 0.01 * np.abs(h) * (rng.standard_normal(F.size) + 1j * rng.standard_normal(F.size))
        x = LineErrors.circular(h + e / math.sqrt(2), (0.01 * np.abs(h)) ** 2, np.inf)
        theta, cov = fit_impedance(x, F)
        truth = np.array([OLD.j_pivot_kgm2, OLD.damping_nms_per_rad, OLD.k_net_nm_per_rad])
        z = (theta - truth) / np.sqrt(np.diag(cov))
        hits += bool(np.all(np.abs(z) < 2.39))  # 95 % for three (Šidák)
    assert 180 <= hits <= 200
