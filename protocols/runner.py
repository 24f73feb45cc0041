"""Runs one test: the public entry point over the plan (:mod:`protocols.plan`) and the engine
(:mod:`protocols.engine`).

A test runs as :func:`~protocols.plan.plan_for` its definition says, through the states of
:mod:`protocols.states`. Every abort — operator, e-stop, lost node, gap in the data, control
outside its abort band, a limit, a shaker or platform fault, lost link to the rig — ramps the
excitation down (it is off within 300 ms of rig time of the cause: abort checks run every
0.1 s step and the ramp lasts 0.1 s), closes the recording so it stays readable, and records
the reason. A run ends ``done``, ``aborted`` (with the excitation started) or ``failed``.

What is played and how it is corrected is the drive loop's business (random or multisine,
``protocols/drives.py``); the estimator follows it (Welch or periodic). Acquisition stops at
``averages`` or, with ``precision_db``, as soon as every line's 95 % bounds are that tight.

Before a test that moves the seat, the runner's :class:`~protocols.exposure.ExposureGuard`
(when it has one: every path with a person on the seat) refuses it if its exposure bound would
take the subject past a daily limit; after it, whatever its outcome, the guard files what the
seat accelerometer recorded, W_k-weighted block by block.

The runner only knows the drivers and the run's clock; whether the rig is simulated is the
clock's business (and the operator's, who may be the simulated one).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any, Callable

from analysis.exposure import ExposureMeter
from analysis.pilot_model import PilotTask
from drivers.rig import RigConnection
from protocols.aborts import Abort
from protocols.acquisition import estimate_summary
from protocols.definition import TestDefinition
from protocols.engine import RunContext, RunEngine
from protocols.exposure import ExposureGuard, ExposurePastLimit, moves_seat, seat_motion
from protocols.operator import Operator
from protocols.pilot_display import PilotDisplay
from protocols.plan import plan_for
from protocols.recording import RunRecorder
from protocols.result import RunResult
from protocols.states import RunState

__all__ = ["DEFAULT_TASK", "Abort", "RunResult", "TestRunner", "estimate_summary"]

#: The task of a pilot test when the caller names none.
DEFAULT_TASK = PilotTask.RELAX


class TestRunner:
    """Runs one :class:`TestDefinition` on a :class:`RigConnection`."""

    __test__ = False

    def __init__(self, rig: RigConnection, operator: Operator, out_dir: str | Path, *,
                 seed: int = 0, on_event: Callable[[dict], None] | None = None,
                 abort_event: threading.Event | None = None,
                 display: PilotDisplay | None = None,
                 exposure: ExposureGuard | None = None) -> None:
        """``display``: the pilot's display, which each run holds while it runs;
        ``exposure``: the subject's exposure guard (None: nobody on the seat, as for virtual
        pilots)."""
        self.rig = rig
        self.display = display
        self.exposure = exposure
        self.operator = operator
        self.out_dir = Path(out_dir)
        self.seed = seed
        self.on_event = on_event or (lambda e: None)
        self.abort_event = abort_event or threading.Event()

    def run(self, definition: TestDefinition, subject: dict[str, Any], run_id: str,
            extra_checks: Callable[[], str | None] | None = None,
            trail: Callable[[], list[dict[str, Any]]] | None = None, *,
            task: PilotTask | str | None = DEFAULT_TASK,
            context: dict[str, Any] | None = None) -> RunResult:
        """Run one test; ``trail()`` (who started, confirmed, stopped it) is written into the
        recording's metadata when it closes. ``task``: what the pilot is told to do in a
        pilot test (ignored for a hands-off test); ``context``: where the run is filed (study,
        session …), recorded with it."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        task = PilotTask(task) if definition.needs_task and task is not None else None
        result = RunResult(run_id, definition.name, RunState.FAILED, task=task,
                           context=dict(context or {}),
                           started_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                           axis=definition.moves_along,
                           axes=definition.axes if definition.moves_along else ())
        problem = definition.problem_at(self.rig.config.fs_hz)
        if problem is None and definition.needs_task and task is None:
            problem = f"{definition.name} is a pilot test: it needs a task"
        seat = moves_seat(definition)
        guard = self.exposure if seat else None
        if problem is None and guard is not None:
            try:
                guard.admit([definition])
            except ExposurePastLimit as exc:
                problem = f"refused: {exc}"
        if problem is not None:  # refused before anything moves
            result.reason = problem
            return result
        if not self.rig.lock.acquire(blocking=False):
            result.reason = "rig busy: another run holds it"
            return result
        # the seat IMU, where the rig has one, adds the horizontal axes (ISO 2631-1's a_v)
        three = "imu_acc" in self.rig.streams.active
        meter = ExposureMeter(self.rig.config.fs_hz, axes=3 if three else 1) if seat else None
        try:
            rec = RunRecorder(self.out_dir / f"{run_id}.mcap", self.rig.config.fs_hz)
            result.recording = rec.path
            if meter is not None:
                rec.block_taps.append(lambda k0, data: meter.add(k0, seat_motion(data, three))
                                      if "seat_accel" in data else None)
            checks = extra_checks
            if meter is not None and guard is not None:  # the measurement backs the bound
                before = guard.today()

                def checks() -> str | None:
                    return (extra_checks() if extra_checks is not None else None) or \
                        guard.overrun(before, meter.weighed())
            on_event, display = self.on_event, self.display
            if display is not None:
                display.begin_run(run_id, definition, task, rec, on_event=self.on_event)
                self.rig.clock.add_hook(display.record_pending)

                def on_event(e: dict, _emit=self.on_event) -> None:
                    display.on_event(e)
                    _emit(e)
            ctx = RunContext(self.rig, self.operator, definition, rec, result, subject,
                             self.out_dir, task=task, seed=self.seed, on_event=on_event,
                             abort_event=self.abort_event, extra_checks=checks,
                             trail=trail, display=display)
            try:
                return RunEngine().execute(plan_for(definition), ctx)
            finally:
                if display is not None:
                    self.rig.clock.remove_hook(display.record_pending)
                if meter is not None and ctx.excitation is not None:  # an actuator started
                    result.exposure = meter.exposure()
                    if guard is not None:
                        guard.file(run_id, result.exposure)
        finally:
            self.rig.lock.release()

