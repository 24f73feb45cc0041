"""The two-input periodic estimator against exact responses, Monte Carlo and its JSON."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from scipy import signal

from analysis.frf_base import scatter_radius, scatter_radius_any_shape
from analysis.frf_io import load_frf
from analysis.mimo import MimoFRF, TwoInputPeriodicAccumulator
from analysis.multisine import low_crest_phases, multisine_lines, synthesize
from tests.conftest import FS_HZ

N = int(10 * FS_HZ)
E = 3  # periods per experiment block, the first discarded


@functools.lru_cache
def _design():
    lines, _ = multisine_lines(N, FS_HZ, (0.5, 7.5), "all")
    x1 = synthesize(N, lines, np.exp(1j * low_crest_phases(N, lines, np.ones(lines.size))))
    x2 = synthesize(N, lines, np.exp(2j * np.pi * np.random.default_rng(9).random(lines.size)))
    return lines, x1, x2


def _run(blocks, rng=None, *, u_noise=0.0, y_noise=0.0, skip_periods=0):
    lines, x1, x2 = _design()
    u1 = np.tile(x1, E * blocks)
    u2 = np.concatenate([np.tile(x2 * (1 if b % 2 == 0 else -1), E) for b in range(blocks)])
    b1, a1 = signal.butter(2, [1.0, 3.0], btype="bandpass", fs=FS_HZ)
    b2, a2 = signal.butter(2, 2.5, fs=FS_HZ)
    y = signal.lfilter(b1, a1, u1) + signal.lfilter(b2, a2, u2)  # from rest: transients
    _, h1 = signal.freqz(b1, a1, worN=lines / 10.0, fs=FS_HZ)
    _, h2 = signal.freqz(b2, a2, worN=lines / 10.0, fs=FS_HZ)
    if rng is not None:
        u1 = u1 + u_noise * rng.standard_normal(u1.size)
        y = y + y_noise * rng.standard_normal(y.size)
    acc = TwoInputPeriodicAccumulator(FS_HZ, 10.0, lines, block_periods=E,
                                      first_period=skip_periods)
    start = skip_periods * N
    for chunk in np.array_split(np.arange(start, u1.size), 5):
        acc.add(u1[chunk], u2[chunk], y[chunk])
    return acc, h1, h2


def test_noise_free_response_gives_both_frfs_exactly():
    acc, h1, h2 = _run(6)
    f1, f2 = acc.result()
    assert f1.n_averages == 3 and f1.periods_discarded == 6
    assert np.max(np.abs(f1.hv / h1 - 1)) < 1e-6 and np.max(np.abs(f2.hv / h2 - 1)) < 1e-6
    assert np.allclose(f1.condition, 1.0, atol=1e-3)  # equal amplitudes: a Hadamard matrix
    assert not f1.ill_conditioned.any()


def test_blocks_before_the_first_period_fed_are_not_used():
    acc, h1, _ = _run(7, skip_periods=4)  # starts inside block 1: pairs from block 2 on
    f1, _ = acc.result()
    assert f1.n_averages == 2 and np.max(np.abs(f1.hv / h1 - 1)) < 1e-6
    early = TwoInputPeriodicAccumulator(FS_HZ, 10.0, _design()[0], block_periods=E)
    with pytest.raises(ValueError, match="no complete pair"):
        early.result()


def test_bounds_cover_both_frfs_95_percent_of_the_time():
    rng = np.random.default_rng(3)
    inside = []
    for _ in range(30):
        acc, h1, h2 = _run(8, rng, u_noise=0.02, y_noise=0.01)
        f1, f2 = acc.result()
        inside += [np.abs(f1.hv - h1) <= f1.ci95_radius(), np.abs(f2.hv - h2) <= f2.ci95_radius()]
    assert 0.92 <= np.mean(inside) <= 0.98, np.mean(inside)


def test_json_round_trip():
    acc, _, _ = _run(6, np.random.default_rng(4), y_noise=0.01)
    f1, f2 = acc.result()
    doc = json.loads(f2.to_json())
    assert doc["estimator"] == "mimo-periodic" and doc["ill_conditioned_hz"] == []
    back = load_frf(f2.to_json())
    assert isinstance(back, MimoFRF)
    assert np.allclose(back.hv, f2.hv) and np.allclose(back.ci95_radius(), f2.ci95_radius())
    with pytest.raises(ValueError, match="h_pairs"):
        load_frf(json.dumps({**doc, "condition": [1.0]}))


@pytest.mark.parametrize("shape, circular_alone", [("circular", (0.94, 0.96)),
                                                   ("elongated", (0.85, 0.92))])
def test_the_scatter_bound_covers_95_percent_whatever_the_shape(shape, circular_alone):
    """4 pairs per trial, 20 000 trials: a circular scatter is covered as by the circular
    bound; one elongated along a line (a gain error) is covered ≥ 94 %, where the circular
    bound alone covers 85–92 %."""
    rng = np.random.default_rng(3)
    n, trials = 4, 20_000
    noise = rng.standard_normal((n, trials)) + (1j * rng.standard_normal((n, trials))
                                                if shape == "circular" else 0.0)
    h = (1.0 + 0.5j) * (1.0 + 0.1 * noise)  # truth 1 + 0.5j
    err = np.abs(h.mean(axis=0) - (1.0 + 0.5j))
    var = np.sum(np.abs(h - h.mean(axis=0)) ** 2, axis=0) / (n - 1) / n
    covered = np.mean(err <= scatter_radius_any_shape(h))
    circle = np.mean(err <= scatter_radius(var, n))
    assert circular_alone[0] <= circle <= circular_alone[1]
    assert 0.94 <= covered <= (0.995 if shape == "circular" else 0.97)
