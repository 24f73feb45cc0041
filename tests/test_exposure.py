"""ISO 2631-1 W_k weighting and the exposure figures, against the standard and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scipy import signal

from analysis.exposure import (EIGHT_HOURS_S, ExposureMeter, daily_a8, daily_vdv, exposure,
                               wk_sos, wk_weighting)
from protocols.definition import builtin_definitions
from protocols.exposure import (DailyExposure, ExposureLimits, ExposurePastLimit,
                                check_exposure, predicted_exposure)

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
    # weighted causally from rest: the filters' start is the only difference
    assert e.wk_rms_m_s2 == pytest.approx(a_w / math.sqrt(2), rel=2e-3)
    assert e.a8_m_s2 == pytest.approx(e.wk_rms_m_s2 * math.sqrt(t_s / EIGHT_HOURS_S),
                                      rel=1e-12)
    assert e.vdv_m_s175 == pytest.approx(a_w * (3 * t_s / 8) ** 0.25, rel=3e-3)
    assert e.duration_s == t_s


@pytest.mark.parametrize("f_hz", list(ISO_WK))
def test_the_production_filter_is_the_standards_weighting(f_hz):
    """sosfilt over W_k's sections: a sine's weighted amplitude in steady state is the
    standard's factor at its frequency (Table 3, and the analog filters) within 0.5 %."""
    fs = 512.0
    t = np.arange(int(fs * 40)) / fs
    aw = signal.sosfilt(wk_sos(fs), np.sin(2 * np.pi * f_hz * t))
    steady = aw[t >= 20.0]
    gain = np.sqrt(2 * np.mean(steady**2))
    assert gain == pytest.approx(abs(wk_weighting([f_hz])[0]), rel=5e-3)
    assert abs(gain * 1000 - ISO_WK[f_hz]) < 0.005 * ISO_WK[f_hz] + 1.5


def test_the_meter_block_by_block_is_the_records_exposure():
    """Blocks of any length, one repeated and one skipped: the meter is the record's
    exposure with the skipped samples still (no mean taken out: the record has none)."""
    fs, rng = 512.0, np.random.default_rng(4)
    a = rng.standard_normal(int(fs * 30))
    a -= a.mean()
    meter, k = ExposureMeter(fs), 0
    gap = slice(5000, 5300)
    while k < a.size:
        n = int(rng.integers(1, 700))
        if k <= gap.start < k + n:  # the samples of the gap never arrive
            meter.add(k, a[k:gap.start])
            k = gap.stop
            continue
        meter.add(k, a[k:k + n])
        meter.add(k, a[k:k + n // 2])  # a repeat is ignored
        k += n
    still = a.copy()
    still[gap] = 0.0
    still -= still.mean()
    got, want = meter.exposure(), exposure(still, fs)
    assert got.duration_s == want.duration_s
    assert got.a8_m_s2 == pytest.approx(want.a8_m_s2, rel=1e-4)
    assert got.vdv_m_s175 == pytest.approx(want.vdv_m_s175, rel=1e-4)


def test_daily_figures_add_in_squares_and_fourth_powers():
    assert daily_a8([0.3, 0.4]) == pytest.approx(0.5)
    assert daily_vdv([2.0, 2.0]) == pytest.approx(2.0 * 2 ** 0.25)
    with pytest.raises(ValueError, match="non-finite"):
        exposure(np.array([0.0, np.nan, 1.0]), 512.0)


def test_the_check_adds_today_and_enforces_both_limits():
    d = builtin_definitions()
    bdft = predicted_exposure(d["bdft"])
    assert predicted_exposure(d["cd"]) is None and predicted_exposure(d["fdft"]) is None
    today = DailyExposure(0.1, 2.0, 1)
    after = check_exposure([d["cd"], d["b2fol"], d["bdft"]], subject="P01", today=today,
                           limits=ExposureLimits())
    assert after.a8_m_s2 == pytest.approx(math.sqrt(0.1**2 + 2 * bdft.a8_m_s2**2))
    assert after.vdv_m_s175 == pytest.approx((2.0**4 + 2 * bdft.vdv_m_s175**4) ** 0.25)
    assert after.runs == 3
    with pytest.raises(ExposurePastLimit, match=r"subject P01: .*A\(8\) 0\.\d+ m/s² past the "
                       r"limit 0\.050 m/s²") as a8:
        check_exposure([d["bdft"]], subject="P01", today=today,
                       limits=ExposureLimits(a8_m_s2=0.05))
    assert "VDV" not in str(a8.value).split("(")[0]
    with pytest.raises(ExposurePastLimit, match=r"VDV 3\.\d\d m/s\^1\.75 past the limit "
                       r"3\.00 m/s\^1\.75"):
        check_exposure([d["bdft"]], subject="P01", today=today,
                       limits=ExposureLimits(vdv_m_s175=3.0))
    with pytest.raises(ValueError):
        ExposureLimits(a8_m_s2=1.2)  # past the 2002/44/EC limit value


def test_a_campaign_past_the_exposure_limit_is_refused_before_it_starts(tmp_path):
    from typer.testing import CliRunner

    from bench.cli import app

    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["campaign", "--exposure-limit", "0.05", "--out", str(out)])
    flat = " ".join(result.output.split())
    assert result.exit_code == 2 and "past the limit 0.050 m/s²" in flat, result.output
    d = builtin_definitions()
    plan = DailyExposure.of([predicted_exposure(d["b2fol"]), predicted_exposure(d["bdft"])])
    assert f"these tests: up to A(8) {plan.a8_m_s2:.3f} m/s²" in flat
    assert not out.exists()


def test_the_exposure_day_is_the_labs(tmp_path):
    """UTC+14 and UTC−12 are never on the same date: a run filed on one's day is not on the
    other's. An unknown zone is refused naming it."""
    from analysis.exposure import Exposure
    from bench.service.config import ServiceConfig
    from protocols.exposure import JsonLinesLedger, lab_timezone

    east = JsonLinesLedger(tmp_path / "e.jsonl", lab_timezone("Pacific/Kiritimati"))
    west = JsonLinesLedger(tmp_path / "e.jsonl", lab_timezone("Etc/GMT+12"))
    east.file("P01", "r1", Exposure(60.0, 0.4, 0.2, 3.0))
    assert east.today("P01") == DailyExposure(0.2, 3.0, 1)
    assert west.today("P01") == DailyExposure() and east.today("P02") == DailyExposure()
    with pytest.raises(ValueError, match="unknown time zone 'Mars/Olympus'"):
        ServiceConfig(timezone="Mars/Olympus")
    (tmp_path / "e.jsonl").write_text("not json\n")
    with pytest.raises(ValueError, match=r"e\.jsonl:1: not an exposure record"):
        east.today("P01")
