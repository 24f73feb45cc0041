"""Coverage of the lever prediction's 95 % bands, with known truth.

Each repetition estimates H_BDFT and H_FDFT of the default lever and pilot the way the Welch
estimator sees them — per segment, a random input spectrum and output noise on every line,
averaged into G_xx, G_yy, G_xy (:class:`analysis.frf.FRF`) — then predicts the redesigned
lever from *its own* estimates and their own bounds, and counts the lines where the exact
H_BDFT (and H_FDFT) of the new lever lies inside the predicted 95 % region. Target: 93–97 %.
The peer in the same run: the measured FRFs' own Goodman coverage of the old lever's truth.

    python -m benchmarks.prediction_coverage [--repetitions 400]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from analysis.frf import FRF
from analysis.line_errors import line_errors
from analysis.prediction import LeverChange, predict
from sim_hw.model.exact import exact_frfs
from sim_hw.model.params import RigPhysics
from tests.test_prediction import OLD, REDESIGNS, redesign

F = np.arange(0.5, 7.55, 0.1)


def _cn(shape, rng) -> np.ndarray:
    return (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) / np.sqrt(2)


def welch_like(h: np.ndarray, n_avg: int, noise: float, rng: np.random.Generator) -> FRF:
    """An estimate of ``h`` from ``n_avg`` independent segments, with noise on the measured
    input (rms ``noise``) and on the output (rms ``noise·|h|``): the case in which Hv, the
    geometric mean of H1 and H2, is unbiased (with output noise alone it is not, whatever
    the prediction does)."""
    shape = (n_avg, h.size)
    x = _cn(shape, rng)
    xm = x + noise * _cn(shape, rng)
    ym = h * x + noise * np.abs(h) * _cn(shape, rng)
    return FRF(freq_hz=F, gxx=np.mean(np.abs(xm) ** 2, axis=0),
               gyy=np.mean(np.abs(ym) ** 2, axis=0), gxy=np.mean(np.conj(xm) * ym, axis=0),
               n_averages=n_avg, n_effective=float(n_avg), fs_hz=512.0, record_s=10.0,
               overlap=0.0, window="hann")


def coverage(repetitions: int, n_avg: int, noise: float, name: str, seed: int = 0
             ) -> tuple[float, float, float]:
    rng = np.random.default_rng(seed)
    old_x = exact_frfs(F, RigPhysics(lever=OLD))
    new = redesign(**REDESIGNS[name])
    new_x = exact_frfs(F, RigPhysics(lever=new))
    change = LeverChange.between(OLD, new)
    hit_g = hit_f = hit_old = 0
    for _ in range(repetitions):
        g0 = welch_like(old_x["h_bdft"], n_avg, noise, rng)
        f0 = welch_like(old_x["h_fdft"], n_avg, noise, rng)
        p = predict(line_errors(g0), line_errors(f0), change, F)
        hit_g += np.sum(np.abs(p.h_bdft.hv - new_x["h_bdft"]) <= p.h_bdft.ci95_radius())
        hit_f += np.sum(np.abs(p.h_fdft.hv - new_x["h_fdft"]) <= p.h_fdft.ci95_radius())
        hit_old += np.sum(np.abs(g0.hv - old_x["h_bdft"]) <= g0.ci95_radius())
    n = repetitions * F.size
    return hit_g / n, hit_f / n, hit_old / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repetitions", type=int, default=400)
    args = ap.parse_args()
    print(f"{args.repetitions} repetitions × {F.size} lines each; bands from each repetition's "
          "own estimates")
    print(f"{'redesign':>10} {'averages':>8} {'γ²':>6} {'G₁ inside':>10} {'F₁ inside':>10} "
          f"{'G₀ (peer)':>10} {'s':>6}")
    for name in REDESIGNS:
        for n_avg, noise in ((8, 0.1), (20, 0.3), (60, 0.1), (60, 0.5)):
            t0 = time.perf_counter()
            g, f, old = coverage(args.repetitions, n_avg, noise, name)
            coherence = 1 / (1 + noise**2) ** 2
            print(f"{name:>10} {n_avg:8d} {coherence:6.2f} {100 * g:9.1f}% {100 * f:9.1f}% "
                  f"{100 * old:9.1f}% {time.perf_counter() - t0:6.1f}")


if __name__ == "__main__":
    main()
