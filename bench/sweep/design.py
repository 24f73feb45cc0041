"""A sweep file and its design: every task's parameters, key and seed.

A task's key is a hash of its parameters (options, pilot seed, realism, test), and its seed
derives from that key, never from its place in the design: editing a design keeps every
finished row valid, and a task gives the same row wherever it runs.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from bench.toml_model import load_model
from protocols.campaign import PROTOCOLS, campaign_excitation
from icd.defaults import FS_HZ
from protocols.definition import ALL_TESTS, TestDefinition, load_definition

__all__ = ["OPTIONS", "SweepError", "SweepFile", "Task", "definitions_for", "design",
           "load_sweep"]

#: The campaign options a sweep may vary, spelled as the command line's (``--record-s`` …).
OPTIONS = ("signal", "averages", "record_s", "precision_db", "match", "level", "lines")

#: what a task runs: one test, the separate campaign, or the combined one (CD, B2FOL, fdbt)
CAMPAIGNS = {"campaign": "separate", "combined": "combined"}
RUNNABLE = (*ALL_TESTS, *CAMPAIGNS)


class SweepError(ValueError):
    """A sweep file or design that cannot run, said before any task is sent."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Grid(_Strict):
    """Values of each option; the design is every combination (an option left out keeps the
    test definition's own value)."""

    signal: list[Literal["random", "multisine"]] | None = Field(None, min_length=1)
    averages: list[int] | None = Field(None, min_length=1)
    record_s: list[float] | None = Field(None, min_length=1)
    precision_db: list[float] | None = Field(None, min_length=1)
    match: list[Literal["rms", "peak"]] | None = Field(None, min_length=1)
    level: list[float] | None = Field(None, min_length=1)
    lines: list[Literal["all", "random-odd"]] | None = Field(None, min_length=1)

    @model_validator(mode="after")
    def _in_range(self) -> Grid:
        bounds = {"averages": (2, 600), "record_s": (2.0, 100.0), "precision_db": (0.01, 20.0),
                  "level": (1e-6, 20.0)}
        for key, (lo, hi) in bounds.items():
            for v in getattr(self, key) or ():
                if not lo <= v <= hi:
                    raise ValueError(f"{key}: {v} is outside [{lo:g}, {hi:g}]")
        return self


class RandomDesign(_Strict):
    """Instead of every combination: ``n`` of them drawn with the sweep's seed."""

    n: int = Field(ge=1, le=100_000)


class Pilots(_Strict):
    seeds: list[int] = Field(min_length=1, description="one virtual pilot per seed")
    realism: list[Literal["on", "off"]] = Field(["off"], min_length=1)


class Run(_Strict):
    tests: list[Literal[RUNNABLE]] = Field(min_length=1)  # type: ignore[valid-type]


class SweepFile(_Strict):
    name: str = Field(min_length=1, max_length=80)
    seed: int = 0
    grid: Grid = Grid()
    random: RandomDesign | None = None
    pilots: Pilots
    run: Run


def load_sweep(path: str | Path) -> SweepFile:
    """Read and check a sweep file; :class:`SweepError` names the file and the key."""
    return load_model(path, SweepFile, SweepError)


@dataclass(frozen=True)
class Task:
    """One virtual test or campaign: the options it runs with, its pilot, realism and test."""

    options: tuple[tuple[str, Any], ...]
    pilot_seed: int
    realism: str
    test: str

    def params(self) -> dict[str, Any]:
        return {"options": dict(self.options), "pilot_seed": self.pilot_seed,
                "realism": self.realism, "test": self.test}

    @property
    def key(self) -> str:
        """16 hex digits of the SHA-256 of the parameters' canonical JSON."""
        text = json.dumps(self.params(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def seed(self) -> int:
        """The excitation's and the simulated rig's seed, from the key."""
        return int(self.key[:8], 16) % 2**31


def design(sweep: SweepFile, source: str = "sweep") -> list[Task]:
    """Every task of the sweep, in a stable order; an empty design is refused."""
    axes = {k: v for k in OPTIONS if (v := getattr(sweep.grid, k)) is not None}
    combos = [tuple(zip(axes, values)) for values in itertools.product(*axes.values())]
    tasks = [Task(options, seed, realism, test) for options in combos
             for seed in sweep.pilots.seeds for realism in sweep.pilots.realism
             for test in sweep.run.tests]
    if sweep.random is not None:
        rng = np.random.default_rng(sweep.seed)
        pick = rng.choice(len(tasks), size=min(sweep.random.n, len(tasks)), replace=False)
        tasks = [tasks[i] for i in sorted(pick)]
    if not tasks:
        raise SweepError(f"{source}: the design is empty")
    for options in dict.fromkeys(t.options for t in tasks):  # each combination can run
        for test in sweep.run.tests:
            try:
                definitions_for(dict(options), test)
            except ValueError as exc:
                given = ", ".join(f"{k} = {v!r}" for k, v in options)
                raise SweepError(f"{source}: {test} with {given or 'the defaults'}: {exc}") \
                    from None
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise SweepError(f"{source}: the design repeats a task (a value listed twice?)")
    return tasks


def definitions_for(options: dict[str, Any], test: str) -> dict[str, TestDefinition]:
    """The definitions a task runs (one test, or a campaign's four), with its options;
    ``ValueError`` when a combination cannot run."""
    campaign = test in CAMPAIGNS
    tests = PROTOCOLS[CAMPAIGNS[test]] if campaign else (test,)
    acquisition = {k: options.get(k) for k in ("averages", "record_s", "precision_db")}
    excitation = {"signal": options.get("signal"), "match": options.get("match"),
                  "lines": options.get("lines"), "level_rms": options.get("level")}
    if (excitation["match"] or excitation["lines"]) and excitation["signal"] is None:
        excitation["signal"] = "multisine"
    out = {}
    for t in tests:
        d = load_definition(t).with_acquisition(**acquisition)
        if campaign and t == "fdbt" and excitation["signal"] is None:
            excitation = {**excitation, "signal": "multisine"}  # it measures with multisines
        out[t] = campaign_excitation(d, **excitation)[0] if campaign \
            else d.with_excitation(**excitation)
        problem = out[t].problem_at(FS_HZ)
        if problem:
            raise ValueError(problem)
    return out
