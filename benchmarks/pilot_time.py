"""Benchmark: the pilot's time on the rig, paper protocol against multisine with precision stopping.

On the simulated rig with realism on (remnant, per-test variability, lever friction), for each
seed, the same subject goes through CD, FDFT, B2FOL and BDFT twice or more:

- ``paper``: random excitation, 60 × 10 s Hann records (the source paper's protocol);
- ``multisine ±X dB``: periodic multisine on every band line, one 10 s period per average,
  stopping once every line's 95 % gain bound is within ±X dB (60 periods at most);
- ``combined ±X dB``: CD, B2FOL and the combined fdbt test (FDFT and BDFT at once, the shaker
  and the seat on interleaved lines, or whichever design ``--fdbt FILE`` defines), stopping
  the same way on both of its FRFs.

Both at the same rms level per test (the definition's ``level_rms``: the pilot feels the same
stimulus). Pilot time is the excitation time of the tests in which the pilot holds the grip
(FDFT + B2FOL + BDFT; combined: B2FOL + fdbt), from the excitation's start to its ramp-down's
end, ramp, control and transient periods included; ``ratio`` is a combined row's pilot time over
the separate multisine row's of the same seed, precision, match and drift (a separate row's
without drift: over the paper protocol's). Errors are those of H_FDFT, of H_ADM (from CD and
FDFT) and of the direct H_BDFT against the exact model with the pilot the simulated rig drew for
*that* run, as the 90th percentile (and the median) over the band's lines of |error| in dB;
``inside F/B`` is the share of H_FDFT's and H_BDFT's lines whose exact value lies inside the
estimate's 95 % bound (lever friction, in realism, makes the rig's best linear approximation
differ from the linear model: without it the shares are 97–100 %). The reconstruction error
(``rec.``) is the H_BDFT of eq. 2 against the direct H_BDFT, the decomposition's own check: the
pilot's gains differ from test to test (realism's variability), so it grows when H_FDFT and
H_BDFT come from different runs, and the combined campaign measures both in one.
With ``--peak-precision-db`` the multisine also runs at the random test's *peak* (higher rms,
the same actuator and envelope peaks) in the pilot's tests, on rows of its own (CD stays at
equal rms: at equal peak its free lever passes the 8° angle limit); the combined campaign runs
at equal peak (``--combined-precision-db``) and at equal rms (``--combined-rms-precision-db``).
With ``--drift σ`` the multisine campaigns at equal peak (separate and combined) run once more
with the simulated pilot's gains also drifting *within* each run (a seeded random walk,
stationary σ of the log gains, time constant ``--drift-time-s``): rows marked ``drift``, whose
errors against an exact model are left out (the pilot is not one model over the run); their
reconstruction error is the comparison that matters there. ``frames`` is the number of
control frames each pilot test spent before acquiring (ramp included), summed.
Run: ``python -m benchmarks.pilot_time [--seeds 1 2] [--precision-db 0.5 0.3]
[--peak-precision-db 0.5] [--combined-precision-db 0.5] [--combined-rms-precision-db 0.5]
[--drift 0.1] [--no-paper] [--fdbt FILE]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from analysis.decomposition import decompose
from analysis.lever import LeverParams
from bench.session import REALISM_ON, open_session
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
                 combined: bool = False, drift: float = 0.0, drift_time_s: float = 180.0,
                 fdbt: str = "fdbt") -> dict:
    """One subject through a campaign's tests; pilot time, control frames and errors.
    ``precision_db`` None is the paper's protocol, else multisines at the random test's
    ``match`` (rms or peak); ``combined``: CD, B2FOL and fdbt instead of the four separate
    tests; ``drift``: the pilot's gains also drift within each run; ``fdbt``: the combined
    test's definition (a name, or a file: a design to compare with the built-in one)."""
    tests = ("cd", "b2fol", "fdbt") if combined else TEST_NAMES
    defs = {}
    for t in tests:
        d = load_definition(fdbt if t == "fdbt" else t)
        if precision_db is not None:  # CD at equal rms always (its definition's peak_refused)
            d, _ = campaign_excitation(d.with_acquisition(precision_db=precision_db),
                                       signal="multisine", match=match)
        defs[t] = d
    frfs, pilots, pilot_s, frames = {}, {}, 0.0, 0
    converged: list[int] = []

    def on_event(e: dict) -> None:
        if e.get("type") == "state" and e.get("state") == "acquiring":
            converged.append(int(e["detail"].split()[2]))  # "converged after N control frames"

    realism = REALISM_ON.model_copy(update={"drift": drift, "drift_time_s": drift_time_s})
    with open_session(sim="fast", seed=seed, realism=realism) as session:
        runner = TestRunner(session.rig, session.operator, out, seed=seed, on_event=on_event)
        fs = session.rig.config.fs_hz
        for t in tests:
            converged.clear()
            run = runner.run(defs[t], {"code": "BENCH"},
                             f"s{seed}-{precision_db}-{match}-{combined}-{drift}-{t}")
            if run.state != "done":
                raise RuntimeError(f"{t} (seed {seed}): {run.state} {run.reason}")
            for name, frf in run.frfs.items():  # fdbt gives h_fdft and h_bdft
                frfs[name.removeprefix("h_")] = frf
                pilots[name.removeprefix("h_")] = session.sim.rig.pilot  # drawn at hand-on
            if t != "cd":
                pilot_s += (run.k_excitation_off - run.k_excitation_on) / fs
                frames += converged[0] if converged else 0
        physics = session.physics
    f = frfs["bdft"].freq_hz
    d = decompose(frfs["cd"], frfs["fdft"], frfs["b2fol"], LeverParams().h_cdft)
    adm_exact = exact_frfs(f, physics, pilots["fdft"])["h_adm"]
    bdft_exact = exact_frfs(f, physics, pilots["bdft"])["h_bdft"]
    fdft_exact = exact_frfs(f, physics, pilots["fdft"])["h_fdft"]
    inside = {t: float(np.mean(np.abs(frfs[t].hv - exact) <= frfs[t].ci95_radius()))
              for t, exact in (("fdft", fdft_exact), ("bdft", bdft_exact))}
    return {"pilot_s": pilot_s, "frames": frames, "inside": inside,
            "adm": _errors(d.h_adm, adm_exact),
            "fdft": _errors(frfs["fdft"].hv, fdft_exact),
            "bdft": _errors(frfs["bdft"].hv, bdft_exact),
            "reconstruction": _errors(d.h_bdft, frfs["bdft"].hv),
            "averages": {t: frfs[t].n_averages for t in TEST_NAMES}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--precision-db", type=float, nargs="*", default=[0.5])
    ap.add_argument("--peak-precision-db", type=float, nargs="*", default=[0.5],
                    help="also at equal peak (higher rms), its own rows")
    ap.add_argument("--combined-precision-db", type=float, nargs="*", default=[0.5],
                    help="the combined campaign (CD, B2FOL, fdbt) at equal peak, its own rows")
    ap.add_argument("--combined-rms-precision-db", type=float, nargs="*", default=[0.5],
                    help="the combined campaign at equal rms, its own rows")
    ap.add_argument("--no-paper", action="store_true", help="leave out the random protocol")
    ap.add_argument("--drift", type=float, default=0.0,
                    help="σ of the within-run drift for the drift rows (0: none)")
    ap.add_argument("--drift-time-s", type=float, default=180.0)
    ap.add_argument("--fdbt", default="fdbt", help="the combined test's definition: a file to "
                    "compare a design with the built-in one")
    args = ap.parse_args()
    out = tempfile.mkdtemp(prefix="bdft-pilot-time-")
    protocols = ([] if args.no_paper else [("paper (random 60 × 10 s)", None, "rms", False, 0.0)])
    protocols += ([(f"multisine ±{p:g} dB", p, "rms", False, 0.0) for p in args.precision_db]
                  + [(f"multisine ±{p:g} dB, peak", p, "peak", False, 0.0)
                     for p in args.peak_precision_db]
                  + [(f"combined ±{p:g} dB", p, "rms", True, 0.0)
                     for p in args.combined_rms_precision_db]
                  + [(f"combined ±{p:g} dB, peak", p, "peak", True, 0.0)
                     for p in args.combined_precision_db])
    if args.drift > 0:
        protocols += ([(f"multisine ±{p:g} dB, peak, drift", p, "peak", False, args.drift)
                       for p in args.peak_precision_db]
                      + [(f"combined ±{p:g} dB, peak, drift", p, "peak", True, args.drift)
                         for p in args.combined_precision_db])
    rows = {name: [] for name, *_ in protocols}
    t0 = time.perf_counter()
    for seed in args.seeds:
        for name, precision, match, combined, drift in protocols:
            rows[name].append(one_protocol(seed, precision, out, match, combined, drift,
                                           args.drift_time_s, args.fdbt))
    print(f"pilot time and errors, realism on, seeds {args.seeds}, drift σ {args.drift:g} "
          f"τ {args.drift_time_s:g} s ({time.perf_counter() - t0:.0f} s wall)")
    head = (f"{'protocol':<34}{'pilot s':>8}{'ratio':>7}{'frames':>7}  "
            f"{'H_FDFT p90/med dB':>18}  {'H_BDFT p90/med dB':>18}  {'H_ADM p90/med dB':>17}"
            f"  {'rec. p90 dB':>11}{'°':>6}  {'inside F/B':>10}  averages cd/fdft/b2fol/bdft")
    print(head)
    print("ratio: a combined row's pilot time over the separate multisine row's of the same "
          "settings and seed; a separate multisine row's over the paper protocol's (no drift)")
    separate = {(p, m, d): n for n, p, m, c, d in protocols if p is not None and not c}
    paper = next((n for n, p, *_ in protocols if p is None), None)
    for name, precision, match, combined, drift in protocols:
        peer = separate.get((precision, match, drift)) if combined else (
            paper if precision is not None and drift == 0 else None)
        for i, (seed, r) in enumerate(zip(args.seeds, rows[name])):
            ratio = r["pilot_s"] / rows[peer][i]["pilot_s"] if peer else float("nan")
            fd, b, a, c = r["fdft"], r["bdft"], r["adm"], r["reconstruction"]
            exact = (f"{fd[0]:>9.3f}/{fd[1]:<8.3f}  {b[0]:>9.3f}/{b[1]:<8.3f}  "
                     f"{a[0]:>8.3f}/{a[1]:<8.3f}") if drift == 0 else f"{'(drift)':>58}"
            avg = "/".join(str(r["averages"][t]) for t in TEST_NAMES)
            inside = "/".join(f"{100 * r['inside'][t]:.0f}%" for t in ("fdft", "bdft")) \
                if drift == 0 else "-"
            print(f"{name + f' s{seed}':<34}{r['pilot_s']:>8.0f}{ratio:>7.3f}{r['frames']:>7d}  "
                  f"{exact}  {c[0]:>11.3f}{c[2]:>6.2f}  {inside:>10}  {avg}")


if __name__ == "__main__":
    main()
