"""Benchmark: BDFT in several axes at once against the same axes one run each.

On the simulated rig (realism off), for each seed, the same subject runs BDFT along heave,
surge and pitch one axis per run, then once with ``--axes heave,surge,pitch`` (each axis on
every third line of the set, :func:`~analysis.multisine.interleave`), all with multisines
stopping once every line's 95 % gain bound is within ±``--precision-db`` (60 periods at most).
Per axis it prints the share of lines on which the two runs' FRFs agree within
``√(r₁² + r₂²)`` of their 95 % radii (target ≥ 90 %), the periods each kept, and the median
error of each against the model's exact FRF for that axis (:func:`~sim_hw.model.exact.
exact_axis_frf`); per seed, the pilot time (excitation on to off) of the one run over that of
the three (target ≤ 0.6).
Run: ``python -m benchmarks.multi_axis [--seeds 1 2] [--precision-db 0.5]``.
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from bench.session import open_session
from protocols.options import CampaignOptions
from protocols.runner import TestRunner
from sim_hw.model.exact import exact_axis_frf

AXES = ("heave", "surge", "pitch")


def _median_error(frf, truth) -> tuple[float, float]:
    ratio = frf.hv / truth
    return (float(np.median(np.abs(20 * np.log10(np.abs(ratio))))),
            float(np.median(np.abs(np.degrees(np.angle(ratio))))))


def one_seed(seed: int, precision_db: float, out: str) -> dict:
    """The three single-axis runs and the one run in all three: FRFs, pilot times."""
    with open_session(sim="fast", seed=seed) as session:
        runner = TestRunner(session.rig, session.operator, out, seed=seed)
        fs = session.rig.config.fs_hz

        def run(**axes):
            d = CampaignOptions(signal="multisine", precision_db=precision_db, **axes) \
                .definitions(["bdft"])["bdft"]
            r = runner.run(d, {"code": "BENCH"}, f"s{seed}-{'-'.join(d.axes)}", task="relax")
            if r.state != "done":
                raise RuntimeError(f"seed {seed} {d.axes}: {r.state} {r.reason}")
            return r, (r.k_excitation_off - r.k_excitation_on) / fs

        single = {a: run(axis=a) for a in AXES}
        multi, multi_s = run(axes=",".join(AXES))
        physics = session.physics
    rows = {}
    for a in AXES:
        one, both = single[a][0].frf, multi.frfs[f"h_bdft_{a}"]
        radius = np.hypot(one.ci95_radius(), both.ci95_radius())
        truth = exact_axis_frf("bdft", a, one.freq_hz, physics)
        rows[a] = {"agree": float(np.mean(np.abs(one.hv - both.hv) <= radius)),
                   "periods": (one.n_averages, both.n_averages),
                   "single_err": _median_error(one, truth),
                   "multi_err": _median_error(both, truth)}
    return {"rows": rows, "ratio": multi_s / sum(s for _, s in single.values()),
            "multi_s": multi_s, "single_s": sum(s for _, s in single.values())}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--precision-db", type=float, default=0.5)
    args = ap.parse_args()
    out = tempfile.mkdtemp(prefix="bdft-multi-axis-")
    print(f"BDFT heave, surge, pitch: one run each vs --axes {','.join(AXES)}; multisine, "
          f"±{args.precision_db:g} dB precision, realism off")
    print(f"{'seed':<6}{'axis':<7}{'agree':>7}{'periods 1/3':>13}"
          f"{'single dB/°':>15}{'multi dB/°':>15}")
    for seed in args.seeds:
        r = one_seed(seed, args.precision_db, out)
        for a, row in r["rows"].items():
            p1, p3 = row["periods"]
            s, m = row["single_err"], row["multi_err"]
            print(f"{seed:<6}{a:<7}{row['agree']:>7.0%}{f'{p1}/{p3}':>13}"
                  f"{f'{s[0]:.3f}/{s[1]:.2f}':>15}{f'{m[0]:.3f}/{m[1]:.2f}':>15}")
        print(f"{seed:<6}pilot time: {r['multi_s']:.0f} s in one run / {r['single_s']:.0f} s in "
              f"three = {r['ratio']:.3f} (target ≤ 0.6)")


if __name__ == "__main__":
    main()
