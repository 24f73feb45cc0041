"""The excitation steps of a plan: switch the actuators on, control and acquire step by step,
estimate, ramp down.

Every actuator of the test (one, or two for the combined test) is an
:class:`~protocols.acquisition.ExcitedPart`: its :class:`~protocols.actuators.Actuator`, its
drive loop and the drive and control it has played and measured. The steps here never ask
which actuator a part is; what differs between the shaker and the platform is the actuator's
business.

Each clock step: feed the heartbeat, write the drive ahead, advance, run the abort checks,
file the data (gaps and limits end the run), close the control frames that are complete
(ramping → converging → acquiring, or an abort when the control leaves its band), and once
acquiring feed the estimator and decide whether to stop. An abort ramps the excitation down
from the step the rig has run: it is off within 0.3 s of rig time of the cause.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drivers.can_layer import RigLinkLost
from drivers.platform import PlatformError
from drivers.shaker import ShakerError
from drivers.streams import Block
from protocols.aborts import Abort, data_problem, limit_problem
from protocols.acquisition import (ExcitedPart, RunExcitation, acquisition_for, estimate_summary,
                                   stop_reason)
from protocols.actuators import Actuator, actuator_for
from protocols.control import ControlStatus
from protocols.drives import drive_for
from protocols.engine import RunContext
from protocols.states import EXCITING, RunState

__all__ = ["PLAY_DELAY_S", "RAMP_DOWN_S", "control_and_acquire", "estimate", "ramp_down",
           "start_excitation"]

RAMP_DOWN_S = 0.1
_HEARTBEATS_S = 0.3  # the module accepts enable only from a host it has heard for a while
PLAY_DELAY_S = 0.05  # the first drive sample plays this long after the actuators start


def _excitation_parts(ctx: RunContext) -> RunExcitation:
    d, rig = ctx.definition, ctx.rig
    rng = np.random.default_rng(ctx.seed)
    design = d.design
    actuators: dict[str, Actuator] = {}  # one per kind: the platform's axes share it
    parts: list[ExcitedPart] = []
    for i, (exc, ctl, _, _) in enumerate(d.parts):
        actuator = actuators.setdefault(exc.kind, actuator_for(exc, rig, d.axes))
        peak, rms = actuator.drive_limits(d, exc)
        if design == "alternating":
            experiments = dict(signs=(1.0, 1.0) if i == 0 else (1.0, -1.0),
                               block_periods=d.second.block_periods,
                               settle_periods=d.second.settle_periods)
        elif design == "interleaved" and d.second is None:  # the platform's axes: the
            # first (heave, as given first) has the set's end lines
            experiments = dict(share=i, shares=len(d.parts))
        elif design == "interleaved":  # no seat motion outside the band (below it: motion
            # sickness's range): the seat has the set's end lines, the shaker a line beyond each
            experiments = dict(share=0 if exc.kind == "platform" else 1)
        else:
            experiments = {}
        loop = drive_for(exc, ctl, d.acquisition.record_s, ctx.rig.config.fs_hz, rng,
                         drive_peak_limit=peak, drive_rms_limit=rms, **experiments)
        drive_index = d.axes.index(exc.axis) if exc.kind == "platform" else 0
        parts.append(ExcitedPart(actuator, loop, ctl.channel, drive_index))
    if design == "alternating":  # each loop knows what the other plays (MultisineDrive.partner)
        parts[0].loop.partner, parts[1].loop.partner = parts[1].loop, parts[0].loop
    frame_n = parts[0].loop.frame_n
    if any(p.loop.frame_n != frame_n for p in parts):
        raise Abort("the excitations' control frames differ")  # definitions prevent it
    meta = [{"freq_hz": np.round(p.loop.freq_hz, 6).tolist(), "tolerance_db": ctl.tolerance_db,
             "abort_db": ctl.abort_db, "channel": ctl.channel}
            for p, ctl in zip(parts, (part.control for part in d.parts))]
    return RunExcitation(parts, frame_n, meta)


def start_excitation(ctx: RunContext) -> None:
    """Build the drive loops, then switch the actuators on in their start order."""
    excitation = _excitation_parts(ctx)
    clock = ctx.rig.clock
    ctx.rig.health.feed()
    clock.advance(clock.seconds(_HEARTBEATS_S))
    ctx.excitation = excitation
    ctx.enter(RunState.RAMPING)
    for actuator in sorted(excitation.distinct_actuators, key=lambda a: a.start_rank):
        actuator.start()
        excitation.actuators.append(actuator)
    excitation.on = True
    excitation.k_start = excitation.drive_written = clock.k + clock.seconds(PLAY_DELAY_S)
    ctx.result.k_excitation_on = excitation.k_start


@dataclass
class _Progress:
    """Where the control-and-acquire loop stands."""

    ctl_k_next: int
    frames_done: int = 0
    estimated: int = 0  # periods or averages in the last estimate event


def control_and_acquire(ctx: RunContext) -> None:
    """Step by step until the acquisition stops. The drive is written ahead after each step's
    data are handled (not as a clock hook, which a pipelined clock runs before), so what is
    played at every sample is what a step-by-step clock would play."""
    excitation, clock = ctx.excitation, ctx.rig.clock
    progress = _Progress(ctl_k_next=excitation.k_start)
    actuators = excitation.distinct_actuators
    for actuator in actuators:
        clock.add_hook(actuator.before_grant)
    try:
        with clock.pipelined():  # the rig simulates the next step while this one is handled
            while not _one_step(ctx, excitation, progress):
                pass
    finally:
        for actuator in actuators:
            clock.remove_hook(actuator.before_grant)


def _one_step(ctx: RunContext, excitation: RunExcitation, progress: _Progress) -> bool:
    """One clock step; True once the acquisition may stop."""
    rig, clock = ctx.rig, ctx.rig.clock
    rig.health.feed()
    excitation.write_ahead(clock, ctx.recorder, clock.k + clock.step_n)
    clock.advance(clock.step_n)
    for actuator in excitation.distinct_actuators:
        actuator.record(ctx.recorder, clock.k)
    ctx.check_aborts()
    blocks = _file_data(ctx, excitation, progress)
    _close_control_frames(ctx, excitation, progress)
    # after the frames: the block that completes the converged frame holds the first acquired
    # samples, so acquisition starts exactly at its frame boundary
    return ctx.acquisition is not None and _acquire(ctx, excitation, blocks, progress)


def _file_data(ctx: RunContext, excitation: RunExcitation, progress: _Progress) -> list[Block]:
    """Record the step's blocks, check them, and hand each part its control samples."""
    blocks = []
    for item in ctx.rig.streams.poll(until_clock_k=ctx.rig.clock.k):
        reason = data_problem(item)
        if reason:
            raise Abort(reason)
        ctx.recorder.block(item.k0, item.data)
        reason = limit_problem(ctx.rig.config.limits, ctx.definition, item)
        if reason:
            raise Abort(reason)
        blocks.append(item)
        ks = item.k0 + np.arange(item.n)
        sel = ks >= progress.ctl_k_next
        if np.any(sel):
            for part in excitation.parts:
                part.control.append(item.data[part.control_channel][sel])
            progress.ctl_k_next = int(ks[-1]) + 1
    return blocks


def _close_control_frames(ctx: RunContext, excitation: RunExcitation,
                          progress: _Progress) -> None:
    """Every control frame complete for all parts: correct the drives, move the state on."""
    parts, frame_n = excitation.parts, excitation.frame_n
    while all(p.has_frame(progress.frames_done, frame_n) for p in parts):
        statuses = [p.frame(progress.frames_done, frame_n) for p in parts]
        progress.frames_done += 1
        for i, status in enumerate(statuses):
            _report_control(ctx, excitation, status, i)
        bad = next((st for st in statuses if st.abort), None)
        if bad is not None and ctx.state is RunState.ACQUIRING:
            raise Abort(f"control outside its abort band: max line error "
                        f"{bad.max_error_db:.1f} dB, rms {bad.rms_error_db:+.1f} dB")
        if ctx.state in (RunState.RAMPING, RunState.CONVERGING):
            _converge(ctx, excitation, statuses, progress)


def _converge(ctx: RunContext, excitation: RunExcitation, statuses: list[ControlStatus],
              progress: _Progress) -> None:
    d, parts = ctx.definition, excitation.parts
    if ctx.state is RunState.RAMPING and all(p.loop.at_full_level for p in parts):
        ctx.enter(RunState.CONVERGING)
    if all(st.converged for st in statuses):
        for part in parts:
            part.loop.hold()
        ctx.acquisition = acquisition_for(d, ctx.rig.config.fs_hz, parts, excitation.k_start,
                                          progress.frames_done, excitation.frame_n)
        ctx.enter(RunState.ACQUIRING, f"converged after {progress.frames_done} control frames")
    elif progress.frames_done >= max(p.control.max_converge_frames for p in d.parts) \
            + d.excitation.ramp_frames:
        worst = max(st.max_error_db for st in statuses)
        raise Abort(f"control did not converge in {progress.frames_done} frames "
                    f"(max line error {worst:.1f} dB)")


def _report_control(ctx: RunContext, excitation: RunExcitation, status: ControlStatus,
                    part: int) -> None:
    meta = excitation.control_meta
    doc = status.to_dict() | ({"part": part} if len(meta) > 1 else {})
    ctx.result.control.append({k: v for k, v in doc.items() if k != "error_db"})
    ctx.recorder.write("/control", ctx.rig.clock.k, doc)
    ctx.on_event({"type": "control", "state": ctx.state, **meta[part], **doc})


def _acquire(ctx: RunContext, excitation: RunExcitation, blocks: list[Block],
             progress: _Progress) -> bool:
    """Feed the estimator with the step's acquired samples; True once it may stop."""
    acquisition, acq = ctx.acquisition, ctx.definition.acquisition
    for item in blocks:
        use = item.k0 + np.arange(item.n) >= acquisition.k0
        acquisition.feed(item.data, use)
        for part in excitation.parts:
            part.crest.add(item.data[part.control_channel][use])
    ctx.on_event({"type": "progress", "state": ctx.state,
                  "averages": acquisition.n_averages, "of": acq.averages,
                  "coherence": acquisition.median_coherence(),
                  "rig_s_left": (acq.averages - acquisition.n_averages)
                  * acquisition.averages_s})
    if acquisition.n_received > progress.estimated and acquisition.n_averages > 0:
        progress.estimated = acquisition.n_received
        if acquisition.n_averages >= acq.min_averages:  # enough to judge the inputs apart
            why = acquisition.inputs_problem(acq.max_input_coherence)
            if why is not None:
                raise Abort(why)
        estimates = acquisition.result()
        ctx.on_event({"type": "estimate", **estimate_summary(estimates[0])})
        stop = stop_reason(estimates, acq)
        if stop is not None:
            ctx.result.stop_reason = stop
            return True
    return False


def estimate(ctx: RunContext) -> None:
    """The final estimates of every FRF of the test, and the crest factors played."""
    result, parts = ctx.result, ctx.excitation.parts
    estimates = ctx.acquisition.result()
    result.frfs = {p.frf_name: frf for p, frf in zip(ctx.definition.parts, estimates)}
    result.crest_factors = {p.control_channel: p.crest.value for p in parts}
    ctx.enter(RunState.RAMPING_DOWN, f"acquisition complete: {result.stop_reason}")


def ramp_down(ctx: RunContext) -> None:
    """Ramp every actuator to zero over the same 0.1 s, then switch them off in reverse start
    order (clean-up: runs whatever happened; nothing to do if no actuator was about to
    start)."""
    excitation = ctx.excitation
    if excitation is None:
        return
    if ctx.state in EXCITING:
        ctx.enter(RunState.RAMPING_DOWN, ctx.result.reason)
    clock = ctx.rig.clock
    excitation.on = False
    n_ramp = clock.seconds(RAMP_DOWN_S)
    errors: list[str] = []
    try:
        k = clock.k
        for actuator in excitation.actuators:
            actuator.begin_stop(k, n_ramp, excitation.drive_written)
        clock.advance(n_ramp)
        ctx.result.k_excitation_off = clock.k
    except (ShakerError, PlatformError, RigLinkLost) as exc:
        errors.append(str(exc))
    # last started, first off: a shaker left enabled while the platform parks (seconds of rig
    # time) would run out of drive and trip its underrun fault; each is tried whatever the other did
    for actuator in reversed(excitation.actuators):
        try:
            actuator.end_stop()
        except (ShakerError, PlatformError, RigLinkLost) as exc:
            errors.append(str(exc))
    if errors:
        ctx.enter(RunState.RAMP_DOWN_ERROR, "; ".join(errors))
    if ctx.result.k_excitation_off is None:
        ctx.result.k_excitation_off = clock.k
