"""ISO 2631-1 W_k weighting and the exposure figures, against the standard and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.exposure import (EIGHT_HOURS_S, daily_a8, daily_vdv, exposure, wk_gain_rms,
                               wk_weighting)
from protocols.definition import builtin_definitions
from protocols.exposure import planned_a8, predicted_exposure

#: ISO 2631-1:1997 Table 3, W_k weighting factors × 1000 at the one-third-octave centres
ISO_WK = {0.5: 418, 1.0: 482, 2.0: 531, 2.5: 631, 4.0: 967, 5.0: 1039, 6.3: 1054, 8.0: 1036,
          10.0: 988, 12.5: 902, 16.0: 768}


def test_wk_matches_the_standards_table():
    f = np.array(list(ISO_WK))
    assert np.abs(np.abs(wk_weighting(f)) * 1000 - np.array(list(ISO_WK.values()))).max() < 1.5
    assert wk_weighting([0.0])[0] == 0


@pytest.mark.parametrize("f_hz", [1.0, 5.0])
def test_exposure_of_a_sine_is_its_closed_form(f_hz):
    fs, t_s, amp = 512.0, 120.0, 0.7
    t = np.arange(int(fs * t_s)) / fs
    e = exposure(amp * np.sin(2 * np.pi * f_hz * t) + 0.03, fs)  # an offset weighs nothing
    a_w = amp * abs(wk_weighting([f_hz])[0])
    assert e.wk_rms_m_s2 == pytest.approx(a_w / math.sqrt(2), rel=1e-6)
    assert e.a8_m_s2 == pytest.approx(a_w / math.sqrt(2) * math.sqrt(t_s / EIGHT_HOURS_S),
                                      rel=1e-6)
    assert e.vdv_m_s175 == pytest.approx(a_w * (3 * t_s / 8) ** 0.25, rel=1e-6)
    assert e.duration_s == t_s


def test_daily_figures_add_in_squares_and_fourth_powers():
    assert daily_a8([0.3, 0.4]) == pytest.approx(0.5)
    assert daily_vdv([2.0, 2.0]) == pytest.approx(2.0 * 2 ** 0.25)
    with pytest.raises(ValueError, match="non-finite"):
        exposure(np.array([0.0, np.nan, 1.0]), 512.0)


def test_a_tests_exposure_is_predicted_from_its_definition():
    d = builtin_definitions()
    assert predicted_exposure(d["cd"]) is None and predicted_exposure(d["fdft"]) is None
    e = predicted_exposure(d["bdft"])
    level = d["bdft"].excitation.level_rms
    assert e.wk_rms_m_s2 == pytest.approx(level * wk_gain_rms((0.5, 7.5)))
    # every control frame it may spend converging, the ramp and every average
    assert e.duration_s == (12 + 2) * 10.0 + 60 * 10.0
    assert planned_a8([d["b2fol"], d["bdft"]], 0.1) == pytest.approx(
        math.sqrt(0.1**2 + 2 * e.a8_m_s2**2))


def test_a_campaign_past_the_exposure_limit_is_refused_before_it_starts(tmp_path):
    from typer.testing import CliRunner

    from bench.cli import app

    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["campaign", "--exposure-limit", "0.05", "--out", str(out)])
    flat = " ".join(result.output.split())
    assert result.exit_code == 2 and "past the limit 0.050 m/s²" in flat, result.output
    d = builtin_definitions()
    assert f"up to {planned_a8([d['b2fol'], d['bdft']]):.3f} m/s²" in flat
    assert not out.exists()
