"""A study file: its protocol, its subjects (virtual or listed), tasks and sessions.

::

    name = "collective-2027"
    [protocol]            # the campaign options every campaign of the study runs with
    signal = "multisine"
    precision_db = 0.5
    averages = 30
    [population]          # simulated rig only: virtual pilots
    size = 20
    seed = 1
    [design]
    tasks = ["position", "relax", "force"]
    sessions = 2

Subjects measured on a real rig are listed instead (``[[subjects]]`` with ``code``, ``sex``,
``age_years``, ``mass_kg``, ``height_m``). A session runs CD once (it does not depend on the
pilot), then the pilot tests of every task, in an order counterbalanced across subjects
(:func:`task_order`).
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from analysis.pilot_model import PilotTask
from analysis.subject import AgeYears, HeightM, MassKg, Sex
from bench.toml_model import load_model
from protocols.campaign import PROTOCOLS
from protocols.definition import TestDefinition
from protocols.options import CampaignOptions

__all__ = ["PILOT_TESTS", "StudyError", "StudyFile", "check_protocol", "check_run", "load_study",
           "load_studies", "study_definitions", "task_order"]

#: The tests a session runs per task, in order; CD runs once before them.
PILOT_TESTS = ("fdft", "b2fol", "bdft")


class StudyError(ValueError):
    """A study file, or a campaign filed under it, that cannot run: said before anything moves."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Protocol(CampaignOptions):
    """The campaign options (:class:`~protocols.options.CampaignOptions`, spelled as the
    command line's; left out: the definition's own) and the simulated rig's realism."""

    realism: Literal["on", "off"] = Field("off", description="simulated rig only")


class Population(_Strict):
    size: int = Field(ge=1, le=1000)
    seed: int = 0


class ListedSubject(_Strict):
    code: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_.-]+$")
    sex: Sex
    age_years: AgeYears
    mass_kg: MassKg
    height_m: HeightM


class Design(_Strict):
    tasks: tuple[PilotTask, ...] = Field(min_length=1)
    sessions: int = Field(1, ge=1, le=20)

    @model_validator(mode="after")
    def _distinct(self) -> Design:
        if len(set(self.tasks)) != len(self.tasks):
            raise ValueError("tasks: each task once")
        return self


class StudyFile(_Strict):
    name: str = Field(min_length=1, max_length=80, pattern=r"^[A-Za-z0-9_.-]+$")
    ethics_protocol: str | None = Field(
        None, min_length=1, max_length=80, description="the ethics protocol (and version) its "
        "subjects consent to; the service's own if left out")
    protocol: Protocol = Protocol()
    population: Population | None = None
    subjects: tuple[ListedSubject, ...] = ()
    design: Design

    @model_validator(mode="after")
    def _who(self) -> StudyFile:
        if self.population is None and not self.subjects:
            raise ValueError("a study needs [population] (virtual pilots) or [[subjects]]")
        codes = [s.code for s in self.subjects]
        twice = sorted({c for c in codes if codes.count(c) > 1})
        if twice:
            raise ValueError(f"subjects: duplicate subject code(s) {', '.join(twice)}")
        return self


def load_study(path: str | Path) -> StudyFile:
    """Read and check a study file; :class:`StudyError` names the file and the key, and says
    when the protocol cannot run."""
    study = load_model(path, StudyFile, StudyError)
    try:
        study_definitions(study)
    except ValueError as exc:
        raise StudyError(f"{path}: protocol: {exc}") from None
    return study


def study_definitions(study: StudyFile) -> dict[str, TestDefinition]:
    """CD and the pilot tests with the study's protocol (``ValueError`` if it cannot run)."""
    return study.protocol.options().definitions(PROTOCOLS["separate"], protocol="separate")


def task_order(subject_index: int, session: int, tasks: tuple[PilotTask, ...]
               ) -> tuple[PilotTask, ...]:
    """The order of the tasks for a subject's session: the permutations of the tasks taken in
    turn across subjects (each order equally often when the number of subjects is a multiple
    of their number: 6 for three tasks), shifted by one per session."""
    orders = list(itertools.permutations(tasks))
    return orders[(subject_index + session - 1) % len(orders)]


def check_protocol(study: StudyFile, given: dict[str, Any], source: str) -> None:
    """A campaign filed under ``study`` runs its protocol: any option ``given`` (not None)
    that differs from it is refused, naming the option and both values."""
    want = study.protocol.options().model_dump()
    wrong = [f"{k} = {v!r} (the study's protocol says {want.get(k)!r})"
             for k, v in given.items() if v is not None and want.get(k) != v]
    if wrong:
        raise StudyError(f"{source}: a campaign of study {study.name!r} runs its protocol: "
                         + "; ".join(wrong))


def check_run(study: StudyFile, *, test: str, task: PilotTask | None, session: int,
              subject_code: str, options: dict[str, Any], source: str) -> None:
    """A run filed under ``study`` follows its protocol (:func:`check_protocol`), one of its
    tests, tasks and sessions, and (when it lists subjects) is one of its subjects'."""
    check_protocol(study, options, source)
    if test not in ("cd", *PILOT_TESTS):
        raise StudyError(f"{source}: study {study.name!r} runs cd, {', '.join(PILOT_TESTS)}: "
                         f"not {test}")
    if task is not None and test != "cd" and task not in study.design.tasks:
        raise StudyError(f"{source}: study {study.name!r} has the tasks "
                         f"{', '.join(study.design.tasks)}: not {task}")
    if session > study.design.sessions:
        raise StudyError(f"{source}: study {study.name!r} has {study.design.sessions} "
                         f"session(s): no session {session}")
    codes = [s.code for s in study.subjects]
    if codes and subject_code not in codes:
        raise StudyError(f"{source}: study {study.name!r} lists the subjects "
                         f"{', '.join(codes)}: not {subject_code!r}")


def load_studies(paths: tuple[Path, ...] | list[Path]) -> dict[str, StudyFile]:
    """Study files by name; two files of one name are refused."""
    studies: dict[str, StudyFile] = {}
    for path in paths:
        study = load_study(path)
        if study.name in studies:
            raise StudyError(f"{path}: a second study named {study.name!r}")
        studies[study.name] = study
    return studies
