"""Benchmark: the pilot's time on the rig, paper protocol against multisine with precision stopping.

On the simulated rig with realism on (remnant, per-test variability, lever friction), for each
seed, the same subject goes through CD, FDFT, B2FOL and BDFT twice or more:

- ``paper``: random excitation, 60 × 10 s Hann records (the source paper's protocol);
- ``multisine ±X dB``: periodic multisine on every band line, one 10 s period per average,
  stopping once every line's 95 % gain bound is within ±X dB (60 periods at most).

Both at the same rms level per test (the definition's ``level_rms``: the pilot feels the same
stimulus). Pilot time is the excitation time of the tests in which the pilot holds the grip
(FDFT + B2FOL + BDFT; combined: B2FOL + fdbt), from the excitation's start to its ramp-down's
end, ramp, control and transient periods included. Errors are those of H_ADM (from CD and FDFT) and of the direct H_BDFT against
the exact model with the pilot the simulated rig drew for *that* run, as the 90th percentile
(and the median) over the band's lines of |error| in dB and in degrees. The reconstruction
error (``rec.``) is the H_BDFT of eq. 2 against the direct H_BDFT, the decomposition's own check:
the pilot's gains differ from test to test (realism's variability), so it grows when H_FDFT
and H_BDFT come from different runs, and the combined campaign measures both in one.
With ``--peak-precision-db`` the multisine also runs at the random test's *peak* (higher rms,
the same actuator and envelope peaks) in the pilot's tests, on rows of its own (CD stays at
equal rms: at equal peak its free lever passes the 8° angle limit).
Run: ``python -m benchmarks.pilot_time [--seeds 1 2] [--precision-db 0.5 0.3]
[--peak-precision-db 0.5]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from analysis.decomposition import decompose
from analysis.lever import LeverParams
from bench.session import open_session
from protocols.campaign import campaign_excitation
from protocols.definition import TEST_NAMES, load_definition
from protocols.runner import TestRunner
from sim_hw.model.exact import exact_frfs



def _errors(estimate: np.ndarray, exact: np.ndarray) -> tuple[float, float, float, float]:
    db = np.abs(20 * np.log10(np.abs(estimate / exact)))
    deg = np.abs(np.degrees(np.angle(estimate / exact)))
    return (float(np.percentile(db, 90)), float(np.median(db)),
            float(np.percentile(deg, 90)), float(np.median(deg)))


def one_protocol(seed: int, precision_db: float | None, out: str, match: str = "rms",
                 combined: bool = False) -> dict:
    """One subject through a campaign's tests; pilot time and errors. ``precision_db`` None is
    the paper's protocol, else multisines at the random test's ``match`` (rms or peak);
    ``combined``: CD, B2FOL and fdbt instead of the four separate tests."""
    tests = ("cd", "b2fol", "fdbt") if combined else TEST_NAMES
    defs = {}
    for t in tests:
        d = load_definition(t)
        if precision_db is not None:  # CD at equal rms always (its definition's peak_refused)
            d, _ = campaign_excitation(d.with_acquisition(precision_db=precision_db),
                                       signal="multisine", match=match)
        defs[t] = d
    frfs, pilots, pilot_s = {}, {}, 0.0
    with open_session(sim="fast", seed=seed, realism=True) as session:
        runner = TestRunner(session.rig, session.operator, out, seed=seed)
        fs = session.rig.config.fs_hz
        for t in tests:
            run = runner.run(defs[t], {"code": "BENCH"},
                             f"s{seed}-{precision_db}-{match}-{combined}-{t}")
            if run.state != "done":
                raise RuntimeError(f"{t} (seed {seed}): {run.state} {run.reason}")
            for name, frf in run.frfs.items():  # fdbt gives h_fdft and h_bdft
                frfs[name.removeprefix("h_")] = frf
                pilots[name.removeprefix("h_")] = session.sim.rig.pilot  # drawn at hand-on
            if t != "cd":
                pilot_s += (run.k_excitation_off - run.k_excitation_on) / fs
        physics = session.physics
    f = frfs["bdft"].freq_hz
    d = decompose(frfs["cd"], frfs["fdft"], frfs["b2fol"], LeverParams().h_cdft)
    adm_exact = exact_frfs(f, physics, pilots["fdft"])["h_adm"]
    bdft_exact = exact_frfs(f, physics, pilots["bdft"])["h_bdft"]
    return {"pilot_s": pilot_s, "adm": _errors(d.h_adm, adm_exact),
            "bdft": _errors(frfs["bdft"].hv, bdft_exact),
            "reconstruction": _errors(d.h_bdft, frfs["bdft"].hv),
            "averages": {t: frfs[t].n_averages for t in TEST_NAMES}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--precision-db", type=float, nargs="+", default=[0.5])
    ap.add_argument("--peak-precision-db", type=float, nargs="*", default=[0.5],
                    help="also at equal peak (higher rms), its own rows")
    ap.add_argument("--combined-precision-db", type=float, nargs="*", default=[0.5],
                    help="the combined campaign (CD, B2FOL, fdbt) at equal peak, its own rows")
    args = ap.parse_args()
    out = tempfile.mkdtemp(prefix="bdft-pilot-time-")
    protocols = ([("paper (random 60 × 10 s)", None, "rms", False)]
                 + [(f"multisine ±{p:g} dB", p, "rms", False) for p in args.precision_db]
                 + [(f"multisine ±{p:g} dB, peak", p, "peak", False)
                    for p in args.peak_precision_db]
                 + [(f"combined ±{p:g} dB, peak", p, "peak", True)
                    for p in args.combined_precision_db])
    rows = {name: [] for name, *_ in protocols}
    t0 = time.perf_counter()
    for seed in args.seeds:
        for name, precision, match, combined in protocols:
            rows[name].append(one_protocol(seed, precision, out, match, combined))
    print(f"pilot time and errors, realism on, seeds {args.seeds} "
          f"({time.perf_counter() - t0:.0f} s wall)")
    head = (f"{'protocol':<26}{'pilot s':>9}{'ratio':>7}  {'H_ADM p90 dB':>12}{'°':>6}"
            f"{'med dB':>8}{'°':>6}  {'H_BDFT p90 dB':>13}{'°':>6}{'med dB':>8}{'°':>6}"
            f"  {'rec. p90 dB':>11}{'°':>6}  averages cd/fdft/b2fol/bdft")
    print(head)
    paper_s = np.mean([r["pilot_s"] for r in rows[protocols[0][0]]])
    for name, *_ in protocols:
        for seed, r in zip(args.seeds, rows[name]):
            a, b, c = r["adm"], r["bdft"], r["reconstruction"]
            avg = "/".join(str(r["averages"][t]) for t in TEST_NAMES)
            print(f"{name + f' s{seed}':<26}{r['pilot_s']:>9.0f}{r['pilot_s'] / paper_s:>7.3f}  "
                  f"{a[0]:>12.3f}{a[2]:>6.2f}{a[1]:>8.3f}{a[3]:>6.2f}  "
                  f"{b[0]:>13.3f}{b[2]:>6.2f}{b[1]:>8.3f}{b[3]:>6.2f}  {c[0]:>11.3f}{c[2]:>6.2f}  {avg}")


if __name__ == "__main__":
    main()
