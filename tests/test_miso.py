"""The multi-input FRF of random excitation (analysis.miso) on a known two-input system: FRFs
inside their 95 % circles, partial coherences against their closed form, Goodman's circle for
one input, and inputs too correlated to separate named."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from analysis.frf import goodman_radius
from analysis.miso import correlated_inputs, miso_estimate

FS_HZ, N_SEG = 256.0, 1024
B1, B2 = signal.firwin(9, 30.0, fs=FS_HZ), 0.5 * signal.firwin(7, 60.0, fs=FS_HZ)


def _spectra(x: np.ndarray, y: np.ndarray):
    """Averaged one-sided spectral matrices over Hann segments: gxx, gxy, gyy on lines 1…"""
    w = signal.get_window("hann", N_SEG)
    n = x.shape[1] // N_SEG
    xs = np.fft.rfft(x[:, :n * N_SEG].reshape(x.shape[0], n, N_SEG) * w, axis=2)[:, :, 1:-1]
    ys = np.fft.rfft(y[:n * N_SEG].reshape(n, N_SEG) * w, axis=1)[:, 1:-1]
    gxx = np.einsum("ism,jsm->mij", xs.conj(), xs) / n
    gxy = np.einsum("ism,sm->mi", xs.conj(), ys) / n
    gyy = np.mean(np.abs(ys) ** 2, axis=0)
    return gxx, gxy, gyy, n


def _system(rng, n_samples: int, mix: float, noise: float):
    x1 = rng.standard_normal(n_samples)
    x2 = mix * x1 + rng.standard_normal(n_samples)
    y = signal.lfilter(B1, 1, x1) + signal.lfilter(B2, 1, x2) \
        + noise * rng.standard_normal(n_samples)
    return np.vstack([x1, x2]), y


def test_two_correlated_inputs_are_separated_within_their_circles():
    rng = np.random.default_rng(3)
    x, y = _system(rng, 200 * N_SEG, mix=0.7, noise=0.3)
    gxx, gxy, gyy, n = _spectra(x, y)
    est = miso_estimate(gxx, gxy, gyy, n)
    f = np.fft.rfftfreq(N_SEG, 1 / FS_HZ)[1:-1]
    exact = np.stack([signal.freqz(b, 1, worN=f, fs=FS_HZ)[1] for b in (B1, B2)], axis=1)
    inside = np.abs(est.h - exact) <= est.radius95
    print(f"\ninside the 95 % circle: {inside.mean(axis=0)}")
    assert np.all(inside.mean(axis=0) > 0.9) and np.all(inside.mean(axis=0) < 0.99)
    # partial coherence: each input's part, the other removed, against the output noise
    rest = 1.0 / np.real(np.einsum("lii->li", np.linalg.inv(gxx)))  # conditioned spectra
    nn = 0.3**2 * np.sum(signal.get_window("hann", N_SEG) ** 2)  # white noise, same scaling
    expected = np.abs(exact) ** 2 * rest / (np.abs(exact) ** 2 * rest + nn)
    assert np.median(np.abs(est.partial_coherence - expected), axis=0).max() < 0.02
    assert correlated_inputs(gxx, ("imu_fx", "imu_ay")) is None


def test_one_input_has_goodman_circle():
    rng = np.random.default_rng(4)
    x, y = _system(rng, 40 * N_SEG, mix=0.0, noise=0.5)
    gxx, gxy, gyy, n = _spectra(x[:1], y)
    est = miso_estimate(gxx, gxy, gyy, n)
    coherence = np.abs(gxy[:, 0]) ** 2 / (np.real(gxx[:, 0, 0]) * gyy)
    h = gxy[:, 0] / np.real(gxx[:, 0, 0])
    np.testing.assert_allclose(est.h[:, 0], h, rtol=1e-12)
    np.testing.assert_allclose(est.multiple_coherence, coherence, rtol=1e-9)
    np.testing.assert_allclose(est.radius95[:, 0], goodman_radius(np.abs(h), coherence, n),
                               rtol=1e-9)


def test_inputs_that_move_together_are_named():
    rng = np.random.default_rng(5)
    x, y = _system(rng, 30 * N_SEG, mix=10.0, noise=0.1)  # x2 ≈ 10·x1
    gxx, _, _, _ = _spectra(x, y)
    why = correlated_inputs(gxx, ("imu_fx", "imu_ay"))
    assert why is not None and "imu_fx and imu_ay" in why and "0.99" in why, why
    with pytest.raises(ValueError, match="more than 2 averages"):
        miso_estimate(gxx[:, :, :], np.zeros((gxx.shape[0], 2)), np.ones(gxx.shape[0]), 2)


def test_the_streaming_estimator_gives_the_same_numbers_and_reads_back():
    from analysis.frf_base import Channel
    from analysis.frf_io import load_frf
    from analysis.miso import MisoWelchAccumulator

    rng = np.random.default_rng(6)
    x, y = _system(rng, 60 * N_SEG, mix=0.5, noise=0.2)
    acc = MisoWelchAccumulator(FS_HZ, N_SEG / FS_HZ, window="hann", band_hz=(1.0, 100.0),
                               inputs=(Channel("imu_fx", "m/s²"), Channel("imu_ay", "rad/s²")),
                               output=Channel("theta_cd", "rad"))
    for lo in range(0, x.shape[1], 777):  # blocks of any length
        acc.add(x[0, lo:lo + 777], x[1, lo:lo + 777], y[lo:lo + 777])
    frfs = acc.result()
    gxx, gxy, gyy, n = _spectra(x, y)
    f = np.fft.rfftfreq(N_SEG, 1 / FS_HZ)[1:-1]
    band = (f >= 1.0 - 1e-9) & (f <= 100.0 + 1e-9)
    # the segments' mean is removed in the accumulator: compare away from DC, where it is 0
    est = miso_estimate(gxx[band], gxy[band], gyy[band], n)
    for i, frf in enumerate(frfs):
        np.testing.assert_allclose(frf.hv[5:], est.h[band.sum() - frf.hv.size + 5:, i],
                                   rtol=1e-6)
        again = load_frf(frf.to_json())
        assert again.estimator == "mimo-welch" and again.input.name == frf.input.name
        np.testing.assert_array_equal(again.hv, frf.hv)
        np.testing.assert_array_equal(again.ci95_radius(), frf.ci95_radius())
    assert acc.correlated() is None
