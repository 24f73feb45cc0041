"""What a test will expose its subject to, before it runs: an upper bound from its definition,
to refuse a run or a campaign that would take the subject past a daily limit."""

from __future__ import annotations

import math
from collections.abc import Iterable

from analysis.exposure import EIGHT_HOURS_S, Exposure, daily_a8, wk_gain_rms
from protocols.definition import TestDefinition

__all__ = ["MULTISINE_CREST_FLOOR", "planned_a8", "predicted_exposure"]

#: The lowest crest factor a multisine reaches here: at equal peak its rms is at most the
#: random test's peak over this.
MULTISINE_CREST_FLOOR = 1.4


def predicted_exposure(d: TestDefinition) -> Exposure | None:
    """An upper bound of the seat vibration test ``d`` exposes its subject to (None when it
    does not move the seat): the platform's level at the most, W_k-weighted as a flat
    spectrum over its band, for every control frame it may spend converging and every
    average it may take (a combined test's switching periods included); the VDV as of a
    Gaussian signal (kurtosis 3)."""
    part = next((p for p in d.parts if p.excitation.kind == "platform"), None)
    if part is None:
        return None
    exc, ctl, acq = part.excitation, part.control, d.acquisition
    rms = exc.level_rms
    if exc.signal == "multisine" and exc.match == "peak":
        rms *= exc.crest_factor / MULTISINE_CREST_FLOOR
    acquire_s = acq.averages * acq.record_s * (1.0 - acq.overlap)
    if d.second is not None and d.second.design == "alternating":
        acquire_s *= d.second.block_periods / (d.second.block_periods - d.second.settle_periods)
    duration = (ctl.max_converge_frames + exc.ramp_frames) * ctl.frame_s + acquire_s
    a_w = rms * wk_gain_rms(exc.band_hz)
    return Exposure(duration, a_w, a_w * math.sqrt(duration / EIGHT_HOURS_S),
                    (3.0 * duration) ** 0.25 * a_w)


def planned_a8(definitions: Iterable[TestDefinition], so_far_m_s2: float = 0.0) -> float:
    """A(8) after running ``definitions`` on top of ``so_far_m_s2`` (today's, m/s²)."""
    parts = [e.a8_m_s2 for d in definitions if (e := predicted_exposure(d)) is not None]
    return daily_a8([so_far_m_s2, *parts])
