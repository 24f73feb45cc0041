"""Analysis demo: estimate the free lever's H_CD from a synthetic random-torque test.

The lever model of :mod:`bench.analysis.lever` is discretised exactly (zero-order hold at the
sample rate), driven by band-limited random torque, and both the measured torque and the
measured angle get white sensor noise of about one ICD count (0.02 N on a 0.1 m crank,
2·10⁻⁵ rad). The Welch Hv estimate is compared line by line with the
discrete model's exact response. Later the demo gives way to a full simulated campaign.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from bench.analysis.frf import FRF, Channel, estimate
from bench.analysis.lever import LeverParams


@dataclass(frozen=True)
class DemoResult:
    frf: FRF
    exact: NDArray[np.complex128]


def lever_discrete(lever: LeverParams, fs_hz: float) -> tuple[NDArray, NDArray]:
    """Zero-order-hold discretisation of ``θ/T = 1/(J s² + c s + K)`` as (b, a)."""
    num = [1.0]
    den = [lever.j_pivot_kgm2, lever.damping_nms_per_rad, lever.k_net_nm_per_rad]
    b, a, _ = signal.cont2discrete((num, den), 1.0 / fs_hz, method="zoh")
    return np.ravel(b), np.ravel(a)


def run_lever_demo(
    *,
    fs_hz: float = 512.0,
    averages: int = 60,
    record_s: float = 10.0,
    torque_rms_nm: float = 2.0,
    torque_noise_nm: float = 0.002,
    angle_noise_rad: float = 2e-5,
    seed: int = 1,
) -> DemoResult:
    """Simulate a CD test on the model lever and estimate H_CD (see module docstring)."""
    rng = np.random.default_rng(seed)
    lever = LeverParams()
    n = int(round(averages * record_s * fs_hz)) + int(fs_hz * 20)
    sos = signal.butter(4, [0.4, 8.0], btype="bandpass", fs=fs_hz, output="sos")
    torque = signal.sosfilt(sos, rng.standard_normal(n))
    torque *= torque_rms_nm / np.std(torque)
    b, a = lever_discrete(lever, fs_hz)
    theta = signal.lfilter(b, a, torque)
    skip = int(fs_hz * 20)  # let the lever's slow mode settle
    torque, theta = torque[skip:], theta[skip:]
    torque_meas = torque + torque_noise_nm * rng.standard_normal(torque.size)
    theta_meas = theta + angle_noise_rad * rng.standard_normal(theta.size)
    frf = estimate(
        torque_meas,
        theta_meas,
        fs_hz,
        record_s=record_s,
        input=Channel("stinger_torque", "N m"),
        output=Channel("theta_cd", "rad"),
    )
    _, exact = signal.freqz(b, a, worN=frf.freq_hz, fs=fs_hz)
    return DemoResult(frf, exact)
