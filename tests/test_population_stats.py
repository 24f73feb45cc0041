"""Summaries across subjects: phase about the median, Wilks' coverage, Bland–Altman."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.population_stats import min_max_confidence, phase_about_median_deg, repeatability


def test_phase_is_unwrapped_about_the_median_and_reads_near_180_as_plus_180():
    f = np.linspace(0.5, 7.5, 50)
    base = np.pi - 0.3 * f / 7.5  # from 180° down to 163°
    offsets = np.array([-0.02, 0.01, 0.03])  # one subject starts just past +180°: −179.4°
    h = np.exp(1j * (base[None, :] + offsets[:, None] + np.array([0.05, 0, 0])[:, None]))
    deg = phase_about_median_deg(h)
    expected = np.degrees(base[None, :] + offsets[:, None] + np.array([0.05, 0, 0])[:, None])
    np.testing.assert_allclose(deg, expected, atol=1e-9)
    assert np.all(np.abs(deg - np.median(deg, axis=0)) <= 180)


def test_wilks_and_repeatability_against_closed_forms():
    assert min_max_confidence(46) >= 0.95 > min_max_confidence(45)
    rng = np.random.default_rng(2)
    s_w = 0.7
    x = rng.normal(0, 3, (200, 1)) + rng.normal(0, s_w, (200, 2))  # subjects × sessions
    r = repeatability(x)
    assert r.dof == 200 and r.coefficient == pytest.approx(1.96 * np.sqrt(2) * r.s_w)
    assert r.ci95[0] < 2.77 * s_w < r.ci95[1]
    with pytest.raises(ValueError, match="two sessions"):
        repeatability(x[:, :1])


def test_the_repeatability_interval_holds_the_truth_95_percent_of_the_time():
    """1 000 simulated studies of 30 subjects × 2 sessions with a known within-subject
    spread: the 95 % interval of the repeatability coefficient holds its true value
    1.96·√2·s_w in 93–97 % of them (binomial: 95 % ± 2 s.d.)."""
    rng = np.random.default_rng(11)
    s_w, n_subjects, n = 0.7, 30, 1000
    truth = 1.96 * np.sqrt(2) * s_w
    inside = 0
    for _ in range(n):
        x = rng.normal(0, 3, (n_subjects, 1)) + rng.normal(0, s_w, (n_subjects, 2))
        lo, hi = repeatability(x).ci95
        inside += lo <= truth <= hi
    assert 0.93 <= inside / n <= 0.97, inside / n
