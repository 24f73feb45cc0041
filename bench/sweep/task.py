"""One sweep task, as it runs inside a worker: a virtual test or campaign on an embedded
simulated rig, scored against the simulator's exact model for the pilot that test drew.

The row holds only what the task's parameters determine — no wall time, host or path — so a
task gives the same row serially, on any worker of any cluster.
"""

from __future__ import annotations

import tempfile
from typing import Any

import numpy as np

from analysis.decomposition import DEFAULT_BANDS_HZ, decompose
from bench.session import open_session
from bench.sweep.design import CAMPAIGNS, OPTIONS, Task, definitions_for
from protocols.runner import TestRunner
from protocols.version import SOFTWARE_VERSION
from sim_hw.model.exact import exact_frfs

__all__ = ["BANDS", "error_columns", "run_task"]

#: the bands of the rows' error columns: (column suffix, low, high), Hz
BANDS = tuple((name.removesuffix(" Hz"), lo, hi) for name, lo, hi in DEFAULT_BANDS_HZ)


def error_columns(name: str, freq_hz: np.ndarray, estimate: np.ndarray, exact: np.ndarray
                  ) -> dict[str, float]:
    """p50/p90 of |error| in dB and degrees per band, ``<frf>_<band>_p90_db`` …"""
    ratio = estimate / exact
    db, deg = np.abs(20 * np.log10(np.abs(ratio))), np.abs(np.degrees(np.angle(ratio)))
    out = {}
    for band, lo, hi in BANDS:
        m = (freq_hz >= lo - 1e-9) & (freq_hz <= hi + 1e-9)
        for q in (50, 90):
            out[f"{name}_{band}_p{q}_db"] = float(np.percentile(db[m], q))
            out[f"{name}_{band}_p{q}_deg"] = float(np.percentile(deg[m], q))
    return out


def run_task(task: Task, transport: str = "thread") -> dict[str, Any]:
    """Run ``task`` and return its row (raises if a run does not finish). ``transport``: the
    simulated rig in a thread of the worker, or in a process of its own; the row does not
    depend on it."""
    definitions = definitions_for(dict(task.options), task.test)
    row: dict[str, Any] = {"key": task.key, "software": SOFTWARE_VERSION, "test": task.test,
                           "pilot_seed": task.pilot_seed, "realism": task.realism,
                           "seed": task.seed}
    row.update({k: dict(task.options).get(k) for k in OPTIONS})
    pilot_s = rig_s = 0.0
    stops, errors, frfs, pilots = {}, {}, {}, {}
    with tempfile.TemporaryDirectory(prefix="bdft-sweep-") as out, \
            open_session(sim="fast", seed=task.pilot_seed, realism=task.realism == "on",
                         transport=transport) as session:
        runner = TestRunner(session.rig, session.operator, out, seed=task.seed)
        fs = session.rig.config.fs_hz
        for test, d in definitions.items():
            k0 = session.rig.clock.k
            run = runner.run(d, {"code": f"virtual-{task.pilot_seed}"}, f"{task.key}-{test}")
            if run.state != "done":
                raise RuntimeError(f"{test}: {run.state}: {run.reason}")
            rig_s += (session.rig.clock.k - k0) / fs
            if d.setup.hand_on_grip:
                pilot_s += (run.k_excitation_off - run.k_excitation_on) / fs
            stops[test] = run.stop_reason
            pilot = session.sim.rig.pilot  # the pilot this test drew
            for name, frf in run.frfs.items():
                exact = exact_frfs(frf.freq_hz, session.physics, pilot)[name]
                errors.update(error_columns(name, frf.freq_hz, frf.hv, exact))
                frfs[name], pilots[name] = frf, pilot
        if task.test in CAMPAIGNS:  # H_ADM from CD and FDFT, against the FDFT pilot's
            f = frfs["h_fdft"].freq_hz
            adm = decompose(frfs["h_cd"], frfs["h_fdft"], frfs["h_b2fol"],
                            session.physics.lever.h_cdft).h_adm
            exact = exact_frfs(f, session.physics, pilots["h_fdft"])["h_adm"]
            errors.update(error_columns("h_adm", f, adm, exact))
    row.update({"pilot_s": pilot_s, "rig_s": rig_s,
                "stop_reasons": "; ".join(f"{t}: {s}" for t, s in stops.items())})
    row.update(errors)
    return row
