"""Benchmark: Welch FRF estimation, this project's estimators against scipy.signal.csd.

60 records of 10 s at 512 Hz, 1 input and 3 outputs, timed in one run:
  (a) analysis.frf.estimate on the finished arrays
  (b) WelchAccumulator fed 0.1 s blocks (as the live acquisition does)
  (c) H1/H2/Hv built from scipy.signal.csd (three vectorised calls: Gxx, Gyy, Gxy)
Prints medians and the ratios (a)/(c) and (b)/(c); targets (a)/(c) <= 0.35 and a per-record
accumulator cost <= 1 ms. Run: ``make bench`` or ``python -m benchmarks.frf``.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from scipy import signal

from analysis.frf import WelchAccumulator, estimate

FS_HZ = 512.0
RECORD_S = 10.0
N_RECORDS = 60
BAND = (0.5, 7.5)


def make_data(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = int(FS_HZ * RECORD_S * N_RECORDS)
    x = rng.standard_normal(n)
    b, a = signal.butter(2, [1.0, 5.0], btype="bandpass", fs=FS_HZ)
    y = np.vstack([signal.lfilter(b, a, x), np.roll(x, 3), x + rng.standard_normal(n)])
    return x, y


def by_estimate(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return estimate(x, y, FS_HZ, record_s=RECORD_S, band_hz=BAND).hv


def by_accumulator(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    acc = WelchAccumulator(FS_HZ, RECORD_S, 0.0, "hann", band_hz=BAND, n_outputs=y.shape[0])
    edges = np.round(np.arange(0.0, x.size / FS_HZ + 1e-9, 0.1) * FS_HZ).astype(int)
    for lo, hi in zip(edges[:-1], edges[1:]):
        acc.add(x[lo:hi], y[:, lo:hi])
    return acc.result().hv


def by_scipy_csd(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    nperseg = int(FS_HZ * RECORD_S)
    kw = dict(fs=FS_HZ, window="hann", nperseg=nperseg, noverlap=0, detrend="constant")
    f, gxx = signal.csd(x, x, **kw)
    _, gyy = signal.csd(y, y, axis=-1, **kw)
    _, gxy = signal.csd(x[np.newaxis, :], y, axis=-1, **kw)
    sel = (f >= BAND[0] - 1e-9) & (f <= BAND[1] + 1e-9)
    gxx, gyy, gxy = gxx[sel].real, gyy[:, sel].real, gxy[:, sel]
    h1 = gxy / gxx
    h2 = gyy / np.conj(gxy)
    coherence = np.abs(gxy) ** 2 / (gxx * gyy)
    del h2
    return h1 / np.sqrt(coherence)


def median_time(fn, *args, repeats: int = 15) -> float:
    fn(*args)  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    x, y = make_data()
    ref = by_scipy_csd(x, y)
    for name, fn in (("estimate", by_estimate), ("accumulator", by_accumulator)):
        err = np.max(np.abs(fn(x, y) - ref) / np.abs(ref))
        assert err < 1e-10, f"{name} disagrees with scipy by {err:.2e}"
    t_a = median_time(by_estimate, x, y)
    t_b = median_time(by_accumulator, x, y)
    t_c = median_time(by_scipy_csd, x, y)
    print(f"Welch FRF, {N_RECORDS} records x {RECORD_S:g} s at {FS_HZ:g} Hz, 1 input, 3 outputs")
    print(f"{'method':<34}{'median ms':>12}{'ratio to (c)':>15}")
    print(f"{'(a) estimate':<34}{1e3 * t_a:>12.2f}{t_a / t_c:>15.3f}")
    print(f"{'(b) accumulator, 0.1 s blocks':<34}{1e3 * t_b:>12.2f}{t_b / t_c:>15.3f}")
    print(f"{'(c) scipy.signal.csd x3':<34}{1e3 * t_c:>12.2f}{1.0:>15.3f}")
    print(f"accumulator cost per record: {1e3 * t_b / N_RECORDS:.3f} ms "
          f"(target <= 1 ms); (a)/(c) = {t_a / t_c:.3f} (target <= 0.35)")


if __name__ == "__main__":
    main()
