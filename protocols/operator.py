"""Who performs the physical steps of a test: a person at the terminal, a person confirming
through the API, a yes-to-everything flag, or the simulated operator that changes the
simulated rig's set-up (the SAFETY frame then follows)."""

from __future__ import annotations

import threading
import time
from typing import Protocol

from analysis.pilot_model import PilotTask
from protocols.definition import Setup

__all__ = ["AutoConfirmOperator", "ConfirmedOperator", "Operator", "SimulatedOperator",
           "TerminalOperator"]


class Operator(Protocol):
    name: str

    def perform(self, step: str, setup: Setup, task: PilotTask | None = None) -> bool:
        """Carry out (or confirm) ``step`` toward ``setup`` with the pilot instructed to hold
        ``task`` (None: hands off, or no instruction); False means the operator declined."""


class AutoConfirmOperator:
    """``--yes``: every step is taken as done; the SAFETY checks still apply."""

    name = "auto-confirm (--yes)"

    def perform(self, step: str, setup: Setup, task: PilotTask | None = None) -> bool:
        return True


class TerminalOperator:
    """Asks at the terminal."""

    name = "operator at the terminal"

    def __init__(self, ask=None) -> None:
        self._ask = ask or (lambda text: input(f"{text} — done? [y/N] ").strip().lower() == "y")

    def perform(self, step: str, setup: Setup, task: PilotTask | None = None) -> bool:
        return bool(self._ask(step))


_ABORT_POLL_S = 0.1


class ConfirmedOperator:
    """Waits for each step to be confirmed from elsewhere (``POST /runs/{id}/confirm``); an
    abort, or no confirmation within ``timeout_s``, declines it."""

    name = "operator via the API"

    def __init__(self, abort_event: threading.Event, timeout_s: float = 600.0) -> None:
        self.pending: str | None = None
        self.abort_event = abort_event
        self.timeout_s = timeout_s
        self._changed = threading.Condition()
        self._confirmed = False

    def perform(self, step: str, setup: Setup, task: PilotTask | None = None) -> bool:
        deadline = time.monotonic() + self.timeout_s
        with self._changed:
            self.pending, self._confirmed = step, False
            while not (self._confirmed or self.abort_event.is_set()) \
                    and time.monotonic() < deadline:
                self._changed.wait(_ABORT_POLL_S)  # an abort sets an event, not this condition
            ok = self._confirmed and not self.abort_event.is_set()
            self.pending = None
            return ok

    def confirm(self) -> bool:
        with self._changed:
            if self.pending is None:
                return False
            self._confirmed = True
            self._changed.notify_all()
            return True


class SimulatedOperator:
    """Performs every step on the simulated rig by setting its physical set-up; the simulated
    pilot hears the task's instruction."""

    name = "simulated operator"

    def __init__(self, sim_rig) -> None:
        self.sim_rig = sim_rig

    def perform(self, step: str, setup: Setup, task: PilotTask | None = None) -> bool:
        self.sim_rig.set_setup(hand_on_grip=setup.hand_on_grip,
                               lever_locked=setup.lever_locked,
                               shaker_attached=setup.shaker_attached,
                               task=None if task is None else str(task))
        return True
