"""Stepped-sine estimator on a linear system whose sine response is simulated exactly."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from analysis.stepped_sine import single_bin_dft, steady_state_change, stepped_sine


class SineDrivenOscillator:
    """ẍ + 2ζω0 ẋ + ω0² x = ω0² u with u = sin(2πf t), integrated exactly.

    The sine generator is part of the state, so the matrix exponential of the augmented
    system is the exact solution at every step; the state carries over between frequencies.
    """

    def __init__(self, f0_hz: float = 2.0, zeta: float = 0.1) -> None:
        self.w0, self.zeta = 2 * np.pi * f0_hz, zeta
        self.x = np.zeros(2)
        self.phase = 0.0

    def exact(self, f_hz):
        s = 2j * np.pi * np.asarray(f_hz)
        return self.w0**2 / (s**2 + 2 * self.zeta * self.w0 * s + self.w0**2)

    def __call__(self, f_hz: float, dt_s: float, n: int) -> np.ndarray:
        w = 2 * np.pi * f_hz
        a = np.array([
            [0.0, 1.0, 0.0, 0.0],
            [-self.w0**2, -2 * self.zeta * self.w0, self.w0**2, 0.0],
            [0.0, 0.0, 0.0, w],   # g = [sin, cos] of the excitation phase
            [0.0, 0.0, -w, 0.0],
        ])
        step = expm(a * dt_s)
        z = np.array([*self.x, np.sin(self.phase), np.cos(self.phase)])
        out = np.empty((2, n))
        for i in range(n):
            out[:, i] = (z[2], z[0])
            z = step @ z
        self.x = z[:2]
        self.phase = float(np.arctan2(z[2], z[3]))
        return out


def test_single_bin_dft_recovers_amplitude_and_phase():
    n = 64
    t = np.arange(n) / n
    x = np.vstack([3.0 * np.cos(2 * np.pi * t + 0.4), 0.5 * np.sin(2 * np.pi * t) + 7.0])
    amp = single_bin_dft(x)
    assert amp[0] == pytest.approx(3.0 * np.exp(0.4j), abs=1e-12)
    assert amp[1] == pytest.approx(0.5 * np.exp(-0.5j * np.pi), abs=1e-12)


def test_steady_state_change():
    ch = steady_state_change(np.array([1.0 + 0j, 0j]), np.array([0.99 + 0j, 0j]))
    assert ch[0] == pytest.approx(0.01)
    assert np.isinf(ch[1])


def test_stepped_sine_matches_exact_frf():
    plant = SineDrivenOscillator(f0_hz=2.0, zeta=0.1)
    freqs = np.round(np.arange(0.5, 7.51, 0.5), 10)
    res = stepped_sine(plant, freqs, points_per_period=64, rel_tol=1e-6, max_periods=400)
    assert res.converged.all()
    h = plant.exact(freqs)
    np.testing.assert_allclose(res.ratios[0], h, rtol=2e-5)
    # a looser tolerance stops earlier and is less exact, but still close
    loose = stepped_sine(SineDrivenOscillator(2.0, 0.1), freqs, rel_tol=1e-3)
    assert np.all(loose.periods <= res.periods) and np.sum(loose.periods) < np.sum(res.periods)
    assert np.max(np.abs(loose.ratios[0] / h - 1)) < 1e-2


def test_stepped_sine_marks_unconverged_steps():
    plant = SineDrivenOscillator(f0_hz=2.0, zeta=0.01)
    res = stepped_sine(plant, [2.0], rel_tol=1e-9, min_periods=2, max_periods=5)
    assert not res.converged[0]
    assert res.periods[0] == 5


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(freq_hz=[]), "non-empty"),
        (dict(freq_hz=[-1.0]), "positive"),
        (dict(freq_hz=[1.0], points_per_period=2), "points_per_period"),
        (dict(freq_hz=[1.0], rel_tol=0.0), "rel_tol"),
        (dict(freq_hz=[1.0], min_periods=5, max_periods=3), "min_periods"),
    ],
)
def test_stepped_sine_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        stepped_sine(SineDrivenOscillator(), **kwargs)


def test_stepped_sine_rejects_a_bad_respond_shape():
    with pytest.raises(ValueError, match="respond"):
        stepped_sine(lambda f, dt, n: np.zeros(n), [1.0])
