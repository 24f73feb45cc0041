"""Lever model: derived quantities of science.md §3 and the free-lever FRF."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from analysis.lever import LeverParams


def _sig4(x: float) -> float:
    return float(f"{x:.4g}")


def test_derived_values_match_science_doc():
    lever = LeverParams()
    assert _sig4(lever.j_pivot_kgm2) == 0.4787
    assert _sig4(lever.s_kgm) == 1.208
    assert lever.s_kgm == pytest.approx(1.2083, abs=5e-5)
    assert lever.k_spring_nm_per_rad == pytest.approx(6.338, abs=5e-4)
    assert _sig4(lever.k_gravity_nm_per_rad) == 4.439
    assert _sig4(lever.k_net_nm_per_rad) == 1.899
    assert _sig4(lever.natural_freq_hz) == 0.317
    assert _sig4(lever.h_cdft) == -1.120
    assert lever.h_cdft == pytest.approx(-1.1203, abs=5e-5)
    assert lever.damping_ratio == pytest.approx(0.05, abs=0.005)


def test_h_cd_in_band():
    lever = LeverParams()
    h = lever.h_cd([0.5, 7.5])
    assert abs(h[0]) == pytest.approx(0.352, abs=5e-4)
    assert np.degrees(np.angle(h[0])) == pytest.approx(-174.0, abs=0.5)
    # well above the mode it falls as 1/(J ω²)
    assert abs(h[1]) == pytest.approx(1 / (lever.j_pivot_kgm2 * (2 * np.pi * 7.5) ** 2), rel=0.01)
    # static compliance is 1/K
    assert lever.h_cd(0.0).real == pytest.approx(1 / lever.k_net_nm_per_rad)


def test_free_lever_bdft_is_cd_times_cdft():
    lever = LeverParams()
    f = np.linspace(0.5, 7.5, 71)
    np.testing.assert_allclose(lever.h_bdft_free(f), lever.h_cd(f) * -1.1203, rtol=1e-4)


def test_spring_stiffness_override_and_validation():
    lever = LeverParams(k_lever_nm_per_rad=8.0)
    assert lever.k_net_nm_per_rad == pytest.approx(8.0 - 4.4390, abs=1e-3)
    with pytest.raises(ValidationError, match="fall over"):
        LeverParams(k_lever_nm_per_rad=4.0)
    with pytest.raises(ValidationError, match="mass_kg"):
        LeverParams(mass_kg=-1.0)
    with pytest.raises(ValidationError, match="extra"):
        LeverParams(masss_kg=3.0)
    assert LeverParams(theta0_deg=0.0).k_gravity_nm_per_rad == 0.0
    assert math.isclose(LeverParams(theta0_deg=0.0).h_cdft, -LeverParams().s_kgm)
