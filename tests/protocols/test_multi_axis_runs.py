"""BDFT in several axes at once (science.md §9): with a multisine each axis on its own
interleaved lines, at random each with its own drive and the multi-input estimator; one FRF
per axis against the model's exact FRF for that axis, the files that say so, and the refusals
(a campaign, a shaker test, inputs that move together, a workspace the axes leave together)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from mcap.reader import make_reader

from analysis.multisine import interleave, multisine_lines
from icd.defaults import FS_HZ
from bench.session import open_session
from protocols.exposure import predicted_exposure
from protocols.definition import load_definition
from protocols.options import CampaignOptions
from protocols.reach import OutsideWorkspace
from protocols.runner import TestRunner
from sim_hw.model.exact import exact_axis_frf

AXES = ("heave", "surge", "pitch")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("multi")
    s = open_session(sim="fast", seed=4)
    try:
        d = CampaignOptions(axes=",".join(AXES), averages=6).definitions(["bdft"])["bdft"]
        result = TestRunner(s.rig, s.operator, out, seed=2).run(d, {"code": "S01"}, "t-multi",
                                                              task="relax")
        yield result, s.physics
    finally:
        s.close()


def test_each_axis_frf_is_that_axis_exact_frf(run):
    result, physics = run
    assert result.state == "done", result.reason
    assert list(result.frfs) == [f"h_bdft_{a}" for a in AXES]
    for axis in AXES:
        frf = result.frfs[f"h_bdft_{axis}"]
        ratio = frf.hv / exact_axis_frf("bdft", axis, frf.freq_hz, physics)
        db, deg = np.abs(20 * np.log10(np.abs(ratio))), np.abs(np.degrees(np.angle(ratio)))
        print(f"\n{axis}: median {np.median(db):.3f} dB, {np.median(deg):.3f}°")
        # pitch's 0.06 dB / 0.6° (0.01 dB / 0.07° alone) halves with the level: second-order
        # kinematics of the combined motion falling on the interleaved lines
        assert np.median(db) < 0.1 and np.median(deg) < 1.0, axis


def test_each_axis_plays_every_third_line_and_its_frf_says_which(run):
    result, _ = run
    n = int(10 * FS_HZ)  # a 10 s period
    lines, _ = multisine_lines(n, FS_HZ, (0.5, 7.5), "all")
    own = interleave(lines, 3)
    for i, axis in enumerate(AXES):
        doc = json.loads(result.frf_paths[f"h_bdft_{axis}"].read_text())
        assert doc["input_axis"] == axis
        assert doc["run"]["axes"] == list(AXES) and doc["run"]["axis"] == "heave"
        shown = np.round(np.asarray(doc["freq_hz"]) * 10).astype(int)
        interpolated = np.round(np.asarray(doc["interpolated_hz"]) * 10).astype(int)
        np.testing.assert_array_equal(np.setdiff1d(shown, interpolated),
                                      np.intersect1d(own[i], shown))
    assert own[0][0] == lines[0] and own[0][-1] > lines[-1]  # heave has the low end
    with open(result.recording, "rb") as f:
        kinds = {json.loads(m.data)["kind"] for _, _, m in
                 make_reader(f).iter_messages(topics=["/drive"])}
    assert kinds == {"heave_accel", "surge_accel", "pitch_accel"}


def test_the_exposure_filed_is_under_the_bound_of_all_axes(run):
    result, _ = run
    d = CampaignOptions(axes=",".join(AXES), averages=6).definitions(["bdft"])["bdft"]
    heave = CampaignOptions(signal="multisine", averages=6).definitions(["bdft"])["bdft"]
    bound = predicted_exposure(d)
    assert bound.wk_rms_m_s2 > predicted_exposure(heave).wk_rms_m_s2
    assert 0.5 * bound.wk_rms_m_s2 < result.exposure.wk_rms_m_s2 < bound.wk_rms_m_s2


@pytest.mark.parametrize("options, test, says", [
    ({"axes": "heave,surge"}, "fdft", "axes applies to the tests that move the seat alone"),
    ({"axes": "heave,surge", "axis": "surge"}, "bdft", "axis and axes: give one"),
    ({"axes": "heave,heave"}, "bdft", "each axis once"),
    ({"axes": "heave,surge,pitch", "record_s": 2.0}, "bdft", "3 axes 4.25 s"),
])
def test_what_several_axes_cannot_do_is_refused(options, test, says):
    with pytest.raises(ValueError, match=says):
        CampaignOptions(**options).definitions([test])
    with pytest.raises(ValueError, match="a campaign decomposes the heave H_BDFT"):
        CampaignOptions(axes="heave,surge").definitions(["cd", "bdft"], protocol="separate")


def test_axes_that_leave_the_workspace_together_are_refused_before_motion():
    # random-odd lines at 20 s give surge a 0.36 Hz line at three times a line's power
    with pytest.raises(OutsideWorkspace, match=r"surge position 0\.5\d+ m outside ±0\.24 m"):
        CampaignOptions(axes="heave,surge,pitch", lines="random-odd", record_s=20.0) \
            .definitions(["bdft"])


def _random_run(tmp_path, axes: str, **acquisition):
    s = open_session(sim="fast", seed=4)
    try:
        d = CampaignOptions(axes=axes, signal="random", averages=20).definitions(["bdft"])["bdft"]
        d = d.with_acquisition(**acquisition)
        result = TestRunner(s.rig, s.operator, tmp_path, seed=2).run(d, {"code": "S01"},
                                                                   "t-random", task="relax")
        return result, s.physics
    finally:
        s.close()


def test_random_drives_in_two_axes_are_separated_by_the_multi_input_estimator(tmp_path):
    """Heave and surge, each its own random drive on the whole band: H = G_yx·G_xx⁻¹ gives
    each axis's FRF (their inputs are independent: the partial FRF is the axis's own)."""
    result, physics = _random_run(tmp_path, "heave,surge")
    assert result.state == "done", result.reason
    for axis in ("heave", "surge"):
        frf = result.frfs[f"h_bdft_{axis}"]
        assert frf.estimator == "mimo-welch" and frf.n_averages == 20
        truth = exact_axis_frf("bdft", axis, frf.freq_hz, physics)
        ratio = frf.hv / truth
        db, deg = np.abs(20 * np.log10(np.abs(ratio))), np.abs(np.degrees(np.angle(ratio)))
        inside = np.mean(np.abs(frf.hv - truth) <= frf.ci95_radius())
        print(f"\n{axis}: median {np.median(db):.3f} dB, {np.median(deg):.2f}°, "
              f"{inside:.0%} inside the 95 % circle")
        assert np.median(db) < 0.2 and np.median(deg) < 1.5 and inside > 0.85, axis
        assert np.median(frf.coherence) > 0.9  # partial coherence: the other axis removed
        doc = json.loads(result.frf_paths[f"h_bdft_{axis}"].read_text())
        assert doc["estimator"] == "mimo-welch" and len(doc["multiple_coherence"]) == \
            frf.freq_hz.size


def test_random_axes_whose_inputs_move_together_stop_naming_the_pair(tmp_path):
    """Pitch tilts gravity into the fore-aft specific force surge is measured by: the two
    inputs are partly coherent; past the definition's bound the run stops, naming them."""
    result, _ = _random_run(tmp_path, "surge,pitch", max_input_coherence=0.2)
    assert result.state == "aborted"
    assert "inputs imu_fx and imu_ay move together (median coherence 0." in result.reason, \
        result.reason
    assert result.frfs == {}


@pytest.mark.parametrize("axes, record_s, lines", [
    ("heave,surge,pitch,roll,yaw,sway", None, "all"), ("heave,surge", 2.0, "all"),
    ("heave,surge,pitch", None, "random-odd"), ("heave,surge,pitch,roll", 3.0, "all")])
def test_too_many_axes_for_the_lines_are_refused_by_the_options_as_by_the_definition(
        axes, record_s, lines):
    """The options' rule (in the API's schema) and the definition's own check agree: axes
    that cannot share the lines at that record length are refused, saying the record length
    each number of axes needs; at that length the definition takes them, a step shorter not."""
    options = {"axes": axes, "lines": lines, **({"record_s": record_s} if record_s else {})}
    with pytest.raises(ValueError, match="too many axes for the multisine's lines") as refused:
        CampaignOptions(**options).definitions(["bdft"])
    n = len(axes.split(","))
    found = re.search(rf"{n} axes ([\d.]+) s \(([\d.]+) s on random-odd lines\)",
                      str(refused.value))
    least = float(found.group(1 if lines == "all" else 2))

    def moved(record_s: float):
        return load_definition("bdft").with_acquisition(record_s=record_s).with_excitation(
            signal="multisine", lines=lines).with_axes(axes.split(","))

    assert moved(least).axes == tuple(axes.split(","))
    with pytest.raises(ValueError, match=f"{n} axes on interleaved lines"):
        moved(least - 0.25)
