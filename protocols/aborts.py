"""Why a run must stop now: the abort checks the engine runs between and inside steps.

Each check returns the reason (a sentence recorded as the run's reason) or ``None``; the
engine raises :class:`Abort` with it. The same limits are checked in the rig's hardware; these
are the service's own copy of them (a person sits on the rig).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from typing import Protocol

import numpy as np

from drivers.can_layer import NODE_FAILED, NodeStatus
from drivers.config import SafetyLimits
from drivers.rig import RigConnection
from drivers.streams import Block, Gap
from protocols.definition import Preconditions, TestDefinition

__all__ = ["Abort", "FaultSource", "data_problem", "limit_problem", "operator_problem",
           "precondition_problem", "rig_problem"]


class Abort(Exception):
    """Stops a run; the message is the reason recorded."""


class FaultSource(Protocol):
    def fault(self) -> str | None: ...


def operator_problem(abort_event: threading.Event) -> str | None:
    return "operator abort" if abort_event.is_set() else None


def rig_problem(rig: RigConnection, abort_event: threading.Event,
                actuators: Iterable[FaultSource],
                extra_checks: Callable[[], str | None] | None) -> str | None:
    """Operator abort, e-stop, a lost or faulty node, an actuator's fault, the caller's own
    checks — in that order."""
    reason = operator_problem(abort_event)
    if reason:
        return reason
    s = rig.layer.safety
    if s is not None and s.estop:
        return "e-stop pressed"
    for name, h in rig.layer.nodes().items():
        if h.state in (NodeStatus.LOST, NodeStatus.MISSING):
            return f"node lost: {name}"
        if h.state in NODE_FAILED:
            return f"node fault: {name} ({h.error})"
    for actuator in actuators:
        reason = actuator.fault()
        if reason:
            return reason
    return extra_checks() if extra_checks is not None else None


def precondition_problem(rig: RigConnection, p: Preconditions) -> str | None:
    """The first of the definition's preconditions the latest SAFETY frame contradicts."""
    s = rig.layer.safety
    if s is None:
        return "no SAFETY frame received"
    wanted = {"estop released": (p.estop_released, not s.estop),
              "lever_locked": (p.lever_locked, s.lever_locked),
              "shaker_attached": (p.shaker_attached, s.shaker_attached),
              "grip_contact": (p.grip_contact, s.grip_contact)}
    for name, (want, have) in wanted.items():
        if want is not None and bool(want) != bool(have):
            return f"precondition failed: {name} should be {bool(want)}, SAFETY says {have}"
    return None


def data_problem(item: Block | Gap) -> str | None:
    if isinstance(item, Gap):
        return (f"data lost: {item.n} samples from k={item.k0} on "
                f"{', '.join(item.missing)}")
    return None


def limit_problem(rig_limits: SafetyLimits, d: TestDefinition, block: Block) -> str | None:
    """A sample of ``block`` beyond the tighter of the rig's and the test's limits."""
    theta_max = np.radians(min(rig_limits.lever_angle_deg, d.limits.lever_angle_deg))
    checks = [("theta_cd", theta_max, "rad")]
    force = min(rig_limits.stinger_force_n, d.limits.stinger_force_n or rig_limits.stinger_force_n)
    checks.append(("stinger_force", force, "N"))
    if d.limits.seat_accel_m_s2:
        checks.append(("seat_accel", d.limits.seat_accel_m_s2, "m/s²"))
    for name, limit, unit in checks:
        v = block.data.get(name)
        if v is not None and v.size and np.max(np.abs(v)) > limit:
            i = int(np.argmax(np.abs(v)))
            return (f"limit exceeded: {name} = {v[i]:+.4g} {unit} at k={block.k0 + i} "
                    f"(limit ±{limit:.4g})")
    return None
