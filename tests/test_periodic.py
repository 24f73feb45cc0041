"""Multisine design and the periodic estimator against exact responses and Monte Carlo."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from scipy import signal

from analysis.frf_base import within_precision
from analysis.frf_io import load_frf
from analysis.multisine import (
    band_lines,
    crest_factor,
    low_crest_phases,
    multisine_lines,
    synthesize,
)
from analysis.periodic import PeriodicAccumulator, PeriodicFRF, steady_start
from tests.conftest import FS_HZ, second_order_ba

N = int(10 * FS_HZ)  # 10 s periods: 0.1 Hz lines
BAND = (0.5, 7.5)


@pytest.mark.parametrize("lines, count", [("all", 71), ("random-odd", 27)])
def test_optimised_phases_give_a_crest_factor_below_1_6(lines, count):
    excited, _ = multisine_lines(N, FS_HZ, BAND, lines)
    assert excited.size == count
    kk = np.arange(1, excited.size + 1)
    schroeder = synthesize(N, excited, np.exp(-1j * np.pi * kk * (kk - 1) / excited.size))
    optimised = synthesize(N, excited, np.exp(1j * low_crest_phases(N, excited,
                                                                    np.ones(excited.size))))
    assert crest_factor(optimised) <= 1.55 < crest_factor(schroeder)
    # the amplitudes are exactly the ones asked for
    spec = np.fft.rfft(optimised) * 2 / N
    assert np.allclose(np.abs(spec[excited]), 1.0, atol=1e-9)
    assert np.max(np.abs(np.delete(spec, excited))) < 1e-9


def test_random_odd_leaves_one_odd_line_out_of_every_group_and_is_repeatable():
    excited, unexcited = multisine_lines(N, FS_HZ, BAND, "random-odd")
    band = band_lines(N, FS_HZ, BAND)
    assert np.all(excited % 2 == 1)
    assert np.array_equal(np.union1d(excited, unexcited), band)
    odd = band[band % 2 == 1]
    for start in range(0, odd.size - odd.size % 4, 4):
        assert np.isin(odd[start:start + 4], excited).sum() == 3
    again, _ = multisine_lines(N, FS_HZ, BAND, "random-odd")
    assert np.array_equal(excited, again)
    with pytest.raises(ValueError, match="line set"):
        multisine_lines(N, FS_HZ, BAND, "odd")


@functools.lru_cache
def _one_period(lines):
    excited, unexcited = multisine_lines(N, FS_HZ, BAND, lines)
    phases = low_crest_phases(N, excited, np.ones(excited.size))
    return excited, unexcited, synthesize(N, excited, np.exp(1j * phases))


def _periodic_run(rng, periods, *, x_noise, y_noise, lines="all", nonlinear=0.0):
    excited, unexcited, x1 = _one_period(lines)
    b, a = second_order_ba(3.0, 0.2)
    x = np.tile(x1, periods)
    y = signal.lfilter(b, a, x)  # from rest: the first period holds a transient
    y = y + nonlinear * y**3
    acc = PeriodicAccumulator(FS_HZ, 10.0, excited, unexcited)
    for chunk in np.array_split(np.arange(x.size), 7):  # blocks of any length
        acc.add(x[chunk] + x_noise * rng.standard_normal(chunk.size),
                y[chunk] + y_noise * rng.standard_normal(chunk.size))
    _, exact = signal.freqz(b, a, worN=excited / 10.0, fs=FS_HZ)
    return acc, exact


def test_periodic_frf_is_exact_without_noise_and_discards_the_transient():
    acc, exact = _periodic_run(np.random.default_rng(0), 6, x_noise=0.0, y_noise=0.0)
    frf = acc.result()
    assert frf.periods_discarded >= 1 and frf.n_averages == 6 - frf.periods_discarded
    assert np.max(np.abs(frf.hv / exact - 1)) < 1e-6


def test_bounds_cover_the_exact_frf_95_percent_of_the_time_and_match_the_scatter():
    rng = np.random.default_rng(1)
    inside, estimates, predicted = [], [], []
    for _ in range(60):
        acc, exact = _periodic_run(rng, 8, x_noise=0.05, y_noise=0.01)
        frf = acc.result()
        inside.append(np.abs(frf.hv - exact) <= frf.ci95_radius())
        estimates.append(frf.hv)
        predicted.append(frf.variance)
    coverage = np.mean(inside)
    assert 0.92 <= coverage <= 0.98, coverage
    # σ²_Ĝ from the period scatter against the Monte-Carlo variance of Ĝ, line by line
    empirical = np.var(np.array(estimates), axis=0)
    ratio = np.median(np.array(predicted), axis=0) / empirical
    assert 0.7 <= np.median(ratio) <= 1.3, np.median(ratio)


def test_distortion_on_unexcited_lines_rises_with_a_cubic_nonlinearity():
    rng = np.random.default_rng(2)
    linear, _ = _periodic_run(rng, 5, x_noise=0.0, y_noise=1e-4, lines="random-odd")
    cubic, _ = _periodic_run(rng, 5, x_noise=0.0, y_noise=1e-4, lines="random-odd",
                             nonlinear=0.5)
    lin, nl = linear.result(), cubic.result()
    assert nl.distortion_level_db > lin.distortion_level_db + 20
    assert nl.distortion_freq_hz.size == 44 and nl.distortion_db.shape == (44,)
    all_lines, _ = _periodic_run(rng, 3, x_noise=0.0, y_noise=1e-4)
    assert all_lines.result().distortion_level_db is None


def test_steady_start_keeps_noise_only_periods_and_cuts_a_decaying_transient():
    rng = np.random.default_rng(3)
    steady = np.ones((8, 5)) + 0.01 * rng.standard_normal((8, 5))
    assert steady_start(steady) == 0
    decaying = steady + 2.0 * np.exp(-np.arange(8))[:, None]
    assert steady_start(decaying) >= 2


def test_json_round_trip_and_precision_check():
    acc, _ = _periodic_run(np.random.default_rng(4), 6, x_noise=0.01, y_noise=0.01,
                           lines="random-odd")
    frf = acc.result()
    doc = json.loads(frf.to_json())
    assert doc["estimator"] == "periodic" and doc["periods_discarded"] == frf.periods_discarded
    back = load_frf(json.dumps(doc))
    assert isinstance(back, PeriodicFRF)
    assert np.allclose(back.hv, frf.hv) and np.allclose(back.ci95_radius(), frf.ci95_radius())
    assert np.allclose(back.distortion_db, frf.distortion_db)
    gain = np.abs(frf.hv)
    lo, hi = frf.gain_ci95
    worst_db = float(np.max(np.maximum(20 * np.log10(hi / gain), 20 * np.log10(gain / lo))))
    assert within_precision(frf, worst_db * 1.01)
    assert not within_precision(frf, worst_db * 0.99)
    with pytest.raises(ValueError, match="unknown estimator"):
        load_frf(json.dumps({**doc, "estimator": "magic"}))
    with pytest.raises(ValueError, match="'x_mean' has"):
        load_frf(json.dumps({**doc, "x_mean": {"re": [1.0], "im": [0.0]}}))
