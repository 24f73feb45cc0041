"""The states of a run and which may follow which.

A run is ``idle`` until the engine takes it; ``preparing`` (and ``tared`` once the grip load
cell is tared) while the set-up is made and checked; ``ramping`` from the moment an actuator
is switched on, ``converging`` once the drive is at full level, ``acquiring`` once the control
has converged; ``ramping_down`` while the excitation fades out (after the acquisition, or
after an abort), ``ramp_down_error`` if the fade-out itself met a fault; and ends ``done``,
``aborted`` (the excitation had started) or ``failed`` (it had not). The values are the
spellings of the recordings (``/state``), the API and the catalog.
"""

from __future__ import annotations

from enum import StrEnum
from types import MappingProxyType

__all__ = ["EXCITING", "FINAL", "IllegalTransition", "RunState", "RunStateMachine",
           "TRANSITIONS"]


class RunState(StrEnum):
    IDLE = "idle"
    PREPARING = "preparing"
    TARED = "tared"
    RAMPING = "ramping"
    CONVERGING = "converging"
    ACQUIRING = "acquiring"
    RAMPING_DOWN = "ramping_down"
    RAMP_DOWN_ERROR = "ramp_down_error"
    DONE = "done"
    ABORTED = "aborted"
    FAILED = "failed"


_S = RunState
#: The states each state may be followed by; a final state by none.
TRANSITIONS = MappingProxyType({
    _S.IDLE: frozenset({_S.PREPARING, _S.FAILED}),
    _S.PREPARING: frozenset({_S.TARED, _S.RAMPING, _S.FAILED}),
    _S.TARED: frozenset({_S.RAMPING, _S.FAILED}),
    _S.RAMPING: frozenset({_S.CONVERGING, _S.ACQUIRING, _S.RAMPING_DOWN}),
    _S.CONVERGING: frozenset({_S.ACQUIRING, _S.RAMPING_DOWN}),
    _S.ACQUIRING: frozenset({_S.RAMPING_DOWN}),
    _S.RAMPING_DOWN: frozenset({_S.RAMP_DOWN_ERROR, _S.DONE, _S.ABORTED, _S.FAILED}),
    _S.RAMP_DOWN_ERROR: frozenset({_S.DONE, _S.ABORTED, _S.FAILED}),
    _S.DONE: frozenset(),
    _S.ABORTED: frozenset(),
    _S.FAILED: frozenset(),
})
#: The states with an actuator switched on and exciting.
EXCITING = frozenset({_S.RAMPING, _S.CONVERGING, _S.ACQUIRING})
#: The outcomes of a run.
FINAL = frozenset(s for s, nxt in TRANSITIONS.items() if not nxt)


class IllegalTransition(RuntimeError):
    """A state was entered from one :data:`TRANSITIONS` does not allow it to follow."""


class RunStateMachine:
    """The state of one run; :meth:`enter` refuses a transition the table does not allow."""

    def __init__(self) -> None:
        self.state = RunState.IDLE
        self.history: list[RunState] = [self.state]

    def enter(self, state: RunState) -> None:
        if state not in TRANSITIONS[self.state]:
            raise IllegalTransition(f"run state {self.state} cannot be followed by {state} "
                                    f"(allowed: {', '.join(sorted(TRANSITIONS[self.state]))})")
        self.state = state
        self.history.append(state)
