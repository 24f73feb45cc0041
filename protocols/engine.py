"""A small engine that executes a run's plan (Bluesky-style: the plan says what, the engine how).

A :class:`Plan` is two sequences of :class:`Step`: the steps proper, and the clean-up steps
the engine runs whatever happened (ramp the excitation down, close the recording). Between
steps the engine checks for an operator abort; inside, the steps run the full abort checks
(:meth:`RunContext.check_aborts`) once per clock step. A step stops the run by raising
:class:`~protocols.aborts.Abort` (or a driver's fault); the run then ends ``aborted`` if it
had entered an exciting state (:data:`~protocols.states.EXCITING`) and ``failed`` if not,
with the exception's message as its reason.

:class:`RunContext` is the state of one run that the steps share: the rig, the recorder, the
result being filled in and the run's :class:`~protocols.states.RunStateMachine`; every state
it enters is recorded on ``/state`` and announced to ``on_event``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from analysis.pilot_model import PilotTask
from drivers.can_layer import RigLinkLost
from drivers.platform import PlatformError
from drivers.rig import RigConnection
from drivers.shaker import ShakerError
from protocols.aborts import Abort, operator_problem, rig_problem
from protocols.acquisition import AcquiredFRFs, RunExcitation
from protocols.definition import Setup, TestDefinition
from protocols.operator import Operator
from protocols.recording import RunRecorder
from protocols.result import RunResult
from protocols.states import EXCITING, RunState, RunStateMachine

if TYPE_CHECKING:
    from protocols.pilot_display import PilotDisplay

__all__ = ["RUN_ENDING_ERRORS", "Plan", "RunContext", "RunEngine", "Step"]

#: What ends a run as aborted or failed (anything else is a bug: it is raised after clean-up).
RUN_ENDING_ERRORS = (Abort, ShakerError, PlatformError, RigLinkLost)


@dataclass(frozen=True)
class Step:
    """One step of a plan: its name (for the reader and the traceback) and what it does."""

    name: str
    run: Callable[[RunContext], None]


@dataclass(frozen=True)
class Plan:
    test: str
    steps: tuple[Step, ...]
    cleanup: tuple[Step, ...]

    def describe(self) -> str:
        return " → ".join(s.name for s in (*self.steps, *self.cleanup))


@dataclass
class RunContext:
    """What the steps of one run share."""

    rig: RigConnection
    operator: Operator
    definition: TestDefinition
    recorder: RunRecorder
    result: RunResult
    subject: dict[str, Any]
    out_dir: Path
    task: PilotTask | None = None  #: what the pilot was told to do (None: hands off)
    seed: int = 0
    on_event: Callable[[dict], None] = lambda e: None
    abort_event: threading.Event = field(default_factory=threading.Event)
    extra_checks: Callable[[], str | None] | None = None
    trail: Callable[[], list[dict[str, Any]]] | None = None
    machine: RunStateMachine = field(default_factory=RunStateMachine)
    excitation: RunExcitation | None = None  #: set once an actuator is about to start
    acquisition: AcquiredFRFs | None = None  #: set once the control has converged
    display: PilotDisplay | None = None  #: what the pilot sees, held by this run

    @property
    def state(self) -> RunState:
        return self.machine.state

    def enter(self, state: RunState, detail: str = "") -> None:
        """Enter ``state`` (refused if the table does not allow it), record and announce it."""
        self.machine.enter(state)
        k = self.rig.clock.k
        self.recorder.write("/state", k, {"k": k, "state": state, "detail": detail})
        self.on_event({"type": "state", "state": state, "detail": detail, "k": k})

    def check_aborts(self) -> None:
        actuators = self.excitation.actuators if self.excitation is not None else ()
        reason = rig_problem(self.rig, self.abort_event, actuators, self.extra_checks)
        if reason:
            raise Abort(reason)

    def perform(self, step: str, setup: Setup) -> None:
        """Have the operator carry out ``step``; declining it stops the run."""
        if not self.operator.perform(step, setup, self.task):
            raise Abort(f"operator declined step: {step}")
        k = self.rig.clock.k
        self.recorder.write("/operator", k, {"k": k, "step": step,
                                             "confirmed_by": self.operator.name})


class RunEngine:
    """Executes a :class:`Plan` in a :class:`RunContext` and sets the run's outcome."""

    def execute(self, plan: Plan, ctx: RunContext) -> RunResult:
        result = ctx.result
        try:
            for step in plan.steps:
                reason = operator_problem(ctx.abort_event)
                if reason:
                    raise Abort(reason)
                step.run(ctx)
            result.state = RunState.DONE
        except RUN_ENDING_ERRORS as exc:
            excited = any(s in EXCITING for s in ctx.machine.history)
            result.state = RunState.ABORTED if excited else RunState.FAILED
            result.reason = str(exc)
            result.k_abort = ctx.rig.clock.k
        finally:
            _run_all(plan.cleanup, ctx)
        return result


def _run_all(steps: tuple[Step, ...], ctx: RunContext) -> None:
    """Every step, even after one raised; the first exception is raised at the end."""
    error: BaseException | None = None
    for step in steps:
        try:
            step.run(ctx)
        except BaseException as exc:  # noqa: BLE001 - re-raised below, after the rest
            error = error or exc
    if error is not None:
        raise error
