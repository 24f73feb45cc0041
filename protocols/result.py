"""What one run produced: its outcome, its estimates and the files it wrote.

One field per fact. A test with several FRFs (the combined test) fills each mapping with one
entry per FRF, the test's first FRF first; ``frf``, ``frf_path`` and ``crest_factor`` are
that first entry, for the tests that have one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis.exposure import Exposure
from analysis.frf_io import AnyFRF
from analysis.pilot_model import PilotTask
from protocols.states import RunState
from protocols.version import SOFTWARE_VERSION

__all__ = ["RunResult"]


@dataclass
class RunResult:
    run_id: str
    test: str
    state: RunState  #: done / aborted / failed
    reason: str = ""
    task: PilotTask | None = None  #: what the pilot was told to do (None: hands off)
    #: where the run is filed beyond its subject: study name, session number …
    context: dict[str, Any] = field(default_factory=dict)
    control: list[dict] = field(default_factory=list)
    recording: Path | None = None
    started_at: str = ""
    k_abort: int | None = None
    k_excitation_on: int | None = None
    k_excitation_off: int | None = None
    stop_reason: str = ""
    frfs: dict[str, AnyFRF] = field(default_factory=dict)  #: FRF name → final estimate
    frf_paths: dict[str, Path] = field(default_factory=dict)  #: FRF name → its JSON file
    #: controlled channel → crest factor while acquiring (None if never measured)
    crest_factors: dict[str, float | None] = field(default_factory=dict)
    #: the seat vibration it exposed its subject to, from what was recorded (None: the seat
    #: never moved)
    exposure: Exposure | None = None
    #: the platform axis the seat moved along (a test moving the seat alone; else None): the
    #: first of ``axes``
    axis: str | None = None
    #: every axis it moved along at once, when more than one (each has its own FRF)
    axes: tuple[str, ...] = ()

    @property
    def frf(self) -> AnyFRF | None:
        """The test's first FRF."""
        return next(iter(self.frfs.values()), None)

    @property
    def frf_path(self) -> Path | None:
        return next(iter(self.frf_paths.values()), None)

    @property
    def crest_factor(self) -> float | None:
        """Of the first controlled channel."""
        return next(iter(self.crest_factors.values()), None)

    def run_doc(self, subject: dict[str, Any], lever: dict[str, Any]) -> dict[str, Any]:
        """What an FRF file says of its run: which, whose, in which task and study, how it
        ended, on which lever."""
        return {"id": self.run_id, "test": self.test, "subject": subject,
                "task": None if self.task is None else str(self.task),
                "context": self.context, "started_at": self.started_at, "outcome": self.state,
                "reason": self.reason, "axis": self.axis,
                **({"axes": list(self.axes)} if len(self.axes) > 1 else {}),
                "software": SOFTWARE_VERSION, "lever": lever}
