"""The study benchmark (issue 32): run a study of virtual pilots on the simulated rig, then
score its report against the simulator's truth.

    .venv/bin/python -m benchmarks.study [benchmarks/studies/collective-12.toml] [--out DIR]
                                         [--workers N] [--score-only]

Prints, per task: the largest per-line error of the report's median and quartiles of H_BDFT
against the same percentiles of the exact FRFs of the same pilots; how often each fitted
parameter's 95 % interval holds the session's true value; the property-based mean's largest
departure from the simulator's exact model at the exported parameters; the share of band ×
FRF cells whose repeatability interval holds the known session-to-session spread. The wall
time is printed against the rig time it simulated (a ratio measured in the same run).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from analysis.decomposition import DEFAULT_BANDS_HZ
from analysis.pilot_fit import FIT_PARAMETERS
from analysis.pilot_model import PilotParams
from analysis.population_stats import gain_phase_percentiles
from bench.study.design import load_study
from bench.study.report import FRFS, load_sessions, write_study_report
from bench.study.runner import run_study
from bench.sweep.engine import connect, disconnect
from sim_hw.model import RigPhysics, exact_frfs
from sim_hw.model.params import Subject
from sim_hw.model.population import draw_population, session_spread_db


def score(study_file: Path, out: Path) -> dict:
    study = load_study(study_file)
    doc = json.loads((out / "study.json").read_text())
    sessions = load_sessions(out)
    f, lever = sessions[0].freq_hz, sessions[0].lever
    pilots = draw_population(study.population.size, study.population.seed)
    result = {}
    for task in study.design.tasks:
        t = str(task)
        exact = {(s.code, s.session): exact_frfs(
            f, RigPhysics(subject=Subject(**s.anthropometry.model_dump()), lever=lever),
            s.truth[task]) for s in sessions}
        per_subject = np.array([np.mean([exact[(c, k)]["h_bdft"] for (c, k) in exact
                                         if c == code], axis=0) for code in doc["subjects"]])
        gain, _ = gain_phase_percentiles(per_subject)
        band = doc["bands"][t]["h_bdft"]
        pct = {q: float(np.max(np.abs(np.asarray(band["gain_db"][f"p{q}"]) - gain[i])))
               for i, q in enumerate((5, 25, 50, 75, 95)) if q in (25, 50, 75)}
        pilot = PilotParams.model_validate(doc["fits"][t]["pilot"])
        regen = exact_frfs(f, RigPhysics(lever=lever), pilot)
        prop = max(float(np.max(np.abs(20 * np.log10(np.abs(regen[frf]))
                                       - np.asarray(doc["bands"][t][frf]["property_mean"]
                                                    ["gain_db"])))) for frf in FRFS)
        inside = cells = 0
        s_w = session_spread_db(pilots, task, f, lever, study.population.seed,
                                DEFAULT_BANDS_HZ)
        for (frf, name), sd in s_w.items():
            rep = doc["repeatability"][t][frf][name.removesuffix(" Hz")]
            cells += 1
            inside += rep["ci95_db"][0] <= 2.77 * sd <= rep["ci95_db"][1]
        result[t] = {"percentile_err_db": pct, "coverage": doc["fits"][t]["truth_coverage"],
                     "identified": doc["fits"][t]["identified_fraction"],
                     "property_mean_err_db": prop, "repeatability_inside": (inside, cells),
                     "fits": doc["fits"][t]["N"]}
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", nargs="?", default="benchmarks/studies/collective-12.toml")
    ap.add_argument("--out", default="out/study-benchmark")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--score-only", action="store_true", help="score a study already run")
    args = ap.parse_args()
    out = Path(args.out)
    if not args.score_only:
        study = load_study(args.study)
        t0 = time.perf_counter()
        client = connect(n_workers=args.workers)
        try:
            outcome = run_study(study, out, client=client)
        finally:
            disconnect(client)
        wall = time.perf_counter() - t0
        if outcome.failed:
            raise SystemExit(f"sessions failed: {outcome.failed}")
        write_study_report(out, study.name)
        rig_s = sum(json.loads(p.read_text())["rig_s"]
                    for p in out.glob("*/session-*/session.json"))
        print(f"{len(outcome.done)} sessions: {wall:.0f} s wall for {rig_s:.0f} s of rig "
              f"time ({rig_s / wall:.0f}× real time)")
    named = FIT_PARAMETERS[:5]
    for task, r in score(Path(args.study), out).items():
        pct = ", ".join(f"p{q} {e:.2f}" for q, e in r["percentile_err_db"].items())
        cov = ", ".join(f"{n.split('_')[0]}_{n.split('_')[1]} {100 * r['coverage'][n]:.0f} %"
                        for n in FIT_PARAMETERS)
        print(f"{task}: H_BDFT percentiles vs exact, max dB: {pct}; property mean vs "
              f"simulator {r['property_mean_err_db']:.3f} dB; repeatability holds the known "
              f"spread in {r['repeatability_inside'][0]}/{r['repeatability_inside'][1]} cells")
        print(f"    truth inside 95 % ({r['fits']} fits): {cov}; named parameters identified "
              f"{min(r['identified'][n] for n in named) * 100:.0f} %")


if __name__ == "__main__":
    main()
