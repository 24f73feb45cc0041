"""B2FOL and BDFT along another platform axis (science.md §9): the run's FRF against the
model's exact FRF for that axis, the axis said in the FRF file, and the refusals: a shaker
test, a campaign, a rig without the seat IMU."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from bench.cli import app
from bench.session import open_session
from protocols.exposure import predicted_exposure
from protocols.options import CampaignOptions
from protocols.runner import TestRunner
from sim_hw.model.exact import exact_axis_frf


def _run(session, tmp_path, test: str, axis: str, **options):
    d = CampaignOptions(axis=axis, signal="multisine", averages=6, **options) \
        .definitions([test])[test]
    runner = TestRunner(session.rig, session.operator, tmp_path, seed=2)
    return runner.run(d, {"code": "S01"}, f"t-{test}-{axis}", task="relax")


@pytest.fixture(scope="module")
def session():
    s = open_session(sim="fast", seed=4)
    yield s
    s.close()


@pytest.mark.parametrize("test, axis", [("bdft", "surge"), ("bdft", "pitch"),
                                        ("b2fol", "pitch")])
def test_a_test_along_an_axis_measures_that_axis_exact_frf(session, tmp_path, test, axis):
    result = _run(session, tmp_path, test, axis)
    assert result.state == "done", result.reason
    frf = result.frf
    truth = exact_axis_frf(test, axis, frf.freq_hz, session.physics)  # the relax task
    ratio = frf.hv / truth
    err_db, err_deg = 20 * np.log10(np.abs(ratio)), np.degrees(np.angle(ratio))
    print(f"\n{test} {axis}: median {np.median(np.abs(err_db)):.3f} dB, "
          f"{np.median(np.abs(err_deg)):.3f}°")
    assert np.median(np.abs(err_db)) < 0.1 and np.median(np.abs(err_deg)) < 1.0
    doc = json.loads(result.frf_path.read_text())
    assert doc["input_axis"] == axis and doc["run"]["axis"] == axis
    assert doc["input"]["name"] == {"surge": "imu_fx", "pitch": "imu_ay"}[axis]
    assert doc["input"]["unit"] == {"surge": "m/s²", "pitch": "rad/s²"}[axis]
    # the exposure filed is ISO 2631-1's vector sum of the seat IMU's axes: along surge or
    # pitch the seat moves fore and aft, which the vertical accelerometer alone would miss
    bound = predicted_exposure(CampaignOptions(axis=axis, signal="multisine", averages=6)
                               .definitions([test])[test])
    assert 0.5 * bound.wk_rms_m_s2 < result.exposure.wk_rms_m_s2 < bound.wk_rms_m_s2


def test_an_axis_on_a_shaker_test_or_a_campaign_is_refused(tmp_path):
    runner = CliRunner()
    shaker = runner.invoke(app, ["run", "fdft", "--axis", "pitch", "--out", str(tmp_path)])
    assert shaker.exit_code == 2
    assert "axis applies to the tests that move the seat alone (b2fol, bdft)" in shaker.output
    with pytest.raises(ValueError, match="a campaign decomposes the heave H_BDFT"):
        CampaignOptions(axis="surge").definitions(["cd", "bdft"], protocol="separate")
    with pytest.raises(ValueError, match="axis"):
        CampaignOptions(axis="twist")
    assert list(tmp_path.iterdir()) == []  # refused before anything was recorded


def test_a_rig_without_the_seat_imu_refuses_an_axis_before_motion(tmp_path):
    s = open_session(sim="fast", seed=4, imu=False)
    try:
        result = _run(s, tmp_path, "bdft", "surge")
        assert result.state == "failed"
        assert "seat IMU" in result.reason and "node 8" in result.reason, result.reason
        assert result.k_excitation_on is None  # nothing moved
        assert s.sim.rig.platform.state.name == "PARKED"
    finally:
        s.close()


def test_a_level_the_workspace_cannot_hold_is_refused_before_anything_moves(tmp_path):
    """The peak rate the level asks of pitch (its crest factor × the rms of a flat angular
    acceleration spectrum over the band, integrated once: √mean(1/ω²)) against ±30 °/s."""
    import math

    w = 2 * np.pi * np.linspace(0.5, 7.5, 400)
    level = 5.0
    peak_deg_s = math.degrees(3.5 * level * 10 ** (1 / 20) * np.sqrt(np.mean(w**-2.0)))
    assert peak_deg_s > 30
    result = CliRunner().invoke(app, ["run", "bdft", "--axis", "pitch", "--level", "5",
                                      "--out", str(tmp_path)])
    assert result.exit_code == 2, result.output
    assert f"pitch velocity {peak_deg_s:.4f} °/s outside ±30 °/s" in result.output.replace(
        "\n", " "), result.output
    assert list(tmp_path.iterdir()) == []
    CampaignOptions(axis="pitch", level=1.0).definitions(["bdft"])  # inside: no refusal


def test_the_exposure_read_back_from_a_recording_is_the_one_filed(session, tmp_path):
    """A service restarted mid-run files an interrupted run's exposure from its recording:
    along surge that must be the seat IMU's three axes, as the runner's meter filed it."""
    from analysis.exposure import ExposureMeter
    from protocols.exposure import recorded_seat_motion

    result = _run(session, tmp_path, "bdft", "surge", record_s=5.0)
    k0, motion = recorded_seat_motion(result.recording)
    assert motion.shape[0] == 3  # fore-aft, lateral, vertical
    meter = ExposureMeter(session.rig.config.fs_hz, axes=3)
    meter.add(k0, motion)
    again = meter.exposure()
    assert again.wk_rms_m_s2 == pytest.approx(result.exposure.wk_rms_m_s2, rel=1e-9)
    assert again.vdv_m_s175 == pytest.approx(result.exposure.vdv_m_s175, rel=1e-9)
    vertical_only = ExposureMeter(session.rig.config.fs_hz)
    vertical_only.add(k0, motion[2])
    assert vertical_only.exposure().wk_rms_m_s2 < 0.5 * again.wk_rms_m_s2  # surge is fore-aft
