"""The plan of a test, built from its definition, and the steps that prepare and finish a run.

Every test runs the same plan::

    describe → prepare → [tare] → set up → preconditions → excite → control and acquire
             → estimate;  clean-up: ramp down → finish

``tare`` is in the plan of a test that measures or uses the grip (the load cell is tared with
the hand off the grip). A new kind of test is a new definition file; a new kind of step is a
function taking the :class:`~protocols.engine.RunContext`, placed in :func:`plan_for`.
"""

from __future__ import annotations

import json

import numpy as np

from analysis import strict_json
from analysis.frf_base import is_noise_floor
from drivers.can_layer import NodeStatus
from drivers.streams import Block
from protocols.aborts import Abort, precondition_problem
from protocols.definition import TestDefinition
from protocols.engine import Plan, RunContext, Step
from protocols.excite import control_and_acquire, estimate, ramp_down, start_excitation
from protocols.states import RunState
from protocols.version import SOFTWARE_VERSION

__all__ = ["plan_for"]

_TARE_S = 2.0
_HAND_OFF_WAIT_S = 1.0
_PRECONDITIONS_WAIT_S = 2.0


def plan_for(d: TestDefinition) -> Plan:
    """The steps of test ``d``, in order, and its clean-up."""
    tare = (Step("tare", tare_grip),) if d.tares_grip else ()
    return Plan(d.name, steps=(
        Step("describe", describe),
        Step("prepare", prepare),
        *tare,
        Step("set up", set_up),
        Step("preconditions", check_preconditions),
        Step("excite", start_excitation),
        Step("control and acquire", control_and_acquire),
        Step("estimate", estimate),
    ), cleanup=(Step("ramp down", ramp_down), Step("finish", finish)))


def describe(ctx: RunContext) -> None:
    """The run, subject, protocol, calibration and configuration, into the recording."""
    d, rec, result = ctx.definition, ctx.recorder, ctx.result
    rec.metadata("run", {"id": result.run_id, "test": d.name, "software": SOFTWARE_VERSION,
                         "started_at": result.started_at,
                         "task": "" if ctx.task is None else str(ctx.task),
                         **{k: str(v) for k, v in result.context.items()}})
    rec.metadata("subject", {k: str(v) for k, v in ctx.subject.items()})
    rec.metadata("protocol", {"title": d.test.title, "definition": d.model_dump_json()})
    rec.metadata("calibration", json.loads(ctx.rig.config.calibration.model_dump_json()))
    rec.metadata("lever", json.loads(ctx.rig.config.lever.model_dump_json()))
    rec.attach(f"{d.name}.toml", "application/toml", d.model_dump_json().encode())
    rec.attach("rig.json", "application/json", ctx.rig.config.model_dump_json().encode())


def prepare(ctx: RunContext) -> None:
    ctx.enter(RunState.PREPARING, ctx.definition.test.title)


def tare_grip(ctx: RunContext) -> None:
    """Hand off the grip, then tare its load cell on the mean of 2 s of data."""
    rig, clock = ctx.rig, ctx.rig.clock
    hands_off = ctx.definition.setup.model_copy(update={"hand_on_grip": False})
    ctx.perform("Hands off the grip for the load-cell tare", hands_off)
    clock.wait_until(lambda: rig.layer.safety is not None
                     and not rig.layer.safety.grip_contact, _HAND_OFF_WAIT_S)
    raws = []
    end = clock.k + clock.seconds(_TARE_S)
    while clock.k < end:
        rig.health.feed()
        clock.advance(clock.step_n)
        for item in rig.streams.poll():
            if isinstance(item, Block) and item.grip_raw is not None:
                raws.append(item.grip_raw)
                ctx.recorder.block(item.k0, item.data)
    if not raws:
        raise Abort("no grip load-cell data for the tare")
    rig.streams.set_grip_tare(np.hstack(raws).mean(axis=1))
    ctx.enter(RunState.TARED, f"grip load cell tared on {_TARE_S:g} s, hand off")


def set_up(ctx: RunContext) -> None:
    """The definition's physical steps, each carried out (or confirmed) by the operator."""
    for text in ctx.definition.step_texts(ctx.task):
        ctx.perform(text, ctx.definition.setup)


def check_preconditions(ctx: RunContext) -> None:
    """Wait up to 2 s for SAFETY to agree with the definition's preconditions."""
    pre = ctx.definition.preconditions
    d = ctx.definition
    off_heave = [a for a in d.axes if a != "heave"] if d.moves_along else []
    if off_heave and ctx.rig.layer.nodes()["seat_imu"].state is NodeStatus.ABSENT:
        raise Abort(f"{d.name} along {', '.join(off_heave)} is measured by the seat IMU "
                    "(node 8): this rig has none")
    if not ctx.rig.clock.wait_until(lambda: precondition_problem(ctx.rig, pre) is None,
                                    _PRECONDITIONS_WAIT_S):
        raise Abort(precondition_problem(ctx.rig, pre) or "precondition failed")
    _drain(ctx)


def finish(ctx: RunContext) -> None:
    """The FRF files, the outcome and audit trail, the final state; the recording closed."""
    rec, result = ctx.recorder, ctx.result
    _drain(ctx)
    if ctx.display is not None:  # the rig seconds the pilot's display was lost, if it was
        result.context["display_lost_s"] = ctx.display.end_run()
    doc = result.run_doc(ctx.subject, ctx.rig.config.lever.model_dump())
    several = len(result.frfs) > 1
    for name, frf in result.frfs.items():
        part = next((p for p in ctx.definition.parts if p.frf_name == name), None)
        frf_doc = frf.to_dict() | {
            "name": name, "input_axis": (part.excitation.axis if part is not None
                                         and part.excitation.kind == "platform" else None),
            "crest_factor": result.crest_factor,
            "crest_factors": result.crest_factors, "stop_reason": result.stop_reason,
            "run": doc}
        if len(result.axes) > 1:  # an axis that does not reach the lever is a noise floor
            frf_doc["noise_floor"] = is_noise_floor(frf)
        rec.write("/frf", ctx.rig.clock.k, frf_doc)
        path = ctx.out_dir / (f"{result.run_id}.{name}.frf.json" if several
                              else f"{result.run_id}.frf.json")
        path.write_text(strict_json.dumps(frf_doc))
        result.frf_paths[name] = path
    rec.metadata("outcome", {"state": result.state, "reason": result.reason,
                             **({"display_lost_s": str(result.context["display_lost_s"])}
                                if "display_lost_s" in result.context else {})})
    if ctx.trail is not None:
        rec.metadata("audit", {"trail": strict_json.dumps(ctx.trail())})
    ctx.enter(result.state, result.reason)
    rec.close()


def _drain(ctx: RunContext) -> None:
    for item in ctx.rig.streams.poll():
        if isinstance(item, Block):
            ctx.recorder.block(item.k0, item.data)
