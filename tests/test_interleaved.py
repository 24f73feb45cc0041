"""The interleaved two-input estimator against the rig model's exact FRFs, Monte Carlo and its
JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.frf_io import load_frf
from analysis.interleaved import InterleavedPeriodicAccumulator, solve_interleaved
from analysis.multisine import interleave, multisine_lines, synthesize
from sim_hw.model.exact import exact_frfs
from tests.conftest import FS_HZ

N = int(10 * FS_HZ)
BAND, _ = multisine_lines(N, FS_HZ, (0.5, 7.5), "all")
L2, L1 = interleave(BAND)  # input 2 (the seat) has the band's ends, input 1 a line beyond
LINES = np.union1d(L1, L2)
F_HZ = LINES / 10.0
TRUTH = exact_frfs(F_HZ)
H1, H2 = TRUTH["h_fdft"], TRUTH["h_bdft"]
IN_BAND = np.isin(LINES, BAND)


def _spectra(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Input spectra on every line: each input's own lines at unit level, and what the
    coupling gives on the other's (input 1 large there, input 2 small)."""
    phase = np.exp(2j * np.pi * rng.random((2, LINES.size)))
    first = np.isin(LINES, L1)
    u1 = np.where(first, 1.0, 0.6) * phase[0]
    u2 = np.where(first, 0.01, 1.0) * phase[1]
    return u1, u2


def _run(periods: int, rng: np.random.Generator, *, noise: float = 0.0,
         transient_periods: int = 0) -> InterleavedPeriodicAccumulator:
    u1, u2 = _spectra(np.random.default_rng(5))
    y = H1 * u1 + H2 * u2
    x = np.array([synthesize(N, LINES, s) for s in (u1, u2, y)])
    acc = InterleavedPeriodicAccumulator(FS_HZ, 10.0, L1, L2, report_lines=BAND)
    for p in range(periods):
        data = x + noise * np.array([0.02, 0.02, 0.002])[:, None] * rng.standard_normal(x.shape)
        if p < transient_periods:
            data[2] *= 1.5  # the response still settling
        for chunk in np.array_split(np.arange(N), 3):
            acc.add(*data[:, chunk])
    return acc


def _db(ratio: np.ndarray) -> float:
    return float(np.max(np.abs(20 * np.log10(np.abs(ratio)))))


def test_every_line_of_the_band_lies_between_two_of_each_inputs_lines():
    assert L2[0] == BAND[0] and L2[-1] == BAND[-1] and L2.size == 36  # 0.5, 0.7 … 7.5 Hz
    assert L1[0] == BAND[0] - 1 and L1[-1] == BAND[-1] + 1 and L1.size == 37  # 0.4 … 7.6 Hz
    assert np.array_equal(LINES[1:-1], BAND)


def test_noise_free_spectra_give_both_frfs_on_every_line():
    u1, u2 = _spectra(np.random.default_rng(1))
    y = H1 * u1 + H2 * u2
    first = np.isin(LINES, L1)
    h1, h2 = solve_interleaved(u1, u2, y, first, F_HZ)
    assert _db(h1 / H1) < 1e-3 and _db(h2 / H2) < 1e-3
    assert np.max(np.abs(np.degrees(np.angle(h2 / H2)))) < 1e-2
    # the coupling matters: the seat's lines without the stinger's part are far off
    assert _db((y / u2)[~first] / H2[~first]) > 1.0


def test_the_accumulator_discards_the_settling_periods_and_marks_the_interpolated_lines():
    acc = _run(6, np.random.default_rng(2), transient_periods=2)
    f1, f2 = acc.result()
    assert f1.n_averages == 4 and f1.periods_discarded == 2 and acc.n_averages == 4
    assert np.array_equal(f1.freq_hz, BAND / 10.0)
    assert _db(f1.hv / H1[IN_BAND]) < 1e-3 and _db(f2.hv / H2[IN_BAND]) < 1e-3
    assert np.array_equal(f1.interpolated, np.isin(BAND, L2))
    assert np.array_equal(f2.interpolated, np.isin(BAND, L1))
    assert f1.estimator == "mimo-interleaved" and not f1.ill_conditioned.any()


def test_bounds_cover_both_frfs_95_percent_of_the_time():
    rng = np.random.default_rng(3)
    inside = []
    for _ in range(40):
        f1, f2 = _run(5, rng, noise=1.0).result()
        inside += [np.abs(f1.hv - H1[IN_BAND]) <= f1.ci95_radius(),
                   np.abs(f2.hv - H2[IN_BAND]) <= f2.ci95_radius()]
    assert 0.92 <= np.mean(inside) <= 0.99, np.mean(inside)


def test_json_round_trip():
    f1, f2 = _run(4, np.random.default_rng(4), noise=1.0).result()
    for frf in (f1, f2):
        back = load_frf(frf.to_json())
        assert back.estimator == "mimo-interleaved" and back.n_averages == 4
        assert np.allclose(back.hv, frf.hv) and np.allclose(back.ci95_radius(), frf.ci95_radius())
        assert np.array_equal(back.interpolated, frf.interpolated)
    doc = json.loads(f1.to_json())
    del doc["h_mean"]
    with pytest.raises(ValueError, match="h_mean"):
        load_frf(json.dumps(doc))


def test_bad_line_sets_and_an_early_result_are_refused():
    with pytest.raises(ValueError, match="at least 8 lines"):
        interleave(LINES[:7])
    with pytest.raises(ValueError, match="lines of its own"):
        InterleavedPeriodicAccumulator(FS_HZ, 10.0, L1, L1)
    with pytest.raises(ValueError, match="between each input's first and last"):
        InterleavedPeriodicAccumulator(FS_HZ, 10.0, L1, L2, report_lines=LINES)
    with pytest.raises(ValueError, match="starts too low"):
        interleave(np.arange(1, 20))
    with pytest.raises(ValueError, match="no whole period"):
        InterleavedPeriodicAccumulator(FS_HZ, 10.0, L1, L2).result()
