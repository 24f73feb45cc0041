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
from pydantic import (BaseModel, ConfigDict, Field, ValidationError, ValidationInfo,
                      field_validator)

from bench.toml_model import load_model
from protocols.campaign import PROTOCOLS
from protocols.definition import ALL_TESTS, Axis, TestDefinition
from protocols.options import OPTION_NAMES, CampaignOptions

__all__ = ["OPTIONS", "SweepError", "SweepFile", "Task", "definitions_for", "design",
           "load_sweep"]

#: The campaign options a sweep may vary, spelled as the command line's (``--record-s`` …).
OPTIONS = OPTION_NAMES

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

    averages: list[int] | None = Field(None, min_length=1)
    record_s: list[float] | None = Field(None, min_length=1)
    overlap: list[float] | None = Field(None, min_length=1)
    level: list[float] | None = Field(None, min_length=1)
    signal: list[Literal["random", "multisine"]] | None = Field(None, min_length=1)
    lines: list[Literal["all", "random-odd"]] | None = Field(None, min_length=1)
    match: list[Literal["rms", "peak"]] | None = Field(None, min_length=1)
    precision_db: list[float] | None = Field(None, min_length=1)
    precision_deg: list[float] | None = Field(None, min_length=1)
    axis: list[Axis] | None = Field(None, min_length=1)
    axes: list[str] | None = Field(None, min_length=1, description="each comma-separated")

    @field_validator(*OPTION_NAMES)
    @classmethod
    def _each_value_allowed(cls, values: list | None, info: ValidationInfo) -> list | None:
        """Each value as :class:`~protocols.options.CampaignOptions` allows it alone."""
        for v in values or ():
            try:
                CampaignOptions.check_value(info.field_name, v)
            except ValidationError as exc:
                why = exc.errors(include_url=False)[0]["msg"].removeprefix("Value error, ")
                raise ValueError(f"{v!r}: {why}") from None
        return values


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
    """The definitions a task runs (one test, or a campaign's), with its options;
    ``ValueError`` when a combination cannot run."""
    chosen = CampaignOptions.parse(options)
    if test in CAMPAIGNS:
        return chosen.definitions(PROTOCOLS[CAMPAIGNS[test]], protocol=CAMPAIGNS[test])
    return chosen.definitions([test])
