"""A campaign: the tests of one subject in order, then the decomposition.

Two protocols give the four FRFs the decomposition needs (H_CD, H_FDFT, H_B2FOL, H_BDFT):

- ``separate`` (the paper's): CD, FDFT, B2FOL, BDFT, one run each;
- ``combined``: CD, B2FOL and ``fdbt``, whose one run gives H_FDFT and the direct H_BDFT in
  the same neuromuscular state — two runs with the pilot's hand on the grip instead of three.

Writes the runs (``<id>.mcap``, FRF JSON), ``decomposition.json`` (with its ``protocol``) and
``report.html`` into the output folder.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Sequence
from typing import Any, Callable

import numpy as np

from analysis import strict_json
from analysis.decomposition import (
    DEFAULT_BANDS_HZ,
    Comparison,
    Decomposition,
    compare,
    decompose,
)
from analysis.lever import LeverParams
from analysis.pilot_model import PilotTask
from protocols.definition import (
    CAMPAIGN_PROTOCOLS,
    TEST_NAMES,
    TestDefinition,
    builtin_definitions,
)
from protocols.runner import DEFAULT_TASK, RunResult, TestRunner
from protocols.states import RunState

__all__ = ["PROTOCOLS", "CampaignResult", "campaign_excitation", "decompose_runs",
           "decomposition_document", "run_campaign"]

#: The tests each campaign protocol runs, in order.
PROTOCOLS = CAMPAIGN_PROTOCOLS


def _sources(protocol: str) -> dict[str, tuple[str, str]]:
    """Where each FRF of the decomposition (named by the separate test that defines it) comes
    from in ``protocol``: (test, FRF name in that run)."""
    defs = builtin_definitions()
    frf_names = {t: [p.frf_name for p in defs[t].parts] for t in PROTOCOLS[protocol]}
    return {role: next((t, name) for t, names in frf_names.items()
                       for name in names if name == defs[role].test.frf_name)
            for role in TEST_NAMES}


_SOURCES = {p: _sources(p) for p in PROTOCOLS}

#: decomposition.json's key of each band: its name without the unit
_BAND_KEYS = {name: name.removesuffix(" Hz") for name, _, _ in DEFAULT_BANDS_HZ}


@dataclass
class CampaignResult:
    runs: dict[str, RunResult] = field(default_factory=dict)
    protocol: str = "separate"
    decomposition: Decomposition | None = None
    comparison: Comparison | None = None
    notes: list[str] = field(default_factory=list)  #: what the campaign changed, and why
    decomposition_path: Path | None = None

    @property
    def complete(self) -> bool:
        return all(self.runs.get(t) is not None and self.runs[t].state == RunState.DONE
                   for t in PROTOCOLS[self.protocol])

    @property
    def frfs(self) -> dict[str, Any]:
        """The four FRFs by the separate test that defines each (cd, fdft, b2fol, bdft)."""
        out = {}
        for role, (test, name) in _SOURCES[self.protocol].items():
            run = self.runs[test]
            out[role] = run.frfs.get(name, run.frf)
        return out

    @property
    def run_ids(self) -> dict[str, str]:
        """The run each of the four FRFs comes from."""
        return {role: self.runs[test].run_id
                for role, (test, _) in _SOURCES[self.protocol].items()}


def _c(z: np.ndarray) -> dict[str, list[float]]:
    return {"re": np.real(z).tolist(), "im": np.imag(z).tolist()}


def decomposition_document(result: CampaignResult) -> dict[str, Any]:
    d, cmp = result.decomposition, result.comparison
    assert d is not None and cmp is not None
    frfs = result.frfs
    return {
        "protocol": result.protocol,
        "freq_hz": d.freq_hz.tolist(),
        "h_cd": _c(d.h_cd), "h_fdft": _c(d.h_fdft), "h_b2fol": _c(d.h_b2fol),
        "h_cdft": _c(d.h_cdft), "h_adm": _c(d.h_adm),
        "h_bdft_direct": _c(frfs["bdft"].hv), "h_bdft_reconstructed": _c(d.h_bdft),
        "coherence": {t: frfs[t].coherence.tolist() for t in TEST_NAMES},
        "errors": {_BAND_KEYS[name]: {"max_db": b.max_abs_mag_db, "rms_db": b.rms_mag_db,
                                      "max_deg": b.max_abs_phase_deg,
                                      "rms_deg": b.rms_phase_deg}
                   for name, b in cmp.bands.items()},
        "runs": result.run_ids,
        "notes": result.notes,
    }


def campaign_excitation(d: TestDefinition, **excitation: Any) -> tuple[TestDefinition, str]:
    """``d`` with a campaign's excitation options (as :meth:`TestDefinition.with_excitation`).
    A test whose definition refuses the random test's peak (``peak_refused``: CD) plays at
    equal rms instead; the note says so (empty when nothing was changed)."""
    if excitation.get("match") == "peak" and d.excitation.peak_refused:
        note = (f"{d.name}: multisine at the random test's rms, not its peak "
                f"({d.excitation.peak_refused})")
        return d.with_excitation(**{**excitation, "match": "rms"}), note
    return d.with_excitation(**excitation), ""


def decompose_runs(result: CampaignResult, lever: LeverParams = LeverParams()) -> None:
    """Fill ``result.decomposition`` and ``result.comparison`` from its four done runs."""
    frf = result.frfs
    result.decomposition = decompose(frf["cd"], frf["fdft"], frf["b2fol"], lever.h_cdft)
    result.comparison = compare(frf["bdft"], result.decomposition.h_bdft,
                                frf["bdft"].freq_hz, frf["bdft"].coherence)


def run_campaign(runner: TestRunner, definitions: dict[str, TestDefinition],
                 subject: dict[str, Any], *, lever: LeverParams = LeverParams(),
                 run_prefix: str = "run", on_test: Callable[[str], None] | None = None,
                 protocol: str = "separate", notes: Sequence[str] = (),
                 task: PilotTask = DEFAULT_TASK, context: dict[str, Any] | None = None
                 ) -> CampaignResult:
    """Run the protocol's tests (:data:`PROTOCOLS`); stop at the first that does not finish;
    decompose and write ``decomposition.json``. The pilot tests run with ``task``; every run
    is filed with ``context`` and the campaign's name, ``run_prefix`` (``campaign``). The caller draws the report (:func:`bench.report.write_report`)."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown campaign protocol {protocol!r}: one of {', '.join(PROTOCOLS)}")
    result = CampaignResult(protocol=protocol, notes=list(notes))
    out = runner.out_dir
    # the campaign each run belongs to: what pairs its FRFs again (bench predict --campaign)
    context = {**(context or {}), "campaign": run_prefix}
    for test in PROTOCOLS[protocol]:
        if on_test:
            on_test(test)
        run = runner.run(definitions[test], subject, f"{run_prefix}-{test}", task=task,
                         context=context)
        result.runs[test] = run
        if run.state != "done":
            return result
    decompose_runs(result, lever)
    result.decomposition_path = out / "decomposition.json"
    result.decomposition_path.write_text(strict_json.dumps(decomposition_document(result)))
    return result
