"""Decomposition (eq. 2 and eq. 4) on exact model FRFs, its sign convention, and compare()."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.decomposition import compare, decompose
from analysis.frf import estimate
from analysis.lever import LeverParams

FREQ_HZ = np.round(np.arange(0.5, 7.51, 0.1), 10)


def pilot_model_frfs(freq_hz, *, lever=LeverParams(), m_t=30.0, f_spine=5.5, zeta_spine=0.33,
                     m_a=1.9, k_a=300.0, b_a=20.0, k_p=100.0, k_v=5.0, tau=0.03):
    """Exact FRFs of a lever held by a torso-plus-arm pilot with a delayed reflex (science §5).

    Solved here directly from the coupled equations of motion, independently of the
    decomposition formulas, so that eq. 2 and eq. 4 are checked, not assumed.
    """
    s = 2j * np.pi * np.asarray(freq_hz)
    le = lever.length_m * np.cos(lever.theta0_rad)
    k_t = m_t * (2 * np.pi * f_spine) ** 2
    c_t = 2 * zeta_spine * np.sqrt(k_t * m_t)
    z_arm = k_a + b_a * s + (k_p + k_v * s) * np.exp(-s * tau) / (1 + 0.03 * s)
    j, c, k = lever.j_pivot_kgm2, lever.damping_nms_per_rad, lever.k_net_nm_per_rad
    sc0 = lever.s_kgm * np.cos(lever.theta0_rad)

    def solve(a, t, locked):
        # unknowns u (torso), θ (lever): M @ [u, θ] = rhs per frequency
        p = m_t * s**2 + c_t * s + k_t + z_arm
        q = (j + m_a * le**2) * s**2 + c * s + k + le**2 * z_arm
        if locked:
            u = -m_t * a / p
            theta = np.zeros_like(u)
        else:
            det = p * q - (le * z_arm) ** 2
            r1 = -m_t * a
            r2 = -(sc0 + m_a * le) * a + t
            u = (r1 * q + le * z_arm * r2) / det
            theta = (p * r2 + le * z_arm * r1) / det
        # torque of the pilot (arm force plus hand inertia) on the lever, +θ sense
        t_pilot = -le * (m_a * (le * s**2 * theta + a) + z_arm * (le * theta - u))
        return theta, t_pilot

    ones = np.ones_like(s)
    theta_fdft, t_pilot_fdft = solve(0 * ones, ones, locked=False)
    _, t_b2fol = solve(ones, 0 * ones, locked=True)
    theta_bdft, _ = solve(ones, 0 * ones, locked=False)
    theta_cd = lever.h_cd(freq_hz)
    return {
        "h_cd": theta_cd,
        "h_fdft": theta_fdft,
        "h_b2fol": t_b2fol,
        "h_bdft": theta_bdft,
        # admittance: θ per unit pilot torque with the seat still
        "h_adm": theta_fdft / t_pilot_fdft,
        "h_cdft": lever.h_cdft,
    }


@pytest.mark.parametrize("task", [dict(), dict(k_a=1000, b_a=40, k_p=600, k_v=15),
                                  dict(k_a=120, b_a=12, k_p=0, k_v=0)])
def test_reconstruction_equals_direct_bdft(task):
    m = pilot_model_frfs(FREQ_HZ, **task)
    d = decompose(m["h_cd"], m["h_fdft"], m["h_b2fol"], m["h_cdft"], freq_hz=FREQ_HZ)
    np.testing.assert_allclose(d.h_bdft, m["h_bdft"], rtol=1e-9)
    np.testing.assert_allclose(d.h_adm, m["h_adm"], rtol=1e-9)
    # sign convention of science §1: H_ADM is negative-real at low frequency
    assert d.h_adm[0].real < 0 and abs(d.h_adm[0].imag) < abs(d.h_adm[0].real)
    cmp = compare(m["h_bdft"], d.h_bdft, FREQ_HZ)
    assert cmp.bands["0.5-7.5 Hz"].max_abs_mag_db < 1e-7
    assert cmp.bands["0.5-7.5 Hz"].max_abs_phase_deg < 1e-6


def test_positive_compliance_admittance_fails():
    """A positive-compliance H_ADM used with eq. 4's minus sign is several hundred % off."""
    m = pilot_model_frfs(FREQ_HZ)
    wrong_adm = -m["h_adm"]
    h_fdft_wrong = wrong_adm * m["h_cd"] / (wrong_adm - m["h_cd"])
    rel = np.abs(h_fdft_wrong / m["h_fdft"] - 1)
    assert np.max(rel) > 2.0
    h_fdft_right = m["h_adm"] * m["h_cd"] / (m["h_adm"] - m["h_cd"])
    np.testing.assert_allclose(h_fdft_right, m["h_fdft"], rtol=1e-9)


def test_decompose_accepts_frf_estimates_and_checks_grids(rng):
    x = rng.standard_normal(5120 * 2)
    y = np.convolve(x, [0.5, 0.2], mode="same")
    frf = estimate(x, y, 512.0)
    d = decompose(frf, frf, frf, -1.12)
    np.testing.assert_array_equal(d.freq_hz, frf.freq_hz)
    other = estimate(x, y, 512.0, band_hz=(0.5, 7.0))
    with pytest.raises(ValueError, match="h_fdft: frequency grid does not match"):
        decompose(frf, other, frf, -1.12)
    shifted = estimate(x, y, 512.0, band_hz=(0.6, 7.6))
    with pytest.raises(ValueError, match="grid does not match"):
        decompose(frf, shifted, frf, -1.12)
    with pytest.raises(ValueError, match="different grids"):
        decompose(np.ones(71), np.ones(70), np.ones(71), -1.0)
    with pytest.raises(ValueError, match="freq_hz has 70 lines"):
        decompose(np.ones(71), np.ones(71), np.ones(71), -1.0, freq_hz=FREQ_HZ[:70])


def test_compare_reports_errors_per_band_and_flags_low_coherence():
    direct = np.exp(-1j * FREQ_HZ)
    reconstructed = direct * 1.1 * np.exp(1j * np.radians(np.where(FREQ_HZ > 4.0, 10.0, -5.0)))
    coherence = np.where(np.isclose(FREQ_HZ, 2.0), 0.2, 0.9)
    cmp = compare(direct, reconstructed, FREQ_HZ, coherence)
    np.testing.assert_allclose(cmp.mag_err_db, 20 * np.log10(1.1))
    low, high, whole = (cmp.bands[k] for k in ("0.5-4 Hz", "4-7.5 Hz", "0.5-7.5 Hz"))
    assert low.max_abs_phase_deg == pytest.approx(5.0)
    assert high.max_abs_phase_deg == pytest.approx(10.0)
    assert high.rms_mag_db == pytest.approx(0.8279, abs=1e-4)
    assert (low.n_lines, low.n_flagged) == (36, 1)
    assert not cmp.valid[np.isclose(FREQ_HZ, 2.0)][0]
    assert whole.n_lines == 71
    with pytest.raises(ValueError, match="coherence has 3 lines"):
        compare(direct, reconstructed, FREQ_HZ, [1, 1, 1])
    # a band with no valid line reports NaN
    none_valid = compare(direct, reconstructed, FREQ_HZ, np.zeros(71))
    assert np.isnan(none_valid.bands["0.5-7.5 Hz"].rms_mag_db)
