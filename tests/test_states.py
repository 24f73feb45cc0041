"""States that cross a module boundary: enums whose values are the wire and API spellings, and
state machines that refuse what their tables do not allow."""

from __future__ import annotations

import io
import threading
import time

import pytest

import icd
from bench.catalog import RUN_ROW_TRANSITIONS, Catalog, RunRowState
from drivers.can_layer import NODE_FAILED, NodeStatus
from icd.mavlink import PLATFORM_TRANSITIONS, PlatformState, mavlink
from protocols.operator import ConfirmedOperator
from protocols.states import FINAL, IllegalTransition, RunState
from sim_hw.platform import PlatformSim
from sim_hw.shaker_module import ShakerModule


def test_node_status_spells_the_icd_states_and_counts_an_unknown_code_as_a_fault():
    for code in icd.NodeState:
        assert NodeStatus.reported(code) == icd.state_name(icd.NodeState, code)
    assert NodeStatus.reported(7) is NodeStatus.FAULT
    assert NODE_FAILED == {"fault", "lost", "missing"}  # the strings of the API and the page


def test_the_catalog_keeps_run_outcomes_and_refuses_to_reopen_a_finished_run(tmp_path):
    assert {s for s in RunRowState if not RUN_ROW_TRANSITIONS[s]} == {*FINAL, "interrupted"}
    assert {str(s) for s in FINAL} <= {str(s) for s in RunRowState}  # outcomes are row states
    catalog = Catalog(f"sqlite:///{tmp_path / 'c.db'}")
    subject = catalog.add_subject(code="S01", sex="female", age_years=26, mass_kg=53,
                                  height_m=1.72)
    row = catalog.add_run("cd", subject.id, {})
    assert catalog.run(row.id).state == "queued"
    catalog.update_run(row.id, state=RunRowState.RUNNING)
    catalog.update_run(row.id, state=RunState.DONE)  # a run's outcome, as the runner gives it
    assert catalog.run(row.id).state == "done"
    with pytest.raises(IllegalTransition, match="done cannot be followed by running"):
        catalog.update_run(row.id, state="running")
    assert catalog.run(row.id).state == "done"


def test_the_simulated_shaker_module_follows_the_icd_state_machine():
    assert set(icd.MODULE_TRANSITIONS) == set(icd.ModuleState)
    m = ShakerModule(512.0)
    m.on_heartbeat(0)
    assert m.command(icd.ShakerCommand.ENABLE, 1, estop=False, attached=True)[1] == \
        icd.ModuleState.ENABLED
    m.trip(icd.Interlock.ESTOP)
    assert m.state == icd.ModuleState.FAULT
    with pytest.raises(RuntimeError, match="fault cannot be followed by enabled"):
        m._enter(icd.ModuleState.ENABLED)


def test_the_simulated_platform_follows_the_icd_state_machine():
    assert set(PLATFORM_TRANSITIONS) == set(PlatformState)
    assert icd.transition_problem(PLATFORM_TRANSITIONS, PlatformState.PARKED,
                                  PlatformState.ENGAGED) == "parked cannot be followed by engaged"
    p = PlatformSim(512.0, mavlink.MAVLink(io.BytesIO()))
    with pytest.raises(RuntimeError, match="parked cannot be followed by engaged"):
        p._enter(PlatformState.ENGAGED)
    p.fault(0, "test")  # a fault from any state
    assert p.state == PlatformState.FAULT


def test_a_step_waiting_for_confirmation_ends_on_confirm_or_abort():
    abort = threading.Event()
    op = ConfirmedOperator(abort, timeout_s=5.0)
    assert not op.confirm()  # nothing pending
    t = threading.Timer(0.2, op.confirm)
    t.start()
    assert op.perform("Attach the stinger", None) and op.pending is None
    threading.Timer(0.2, abort.set).start()
    t0 = time.monotonic()
    assert not op.perform("Hand on the grip", None)  # an abort declines the step
    assert time.monotonic() - t0 < 1.0
