"""How far a test that moves the seat may take the platform, checked against its workspace
(rig-icd.md §6.1) before anything moves.

The drive loop keeps the controlled channel near its target: ``level_rms`` (raised by the
control's tolerance) spread flat over the band. Along the test's axis the position and rate
that asks for are then at most ``crest_factor`` times their rms, ``level·√mean(1/ω⁴)`` and
``level·√mean(1/ω²)`` over the band (the platform's washout only takes out what lies below
it). :func:`workspace_problem` checks that pose — either sign, at that rate — against the
per-axis envelope and every leg's stroke and speed (:func:`icd.platform6.pose_problem`, the
check the host's supervisor and the platform run on every setpoint).
"""

from __future__ import annotations

import re

import numpy as np

from icd.platform6 import AXES, pose_problem
from protocols.definition import TestDefinition

__all__ = ["peak_excursion", "workspace_problem"]


def peak_excursion(d: TestDefinition) -> tuple[float, float]:
    """The most position (m or rad) and rate (m/s or rad/s) test ``d`` may ask of its axis."""
    exc = d.excitation
    level = exc.level_rms * 10 ** (d.control.tolerance_db / 20)
    w = 2 * np.pi * np.linspace(exc.band_hz[0], exc.band_hz[1], 400)
    return (exc.crest_factor * level * float(np.sqrt(np.mean(w**-4.0))),
            exc.crest_factor * level * float(np.sqrt(np.mean(w**-2.0))))


def workspace_problem(d: TestDefinition) -> str | None:
    """Why test ``d``'s seat motion may leave the platform's workspace (None if it cannot, or
    the test does not move the seat alone): the axis or leg and the value."""
    axis = d.moves_along
    if axis is None:
        return None
    position, rate = peak_excursion(d)
    i = AXES.index(axis)
    pose, rates = np.zeros((2, 6)), np.zeros((2, 6))
    pose[:, i], rates[:, i] = (position, -position), (rate, -rate)
    problem = pose_problem([0.0, 100.0], pose, rates)  # far apart: no acceleration
    if problem is None:
        return None
    what = re.sub(r" at -?[\d.]+ s", "", problem)
    return (f"{d.name} along {axis} at {d.excitation.level_rms:g} rms may reach {what} "
            f"(its crest factor "
            f"{d.excitation.crest_factor:g} × the rms the level asks of the axis): lower the "
            "level")
