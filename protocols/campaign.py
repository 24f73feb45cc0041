"""A campaign: the four tests of one subject in order, then the decomposition.

Writes the four runs (``<id>.mcap``, ``<id>.frf.json``), ``decomposition.json`` and
``report.html`` into the output folder.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from bench.analysis.decomposition import Comparison, Decomposition, compare, decompose
from bench.analysis.lever import LeverParams
from protocols.definition import TEST_NAMES, TestDefinition
from protocols.runner import RunResult, TestRunner

__all__ = ["CampaignResult", "decompose_runs", "decomposition_document", "run_campaign"]

_BAND_KEYS = {"0.5-4 Hz": "0.5-4", "4-7.5 Hz": "4-7.5", "0.5-7.5 Hz": "0.5-7.5"}


@dataclass
class CampaignResult:
    runs: dict[str, RunResult] = field(default_factory=dict)
    decomposition: Decomposition | None = None
    comparison: Comparison | None = None
    decomposition_path: Path | None = None
    report_path: Path | None = None

    @property
    def complete(self) -> bool:
        return all(self.runs.get(t) is not None and self.runs[t].state == "done"
                   for t in TEST_NAMES)


def _c(z: np.ndarray) -> dict[str, list[float]]:
    return {"re": np.real(z).tolist(), "im": np.imag(z).tolist()}


def decomposition_document(result: CampaignResult) -> dict[str, Any]:
    d, cmp = result.decomposition, result.comparison
    assert d is not None and cmp is not None
    runs = result.runs
    return {
        "freq_hz": d.freq_hz.tolist(),
        "h_cd": _c(d.h_cd), "h_fdft": _c(d.h_fdft), "h_b2fol": _c(d.h_b2fol),
        "h_cdft": _c(d.h_cdft), "h_adm": _c(d.h_adm),
        "h_bdft_direct": _c(runs["bdft"].frf.hv), "h_bdft_reconstructed": _c(d.h_bdft),
        "coherence": {t: runs[t].frf.coherence.tolist() for t in TEST_NAMES},
        "errors": {_BAND_KEYS[name]: {"max_db": b.max_abs_mag_db, "rms_db": b.rms_mag_db,
                                      "max_deg": b.max_abs_phase_deg,
                                      "rms_deg": b.rms_phase_deg}
                   for name, b in cmp.bands.items()},
        "runs": {t: runs[t].run_id for t in TEST_NAMES},
    }


def decompose_runs(result: CampaignResult, lever: LeverParams = LeverParams()) -> None:
    """Fill ``result.decomposition`` and ``result.comparison`` from its four done runs."""
    frf = {t: result.runs[t].frf for t in TEST_NAMES}
    result.decomposition = decompose(frf["cd"], frf["fdft"], frf["b2fol"], lever.h_cdft)
    result.comparison = compare(frf["bdft"], result.decomposition.h_bdft,
                                frf["bdft"].freq_hz, frf["bdft"].coherence)


def run_campaign(runner: TestRunner, definitions: dict[str, TestDefinition],
                 subject: dict[str, Any], *, lever: LeverParams = LeverParams(),
                 run_prefix: str = "run", on_test: Callable[[str], None] | None = None,
                 exact: dict[str, np.ndarray] | None = None) -> CampaignResult:
    """Run CD, FDFT, B2FOL, BDFT; stop at the first that does not finish; decompose."""
    result = CampaignResult()
    out = runner.out_dir
    for test in TEST_NAMES:
        if on_test:
            on_test(test)
        run = runner.run(definitions[test], subject, f"{run_prefix}-{test}")
        result.runs[test] = run
        if run.state != "done":
            return result
    decompose_runs(result, lever)
    result.decomposition_path = out / "decomposition.json"
    result.decomposition_path.write_text(json.dumps(decomposition_document(result)))
    from bench.report import write_report

    result.report_path = write_report(result, subject, out / "report.html", exact=exact)
    return result
