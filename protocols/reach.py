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

import itertools

import numpy as np

from numpy.typing import NDArray

from analysis.multisine import interleave, multisine_lines
from icd.platform6 import AXES, pose_problem
from protocols.definition import TestDefinition

__all__ = ["OutsideWorkspace", "peak_excursion", "workspace_problem"]


class OutsideWorkspace(ValueError):
    """A test whose seat motion may leave the platform's workspace: the rig's limit, not a
    combination of settings (the service answers 409)."""


def peak_excursion(d: TestDefinition) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The most position (m or rad) and rate (m/s or rad/s) test ``d`` may ask of each axis
    it moves (one value per axis of ``d.axes``). Several axes on a multisine: each plays its
    own lines (:func:`~analysis.multisine.interleave`), some below the band, each at the
    whole level, so the bound is over that axis's lines."""
    exc = d.excitation
    level = exc.level_rms * 10 ** (d.control.tolerance_db / 20)
    if len(d.axes) == 1 or exc.signal == "random":  # each axis on the whole band
        w = 2 * np.pi * np.linspace(exc.band_hz[0], exc.band_hz[1], 400)
        ws = [w] * len(d.axes)
    else:
        n = int(round(d.acquisition.record_s * 1000))  # the lines depend on record_s only
        lines, _ = multisine_lines(n, n / d.acquisition.record_s, exc.band_hz, exc.lines)
        ws = [2 * np.pi * own / d.acquisition.record_s for own in interleave(lines, len(d.axes))]
    return (np.array([exc.crest_factor * level * float(np.sqrt(np.mean(w**-4.0))) for w in ws]),
            np.array([exc.crest_factor * level * float(np.sqrt(np.mean(w**-2.0))) for w in ws]))


def workspace_problem(d: TestDefinition) -> str | None:
    """Why test ``d``'s seat motion may leave the platform's workspace (None if it cannot, or
    the test does not move the seat alone): the axis or leg and the value. Several axes are
    checked at their peaks together, in every combination of signs."""
    if d.moves_along is None:
        return None
    position, rate = peak_excursion(d)
    columns = [AXES.index(a) for a in d.axes]
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=len(columns))))
    pose, rates = np.zeros((signs.shape[0], 6)), np.zeros((signs.shape[0], 6))
    pose[:, columns], rates[:, columns] = signs * position, signs * rate
    # far apart in time: no acceleration between them
    what = pose_problem(100.0 * np.arange(signs.shape[0]), pose, rates, timed=False)
    if what is None:
        return None
    along = " + ".join(d.axes)
    return (f"{d.name} along {along} at {d.excitation.level_rms:g} rms may reach {what} "
            f"(its crest factor "
            f"{d.excitation.crest_factor:g} × the rms the level asks of the axis): lower the "
            "level")
