"""Who performs the physical steps of a test: a person, a yes-to-everything flag, or the
simulated operator that changes the simulated rig's set-up (the SAFETY frame then follows)."""

from __future__ import annotations

from typing import Protocol

from protocols.definition import Setup

__all__ = ["AutoConfirmOperator", "Operator", "SimulatedOperator", "TerminalOperator"]


class Operator(Protocol):
    name: str

    def perform(self, step: str, setup: Setup) -> bool:
        """Carry out (or confirm) ``step`` toward ``setup``; False means the operator declined."""


class AutoConfirmOperator:
    """``--yes``: every step is taken as done; the SAFETY checks still apply."""

    name = "auto-confirm (--yes)"

    def perform(self, step: str, setup: Setup) -> bool:
        return True


class TerminalOperator:
    """Asks at the terminal."""

    name = "operator at the terminal"

    def __init__(self, ask=None) -> None:
        self._ask = ask or (lambda text: input(f"{text} — done? [y/N] ").strip().lower() == "y")

    def perform(self, step: str, setup: Setup) -> bool:
        return bool(self._ask(step))


class SimulatedOperator:
    """Performs every step on the simulated rig by setting its physical set-up."""

    name = "simulated operator"

    def __init__(self, sim_rig) -> None:
        self.sim_rig = sim_rig

    def perform(self, step: str, setup: Setup) -> bool:
        self.sim_rig.set_setup(hand_on_grip=setup.hand_on_grip,
                               lever_locked=setup.lever_locked,
                               shaker_attached=setup.shaker_attached)
        return True
