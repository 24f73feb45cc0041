"""Welch FRF estimators: agreement with scipy, streaming, biases, confidence bounds, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from analysis.frf import (
    WelchAccumulator,
    effective_averages,
    estimate,
    goodman_radius,
    periodic_window,
)
from analysis.frf_base import Channel
from analysis.frf_io import load_frf
from tests.conftest import FS_HZ, exact_response, second_order_ba


def _system_data(rng, n, *, in_noise=0.0, out_noise=0.0, f0=3.0, zeta=0.2):
    b, a = second_order_ba(f0, zeta)
    u = rng.standard_normal(n + 2048)
    y = signal.lfilter(b, a, u)[2048:]
    u = u[2048:]
    x_meas = u + in_noise * rng.standard_normal(n)
    y_meas = y + out_noise * rng.standard_normal(n)
    return x_meas, y_meas, (b, a)


def _csd_reference(x, y, fs, nperseg, noverlap, band):
    win = signal.get_window("hann", nperseg)
    kw = dict(fs=fs, window=win, nperseg=nperseg, noverlap=noverlap, detrend="constant")
    f, gxx = signal.csd(x, x, **kw)
    _, gyy = signal.csd(y, y, **kw)
    _, gxy = signal.csd(x, y, **kw)
    sel = (f >= band[0] - 1e-9) & (f <= band[1] + 1e-9)
    return f[sel], gxx[sel].real, gyy[sel].real, gxy[sel]


@pytest.mark.parametrize("overlap", [0.0, 0.5])
def test_estimate_matches_scipy_csd(rng, overlap):
    x, y, _ = _system_data(rng, int(FS_HZ * 10 * 8), out_noise=0.05)
    frf = estimate(x, y, FS_HZ, overlap=overlap)
    f, gxx, gyy, gxy = _csd_reference(x, y, FS_HZ, 5120, int(5120 * overlap), (0.5, 7.5))
    np.testing.assert_allclose(frf.freq_hz, f, rtol=0, atol=1e-12)
    np.testing.assert_allclose(frf.gxx, gxx, rtol=1e-10)
    np.testing.assert_allclose(frf.gyy, gyy, rtol=1e-10)
    np.testing.assert_allclose(frf.gxy, gxy, rtol=1e-10)
    h1, h2 = gxy / gxx, gyy / np.conj(gxy)
    np.testing.assert_allclose(frf.h1, h1, rtol=1e-10)
    np.testing.assert_allclose(frf.h2, h2, rtol=1e-10)
    gamma2 = np.abs(gxy) ** 2 / (gxx * gyy)
    np.testing.assert_allclose(frf.coherence, gamma2, rtol=1e-10)
    np.testing.assert_allclose(frf.hv, h1 / np.sqrt(gamma2), rtol=1e-10)
    assert frf.n_averages == (8 if overlap == 0 else 15)


def test_band_lines_are_the_default_grid(rng):
    x, y, _ = _system_data(rng, 5120)
    frf = estimate(x, y, FS_HZ)
    assert frf.freq_hz.size == 71
    np.testing.assert_allclose(frf.freq_hz, np.round(np.arange(0.5, 7.51, 0.1), 10), atol=1e-12)


def test_several_outputs_equal_separate_estimates(rng):
    x, y1, _ = _system_data(rng, 5120 * 3, out_noise=0.1)
    y2 = np.roll(y1, 7) + 0.2 * rng.standard_normal(y1.size)
    both = estimate(x, np.vstack([y1, y2]), FS_HZ, output=[Channel("a"), Channel("b")])
    one, two = both.split()
    for part, y in ((one, y1), (two, y2)):
        alone = estimate(x, y, FS_HZ)
        np.testing.assert_allclose(part.hv, alone.hv, rtol=1e-12)
        np.testing.assert_allclose(part.coherence, alone.coherence, rtol=1e-12)
    assert [p.output[0].name for p in (one, two)] == ["a", "b"]
    with pytest.raises(ValueError, match="split"):
        both.to_json()


@settings(max_examples=25, deadline=None)
@given(
    blocks=st.lists(st.integers(min_value=1, max_value=4000), min_size=1, max_size=40),
    overlap=st.sampled_from([0.0, 0.25, 0.5]),
)
def test_accumulator_in_odd_blocks_equals_estimate(blocks, overlap):
    rng = np.random.default_rng(len(blocks))
    n = 5120 * 4 + 333
    x, y, _ = _system_data(rng, n, out_noise=0.1)
    y2 = np.vstack([y, 0.5 * y + rng.standard_normal(n)])
    ref = estimate(x, y2, FS_HZ, overlap=overlap)
    acc = WelchAccumulator(FS_HZ, 10.0, overlap, "hann", n_outputs=2)
    edges = np.cumsum([0, *blocks])
    edges = np.unique(np.concatenate([edges[edges < n], [n]]))
    for lo, hi in zip(edges[:-1], edges[1:]):
        acc.add(x[lo:hi], y2[:, lo:hi])
    out = acc.result()
    assert out.n_averages == ref.n_averages
    np.testing.assert_allclose(out.gxy, ref.gxy, rtol=1e-12)
    np.testing.assert_allclose(out.gxx, ref.gxx, rtol=1e-12)
    np.testing.assert_allclose(out.gyy, ref.gyy, rtol=1e-12)


def test_accumulator_counts_samples_and_segments(rng):
    acc = WelchAccumulator(FS_HZ, 1.0, 0.5, "hann", band_hz=(1.0, 7.0))
    assert acc.samples_to_next_average() == 512
    x = rng.standard_normal(700)
    assert acc.add(x, x) == 1
    assert acc.n_averages == 1 and acc.n_samples == 700
    # 700 − 256 = 444 retained; 68 more complete the second segment
    assert acc.samples_to_next_average() == 68
    assert acc.add(x[:68], x[:68]) == 1


def _band_mean(v, sel=slice(None)):
    return float(np.mean(v[sel]))


def test_biases_follow_theory(rng):
    """Input noise biases H1 low, output noise biases H2 high; Hv sits between (science §4)."""
    n = int(FS_HZ * 10 * 60)
    sigma_n, sigma_m = 0.5, 0.3
    # input noise only: H1 = H/(1 + σn²/σu²), H2 = H
    x, y, (b, a) = _system_data(rng, n, in_noise=sigma_n)
    frf = estimate(x, y, FS_HZ)
    h = exact_response(b, a, frf.freq_hz)
    alpha = sigma_n**2
    assert _band_mean(np.abs(frf.h1) / np.abs(h)) == pytest.approx(1 / (1 + alpha), rel=0.02)
    assert _band_mean(np.abs(frf.h2) / np.abs(h)) == pytest.approx(1.0, rel=0.02)
    assert _band_mean(np.abs(frf.hv) / np.abs(h)) == pytest.approx(
        1 / np.sqrt(1 + alpha), rel=0.02
    )
    # output noise only: H1 = H, H2 = H (1 + σm²/(|H|² σu²))
    x, y, (b, a) = _system_data(rng, n, out_noise=sigma_m)
    frf = estimate(x, y, FS_HZ)
    h = exact_response(b, a, frf.freq_hz)
    beta = sigma_m**2 / np.abs(h) ** 2
    sel = frf.freq_hz <= 4.0  # where |H| is large enough for the bias to stay moderate
    assert _band_mean(np.abs(frf.h1) / np.abs(h)) == pytest.approx(1.0, rel=0.02)
    assert _band_mean(np.abs(frf.h2) / (np.abs(h) * (1 + beta)), sel) == pytest.approx(1, rel=0.03)
    assert _band_mean(np.abs(frf.hv) / (np.abs(h) * np.sqrt(1 + beta)), sel) == pytest.approx(
        1, rel=0.03
    )
    # both: Hv = H sqrt((1+β)/(1+α)); H1 < Hv < H2 line by line
    x, y, (b, a) = _system_data(rng, n, in_noise=sigma_n, out_noise=sigma_m)
    frf = estimate(x, y, FS_HZ)
    h = exact_response(b, a, frf.freq_hz)
    beta = sigma_m**2 / np.abs(h) ** 2
    theory_hv = np.abs(h) * np.sqrt((1 + beta) / (1 + alpha))
    assert _band_mean(np.abs(frf.hv) / theory_hv, sel) == pytest.approx(1, rel=0.03)
    assert np.all(np.abs(frf.h1) <= np.abs(frf.hv) + 1e-15)
    assert np.all(np.abs(frf.hv) <= np.abs(frf.h2) + 1e-15)
    # the phase of Hv is the phase of H1
    np.testing.assert_allclose(np.angle(frf.hv), np.angle(frf.h1), atol=1e-12)


def test_hv_does_not_flip_sign_where_phase_passes_90_degrees(rng):
    x, y, (b, a) = _system_data(rng, int(FS_HZ * 10 * 20), out_noise=0.02, f0=3.0, zeta=0.1)
    frf = estimate(x, y, FS_HZ)
    h = exact_response(b, a, frf.freq_hz)
    above = frf.freq_hz > 3.5  # phase beyond −90°: the principal root of H1·H2 is wrong here
    naive = np.sqrt(frf.h1 * frf.h2)
    assert np.max(np.abs(frf.hv[above] - h[above]) / np.abs(h[above])) < 0.1
    assert np.min(np.abs(naive[above] - h[above]) / np.abs(h[above])) > 1.5
    np.testing.assert_allclose(np.abs(frf.hv), np.sqrt(np.abs(frf.h1) * np.abs(frf.h2)), rtol=1e-12)


def test_goodman_reference_values():
    # science.md §4: n_d = 60, γ² = 0.9 → ±7.6 % in gain, ±4.4° in phase
    r = goodman_radius(np.array([1.0]), np.array([0.9]), 60.0)[0]
    assert r == pytest.approx(0.0761, abs=5e-4)
    assert np.degrees(np.arcsin(r)) == pytest.approx(4.36, abs=0.05)
    assert np.isinf(goodman_radius(np.array([1.0]), np.array([0.9]), 1.0)[0])


@pytest.mark.parametrize("n", [2, 7, 5120, 5121])
def test_the_own_hann_window_is_scipys_sample_for_sample(n):
    assert np.array_equal(periodic_window("hann", n), signal.get_window("hann", n))
    assert np.array_equal(periodic_window("hamming", n), signal.get_window("hamming", n))


def test_an_unknown_window_is_named_in_the_error():
    with pytest.raises(ValueError, match="window 'hanx'"):
        WelchAccumulator(FS_HZ, 10.0, 0.0, "hanx")


def test_effective_averages_with_overlap():
    hann = signal.get_window("hann", 5120)
    assert effective_averages(60, hann, 5120) == 60.0
    assert effective_averages(119, hann, 2560) / 119 == pytest.approx(0.947, abs=0.003)
    assert effective_averages(0, hann, 2560) == 0.0


@pytest.mark.parametrize("overlap", [0.0, 0.5])
def test_confidence_region_coverage(overlap):
    """With 60 averages, the 95 % region holds the true FRF on 90–98 % of the lines.

    The output noise is kept small (γ² ≈ 0.997): Hv carries a 1/|γ| bias under output noise that
    the Goodman region, derived for an unbiased estimate, does not include.
    """
    inside, total = 0, 0
    for seed in range(12):
        rng = np.random.default_rng(1000 + seed)
        n_seg = 60
        n = int(FS_HZ * 10 * (n_seg if overlap == 0 else (n_seg + 1) / 2))
        x, y, (b, a) = _system_data(rng, n, out_noise=0.005, f0=2.0, zeta=0.3)
        frf = estimate(x, y, FS_HZ, overlap=overlap)
        h = exact_response(b, a, frf.freq_hz)
        inside += int(np.sum(np.abs(frf.hv - h) <= frf.ci95_radius()))
        total += h.size
    assert 0.90 <= inside / total <= 0.98


def test_json_round_trip(rng):
    x, y, _ = _system_data(rng, 5120 * 3, out_noise=0.1)
    frf = estimate(x, y, FS_HZ, input=Channel("stinger_torque", "N m"),
                   output=Channel("theta_cd", "rad"))
    doc = json.loads(frf.to_json())
    for key in ("freq_hz", "hv", "h1", "h2", "coherence", "gain_ci95", "phase_ci95_deg",
                "n_averages", "fs_hz", "record_s", "overlap", "window", "input", "output"):
        assert key in doc
    assert doc["input"] == {"name": "stinger_torque", "unit": "N m"}
    assert len(doc["gain_ci95"]["lo"]) == 71
    np.testing.assert_array_equal(np.array(doc["hv"]["re"]), frf.hv.real)
    back = load_frf(frf.to_json())
    np.testing.assert_array_equal(back.hv, frf.hv)
    np.testing.assert_array_equal(back.gain_ci95[1], frf.gain_ci95[1])
    assert back.output == frf.output and back.n_averages == 3


@pytest.mark.parametrize(
    "text, match",
    [
        ("not json", "not valid JSON"),
        ("[1, 2]", "top level"),
        ('{"freq_hz": [1.0]}', "missing key"),
        ('{"freq_hz": [1.0, 2.0], "gxx": [1.0], "gyy": [1.0, 1.0], "gxy": {"re": [1, 1], '
         '"im": [0, 0]}, "n_averages": 1, "fs_hz": 512, "record_s": 10}', "'gxx' has 1 values"),
    ],
)
def test_from_json_rejects_bad_documents(text, match):
    with pytest.raises(ValueError, match=match):
        load_frf(text)


def test_bad_inputs_raise_clear_errors(rng):
    x = rng.standard_normal(6000)
    with pytest.raises(ValueError, match="lengths differ"):
        estimate(x, x[:-1], FS_HZ)
    with pytest.raises(ValueError, match="not enough data for one segment"):
        estimate(x[:5000], x[:5000], FS_HZ)
    with pytest.raises(ValueError, match="fs/2"):
        estimate(x, x, FS_HZ, band_hz=(0.5, 300.0))
    with pytest.raises(ValueError, match="fs/2"):
        estimate(x, x, FS_HZ, band_hz=(0.0, 7.5))
    bad = x.copy()
    bad[4321] = np.nan
    with pytest.raises(ValueError, match="non-finite sample .* input at sample 4321"):
        estimate(bad, x, FS_HZ)
    with pytest.raises(ValueError, match="output 0 at sample 4321"):
        estimate(x, bad, FS_HZ)
    with pytest.raises(ValueError, match="zero power"):
        estimate(np.full(6000, 3.0), x, FS_HZ)
    with pytest.raises(ValueError, match="whole number of samples"):
        estimate(x, x, FS_HZ, record_s=10.0001)
    with pytest.raises(ValueError, match="overlap"):
        estimate(x, x, FS_HZ, overlap=1.0)
    with pytest.raises(ValueError, match="window"):
        estimate(x, x, FS_HZ, window="no-such-window")
