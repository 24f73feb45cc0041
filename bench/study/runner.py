"""Run a study's sessions: on the simulated rig every virtual pilot's every session (one after
another or on a dask cluster), on a real rig one session at a time.

A session is filed in ``DIR/<subject>/session-<n>/``: its runs (``.mcap``, FRF JSON), and
``session.json`` saying which run gave which FRF, the task order, the lever and — on the
simulated rig — the session's true pilot per task (``truth``), for the report to score fits.
"""

from __future__ import annotations

import json

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis import strict_json
from analysis.pilot_model import PilotTask
from analysis.subject import Anthropometry
from bench.session import Session, open_session
from bench.study.design import PILOT_TESTS, StudyFile, study_definitions, task_order
from protocols.definition import TestDefinition
from protocols.exposure import ExposureGuard
from protocols.runner import TestRunner
from protocols.version import SOFTWARE_VERSION
from sim_hw.model.params import Subject
from sim_hw.model.population import VirtualPilot, draw_population, session_factors

__all__ = ["SESSION_FILE", "SessionFailed", "run_session", "run_study", "session_definitions",
           "session_dir", "session_plan"]

SESSION_FILE = "session.json"


class SessionFailed(RuntimeError):
    """A run of a session did not finish; the runs before it stay filed."""


def session_dir(out: Path, code: str, session: int) -> Path:
    return out / code / f"session-{session}"


def session_plan(order: tuple[PilotTask, ...]) -> list[tuple[str, PilotTask | None]]:
    """A session's runs: CD, then the pilot tests of each task in ``order``."""
    return [("cd", None), *((t, task) for task in order for t in PILOT_TESTS)]


def session_definitions(study: StudyFile, order: tuple[PilotTask, ...]
                        ) -> list[TestDefinition]:
    """The definition of each run of a session, in order."""
    definitions = study_definitions(study)
    return [definitions[test] for test, _ in session_plan(order)]


def run_session(study: StudyFile, session: Session, code: str, anthropometry: Anthropometry,
                session_no: int, order: tuple[PilotTask, ...], out: Path, *, seed: int = 0,
                truth: dict[str, Any] | None = None,
                on_test: Callable[[str], None] | None = None,
                exposure: ExposureGuard | None = None) -> dict[str, Any]:
    """CD, then the pilot tests of each task in ``order``, on ``session``'s rig; writes and
    returns the session document. :class:`SessionFailed` when a run does not finish;
    :class:`~protocols.exposure.ExposurePastLimit`, before anything moves, when the
    session's exposure bound would take the subject (``exposure``'s) past a daily limit."""
    folder = session_dir(out, code, session_no)
    definitions = study_definitions(study)
    plan = session_plan(order)
    if exposure is not None:
        exposure.admit(session_definitions(study, order))
    runner = TestRunner(session.rig, session.operator, folder, seed=seed,
                        display=session.display, exposure=exposure)
    context = {"study": study.name, "session": session_no}
    who = {"code": code, **anthropometry.model_dump()}
    fs, k0 = session.rig.config.fs_hz, session.rig.clock.k
    runs: dict[str, Any] = {}
    pilot_s = 0.0
    for test, task in plan:
        run_id = f"{code}-s{session_no}-{test}" if task is None \
            else f"{code}-s{session_no}-{task}-{test}"
        if on_test:
            on_test(run_id)
        run = runner.run(definitions[test], who, run_id, task=task, context=context)
        if run.state != "done":
            raise SessionFailed(f"{run_id}: {run.state}: {run.reason}")
        if task is not None:
            pilot_s += (run.k_excitation_off - run.k_excitation_on) / fs
        entry = {"run": run_id, "frf": run.frf_path.name, "stop_reason": run.stop_reason}
        if task is None:
            runs[test] = entry
        else:
            runs.setdefault(str(task), {})[test] = entry
    doc = {"study": study.name, "software": SOFTWARE_VERSION,
           "subject": who, "session": session_no, "task_order": [str(t) for t in order],
           "protocol": study.protocol.model_dump(), "lever": session.rig.config.lever.model_dump(),
           "runs": runs, "truth": truth, "pilot_s": pilot_s,
           "rig_s": (session.rig.clock.k - k0) / fs}
    tmp = folder / f".{SESSION_FILE}.tmp"  # whole or not at all: a resume trusts it
    tmp.write_text(strict_json.dumps(doc))
    tmp.replace(folder / SESSION_FILE)
    return doc


def simulated_session(study_doc: dict[str, Any], pilot_doc: dict[str, Any], session_no: int,
                      out: str) -> dict[str, Any]:
    """One virtual pilot's session on an embedded simulated rig (what a worker runs; plain
    documents in and out, so that it pickles)."""
    study = StudyFile.model_validate(study_doc)
    pilot = VirtualPilot.model_validate(pilot_doc)
    population = study.population
    assert population is not None
    order = task_order(pilot.index, session_no, study.design.tasks)
    seed = (population.seed * 1_000_003 + pilot.index * 1009 + session_no) % 2**31
    factors = session_factors(pilot, session_no, population.seed)
    with open_session(sim="fast", seed=seed, realism=study.protocol.realism == "on",
                      subject=Subject(**pilot.anthropometry.model_dump()),
                      neuromuscular=factors) as session:
        assert session.physics is not None
        truth = {str(t): session.physics.pilot_for(t).model_dump() for t in study.design.tasks}
        return run_session(study, session, pilot.code, pilot.anthropometry, session_no, order,
                           Path(out), seed=seed, truth=truth)


@dataclass
class StudyRun:
    done: list[str] = field(default_factory=list)  #: sessions run this time
    skipped: list[str] = field(default_factory=list)  #: filed before (resume)
    failed: dict[str, str] = field(default_factory=dict)
    #: filed before by another software version or protocol: run again (resume)
    stale: list[str] = field(default_factory=list)


def _filed_as_now(path: Path, study: StudyFile) -> bool | None:
    """Whether the session document at ``path`` was filed by this software version under
    this study's protocol (None: there is none)."""
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    protocol = json.loads(strict_json.dumps(study.protocol.model_dump()))
    return doc.get("software") == SOFTWARE_VERSION and doc.get("protocol") == protocol


def _jobs(study: StudyFile, out: Path, resume: bool
          ) -> tuple[list[tuple], list[str], list[str]]:
    """The sessions to run, those filed before, and those filed before by another software
    version or protocol (run again)."""
    assert study.population is not None
    todo, skipped, stale = [], [], []
    for pilot in draw_population(study.population.size, study.population.seed):
        for s in range(1, study.design.sessions + 1):
            name = f"{pilot.code}/session-{s}"
            now = _filed_as_now(session_dir(out, pilot.code, s) / SESSION_FILE, study) \
                if resume else None
            if now:
                skipped.append(name)
                continue
            if now is False:
                stale.append(name)
            todo.append((name, pilot, s))
    return todo, skipped, stale


def run_study(study: StudyFile, out: Path, *, client=None, resume: bool = False,
              on_done: Callable[[str, str | None], None] | None = None) -> StudyRun:
    """Every virtual pilot's every session; on ``client`` (a dask client) when given, else
    one after another. A failed session is reported and the others go on."""
    if study.population is None:
        raise ValueError("run_study runs virtual pilots: the study has no [population]")
    out.mkdir(parents=True, exist_ok=True)
    todo, skipped, stale = _jobs(study, out, resume)
    result = StudyRun(skipped=skipped, stale=stale)
    study_doc = study.model_dump(mode="json")
    args = [(name, (study_doc, p.model_dump(mode="json"), s, str(out))) for name, p, s in todo]

    def settle(name: str, error: str | None) -> None:
        (result.failed.__setitem__(name, error) if error else result.done.append(name))
        if on_done:
            on_done(name, error)

    if client is None:
        for name, a in args:
            try:
                simulated_session(*a)
                settle(name, None)
            except Exception as exc:  # noqa: BLE001 - reported, the study goes on
                settle(name, f"{type(exc).__name__}: {exc}")
        return result
    from distributed import as_completed

    futures = {client.submit(simulated_session, *a, key=f"study-{study.name}-{name}",
                             pure=False): name for name, a in args}
    for fut in as_completed(futures):
        try:
            fut.result()
            settle(futures[fut], None)
        except Exception as exc:  # noqa: BLE001
            settle(futures[fut], f"{type(exc).__name__}: {exc}")
    return result

