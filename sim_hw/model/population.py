"""Virtual pilots: variability at three levels, seeded.

- **subject**: drawn from a population: anthropometry (sex, body mass, height, age) and a
  factor on each neuromuscular parameter (log-normal, :attr:`Spread.subject`);
- **session**: day-to-day, a further factor per parameter for each session of a subject,
  the same for every task of that session (:attr:`Spread.session`);
- **test**: what the simulated rig already draws at each hand-on (realism's ``variability``).

A subject's *true* pilot in a session and task is
``PilotParams.reference(anthropometry, task)`` times the subject's and the session's factors:
:func:`session_factors` is what the rig's physics takes (``RigPhysics.neuromuscular``),
and the study writes the resulting pilot with the runs so that fits can be scored. Every draw
comes from a generator seeded by (population seed, subject index[, session]): a subject and its
sessions do not change when the population grows.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field

from analysis.lever import LeverParams
from analysis.pilot_model import NEUROMUSCULAR, PilotParams, PilotTask, pilot_frfs
from analysis.subject import Anthropometry

__all__ = ["Spread", "VirtualPilot", "draw_population", "session_factors", "session_spread_db"]


class Spread(BaseModel):
    """σ of the natural log of each neuromuscular factor, per level."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    subject: dict[str, float] = Field(default_factory=lambda: {
        "k_a_n_per_m": 0.30, "b_a_ns_per_m": 0.25, "m_a_kg": 0.15, "spine_hz": 0.10,
        "spine_zeta": 0.15, "k_p_n_per_m": 0.35, "k_v_ns_per_m": 0.35})
    session: dict[str, float] = Field(default_factory=lambda: {
        "k_a_n_per_m": 0.12, "b_a_ns_per_m": 0.10, "m_a_kg": 0.05, "spine_hz": 0.03,
        "spine_zeta": 0.05, "k_p_n_per_m": 0.15, "k_v_ns_per_m": 0.15})


class VirtualPilot(BaseModel):
    """One subject of a virtual population."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    index: int = Field(ge=0)
    code: str
    anthropometry: Anthropometry
    factors: dict[str, float]  #: subject-level factors on the reference pilot's parameters


#: (mean, sd) of body mass kg and height m by sex; ages uniform in this range, years
_BODY = {"male": ((80.0, 10.0), (1.78, 0.07)), "female": ((64.0, 9.0), (1.65, 0.065))}
_AGE_YEARS = (22.0, 55.0)


def _log_normal(rng: np.random.Generator, sigma: dict[str, float]) -> dict[str, float]:
    z = rng.standard_normal(len(NEUROMUSCULAR))
    return {n: float(np.exp(sigma.get(n, 0.0) * zi)) for n, zi in zip(NEUROMUSCULAR, z)}


def draw_population(size: int, seed: int, spread: Spread = Spread()) -> tuple[VirtualPilot, ...]:
    """``size`` virtual pilots, coded ``V001`` …, each from its own seeded generator."""
    pilots = []
    for i in range(size):
        rng = np.random.default_rng([seed, i])
        sex = "male" if rng.random() < 0.5 else "female"
        (m_mu, m_sd), (h_mu, h_sd) = _BODY[sex]
        anthro = Anthropometry(
            sex=sex, age_years=round(float(rng.uniform(*_AGE_YEARS)), 1),
            mass_kg=round(float(np.clip(rng.normal(m_mu, m_sd), 45.0, 130.0)), 1),
            height_m=round(float(np.clip(rng.normal(h_mu, h_sd), 1.50, 2.00)), 3))
        pilots.append(VirtualPilot(index=i, code=f"V{i + 1:03d}", anthropometry=anthro,
                                   factors=_log_normal(rng, spread.subject)))
    return tuple(pilots)


def session_factors(pilot: VirtualPilot, session: int, seed: int,
                    spread: Spread = Spread()) -> dict[str, float]:
    """The subject's factors times this session's (sessions count from 1)."""
    rng = np.random.default_rng([seed, pilot.index, session, 1])
    day = _log_normal(rng, spread.session)
    return {n: pilot.factors[n] * day[n] for n in NEUROMUSCULAR}


def session_spread_db(pilots: tuple[VirtualPilot, ...], task: PilotTask, freq_hz: ArrayLike,
                      lever: LeverParams, seed: int,
                      bands_hz: tuple[tuple[str, float, float], ...], *,
                      frfs: tuple[str, ...] = ("h_bdft", "h_adm", "h_b2fol"),
                      n_sessions: int = 200, spread: Spread = Spread()
                      ) -> dict[tuple[str, str], float]:
    """The simulator's known within-subject standard deviation, dB, of each band's mean gain
    of each FRF: the pooled variance over ``n_sessions`` fresh sessions of each of ``pilots``
    (sessions numbered from 1000, apart from a study's), through the exact pilot model."""
    f = np.asarray(freq_hz, dtype=float)
    masks = {name: (f >= lo - 1e-9) & (f <= hi + 1e-9) for name, lo, hi in bands_hz}
    var: dict[tuple[str, str], list[float]] = {}
    for p in pilots:
        ref = PilotParams.reference(p.anthropometry, task)
        gains = {frf: [] for frf in frfs}
        for k in range(1000, 1000 + n_sessions):
            h = pilot_frfs(f, ref.scaled(session_factors(p, k, seed, spread)), lever)
            for frf in frfs:
                gains[frf].append(20 * np.log10(np.abs(h[frf])))
        for frf in frfs:
            g = np.array(gains[frf])
            for name, m in masks.items():
                var.setdefault((frf, name), []).append(float(np.var(g[:, m].mean(axis=1))))
    return {key: float(np.sqrt(np.mean(v))) for key, v in var.items()}
