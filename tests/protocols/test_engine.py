"""The run engine: its state table, the plans it executes, and the clean-up it guarantees —
the excitation off within 0.3 s of rig time of the abort, for every kind of excitation
(shaker, platform, both at once) and every cause, and the recording closed."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest
from mcap.reader import make_reader

from bench.session import open_session
from drivers.streams import Block
from icd.mavlink import PlatformState
from protocols.definition import ALL_TESTS, load_definition
from protocols.plan import plan_for
from protocols.runner import TestRunner
from protocols.states import (
    EXCITING,
    FINAL,
    TRANSITIONS,
    IllegalTransition,
    RunState,
    RunStateMachine,
)
from sim_hw.rig import FaultRequest
from tests.conftest import short_frames

FS = 512


def _reachable(start: RunState) -> set[RunState]:
    seen, todo = {start}, [start]
    while todo:
        for nxt in TRANSITIONS[todo.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def test_the_state_table_leads_from_idle_to_an_outcome_and_refuses_the_rest():
    assert set(TRANSITIONS) == set(RunState)
    assert FINAL == {RunState.DONE, RunState.ABORTED, RunState.FAILED}
    assert _reachable(RunState.IDLE) == set(RunState)
    for state in RunState:  # every state can still end
        assert _reachable(state) & FINAL
    for state in EXCITING:  # an excitation only ends through the ramp-down
        assert not TRANSITIONS[state] & FINAL and RunState.RAMPING_DOWN in TRANSITIONS[state]
    m = RunStateMachine()
    for state in ("preparing", "ramping", "acquiring", "ramping_down", "done"):
        m.enter(RunState(state))
    assert m.history[-1] == "done" and m.history[0] == "idle"
    with pytest.raises(IllegalTransition, match="done cannot be followed by preparing"):
        m.enter(RunState.PREPARING)
    with pytest.raises(IllegalTransition, match="preparing cannot be followed by acquiring"):
        m2 = RunStateMachine()
        m2.enter(RunState.PREPARING)
        m2.enter(RunState.ACQUIRING)


@pytest.mark.parametrize("test", ALL_TESTS)
def test_each_plan_is_the_common_sequence_with_a_tare_where_the_grip_is_used(test):
    d = load_definition(test)
    names = [s.name for s in plan_for(d).steps]
    tare = ["tare"] if d.setup.hand_on_grip or "grip" in d.frf.output else []
    assert names == ["describe", "prepare", *tare, "set up", "preconditions", "excite",
                     "control and acquire", "estimate"]
    assert [s.name for s in plan_for(d).cleanup] == ["ramp down", "finish"]
    assert (test == "cd") == (not tare)


@pytest.fixture
def session():
    s = open_session(sim="fast", seed=5)
    yield s
    s.close()


def _read(path) -> dict[str, list[dict]]:
    by_topic: dict[str, list[dict]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _, ch, m in reader.iter_messages():
            by_topic.setdefault(ch.topic, []).append(json.loads(m.data))
        by_topic["outcome"] = [{m.name: m.metadata for m in reader.iter_metadata()}["outcome"]]
    return by_topic


def _channel(by_topic, name) -> tuple[np.ndarray, np.ndarray]:
    ks, vs = [], []
    for b in by_topic["/raw/block"]:
        if name in b["channels"]:
            ks.append(b["k0"] + np.arange(b["n"]))
            vs.append(np.asarray(b["channels"][name], dtype=float))
    return np.concatenate(ks), np.concatenate(vs)


def _after_the_run(session, seconds: float = 1.0) -> list[Block]:
    """Keep the rig going after the run (heartbeat fed) and collect what it measures: a
    queued drive that still plays would show here."""
    clock, blocks = session.rig.clock, []
    end = clock.k + clock.seconds(seconds)
    while clock.k < end:
        session.rig.health.feed()
        clock.advance(clock.step_n)
        blocks += [b for b in session.rig.streams.poll() if isinstance(b, Block)]
    return blocks


def _assert_shaker_off(by_topic, after: list[Block], k_abort: int) -> None:
    """The monitored drive voltage is exactly 0 V from ≤ 0.3 s after the abort until 1 s
    after the run."""
    k, v = _channel(by_topic, "drive_voltage")
    k = np.concatenate([k, *(b.k0 + np.arange(b.n) for b in after)])
    v = np.concatenate([v, *(b.data["drive_voltage"] for b in after)])
    assert k[-1] >= k_abort + FS
    on = np.flatnonzero((k >= k_abort - FS) & (np.abs(v) > 0))
    assert on.size and k[on[-1]] + 1 - k_abort <= 0.3 * FS


def _assert_platform_off(sim_rig, k_abort: int) -> None:
    """What the platform plays from the host's setpoints from 0.3 s after the abort until 1 s
    after the run is (almost) no acceleration — the washout's centring at most — or nothing
    (it parks)."""
    played = sim_rig.platform.played
    k = np.concatenate([k0 + np.arange(a.size) for k0, a in played])
    a = np.concatenate([a for _, a in played])
    assert np.any((k < k_abort) & (np.abs(a) > 0.2))  # it was exciting before
    late = k >= k_abort + 0.3 * FS
    assert np.all(np.abs(a[late]) < 0.02), np.abs(a[late]).max()
    assert sim_rig.platform.state != PlatformState.ENGAGED or k[-1] >= k_abort + FS


_CAUSES = {
    "operator": (lambda s, ev: ev.set(), "operator abort"),
    "estop": (lambda s, ev: s.sim.rig.set_estop(True), "e-stop pressed"),
    "node": (lambda s, ev: s.sim.rig.inject(FaultRequest(kind="node_silent", node="encoder")),
             "node lost: encoder"),
    "amplifier": (lambda s, ev: s.sim.rig.inject(FaultRequest(kind="amplifier")),
                  "shaker module fault"),
    "platform": (lambda s, ev: s.sim.rig.inject(FaultRequest(kind="platform")), "platform"),
    "mavlink_cut": (lambda s, ev: s.sim.rig.inject(FaultRequest(kind="mavlink_cut")),
                    "MAVLink link to the platform lost"),
}
_KINDS = {"cd": ("shaker",), "bdft": ("platform",), "fdbt": ("shaker", "platform")}
_MATRIX = [(test, cause) for test, kinds in _KINDS.items() for cause in _CAUSES
           if not (cause == "amplifier" and "shaker" not in kinds)
           and not (cause in ("platform", "mavlink_cut") and "platform" not in kinds)]


@pytest.mark.parametrize("test, cause", _MATRIX)
def test_every_abort_turns_every_excitation_off_and_closes_the_recording(session, tmp_path,
                                                                         test, cause):
    act, reason = _CAUSES[cause]
    abort_event = threading.Event()
    fired: list[int] = []

    def on_event(e):
        if not fired and e["type"] == "progress":  # the first acquiring step
            fired.append(1)
            act(session, abort_event)

    d = short_frames(load_definition(test).with_acquisition(averages=6))
    result = TestRunner(session.rig, session.operator, tmp_path, seed=1, on_event=on_event,
                        abort_event=abort_event).run(d, {"code": "S01"}, f"{test}-{cause}")
    assert fired and result.state == "aborted" and reason in result.reason, result.reason
    by_topic = _read(result.recording)
    states = [s["state"] for s in by_topic["/state"]]
    ramp = states.index("ramping_down")  # a lost platform cannot be ramped: ramp_down_error
    assert states[ramp - 1] == "acquiring" and states[-1] == "aborted"
    assert states[ramp + 1:-1] in ([], ["ramp_down_error"])
    assert all(b in TRANSITIONS[RunState(a)] for a, b in zip(["idle", *states], states))
    assert by_topic["outcome"][0]["state"] == "aborted"
    assert result.frf is None and "/frf" not in by_topic
    assert result.k_excitation_off - result.k_abort <= 0.3 * FS
    if cause == "node":  # the encoder back, so that every channel is measured again
        session.sim.rig.inject(FaultRequest(kind="node_silent", node="encoder", on=False))
    after = _after_the_run(session)
    if "shaker" in _KINDS[test]:
        _assert_shaker_off(by_topic, after, result.k_abort)
    if "platform" in _KINDS[test]:
        _assert_platform_off(session.sim.rig, result.k_abort)
