"""Multisine runs on the simulated rig: campaign accuracy, line control, precision stopping and
distortion from a nonlinear lever."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.frf_io import load_frf
from bench.session import open_session
from protocols.campaign import run_campaign
from protocols.definition import TEST_NAMES, load_definition
from protocols.runner import TestRunner
from sim_hw.model.exact import exact_frf
from sim_hw.model.params import RealismParams


def _multisine(test, **acq):
    return load_definition(test).with_acquisition(**acq).with_excitation(signal="multisine")


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """One multisine campaign, stopping on ±0.5 dB precision (ceiling 12 periods)."""
    out = tmp_path_factory.mktemp("multisine")
    with open_session(sim="fast", seed=5) as session:
        runner = TestRunner(session.rig, session.operator, out, seed=2)
        defs = {t: _multisine(t, averages=12, precision_db=0.5) for t in TEST_NAMES}
        result = run_campaign(runner, defs, {"code": "S01"}, run_prefix="ms")
        yield session, result


def test_multisine_campaign_is_inside_its_bounds_and_reconstructs_h_bdft(campaign):
    session, result = campaign
    assert result.complete, {t: r.reason for t, r in result.runs.items()}
    for test, run in result.runs.items():
        frf = run.frf
        assert frf.estimator == "periodic"
        truth = exact_frf(test, frf.freq_hz, session.physics)
        inside = np.mean(np.abs(frf.hv - truth) <= frf.ci95_radius())
        assert inside >= 0.9, (test, inside)
    for band in result.comparison.bands.values():
        assert band.max_abs_mag_db <= 0.3 and band.max_abs_phase_deg <= 2.0


def test_controlled_signal_has_a_low_crest_factor_and_the_lines_hold_1_db(campaign):
    _, result = campaign
    for test, run in result.runs.items():
        assert run.crest_factor is not None and run.crest_factor <= 1.6, (test, run.crest_factor)
        full = [c for c in run.control if c["level_db"] >= 0.0]
        first = next(i for i, c in enumerate(full) if c["converged"])
        # within 4 periods of full level (CD: its 1.1 Hz line next to the 1.07 Hz
        # anti-resonance rings for ≈ 10 periods after every correction), then held
        assert first < (12 if test == "cd" else 4), (test, first)
        assert all(c["max_error_db"] <= 1.0 for c in full[first:]), test


def test_precision_stops_early_and_the_frf_json_says_why(campaign):
    _, result = campaign
    for test, run in result.runs.items():
        assert 6 <= run.frf.n_averages < 12
        assert run.stop_reason.startswith("precision: every line within ±0.5 dB")
        gain = np.abs(run.frf.hv)
        lo, hi = run.frf.gain_ci95
        assert np.all(20 * np.log10(hi / gain) <= 0.5) and np.all(20 * np.log10(gain / lo) <= 0.5)
        doc = json.loads(run.frf_path.read_text())
        assert doc["estimator"] == "periodic" and doc["stop_reason"] == run.stop_reason
        assert doc["crest_factor"] == pytest.approx(run.crest_factor)
        assert doc["distortion_db"] == []  # every band line is excited
        back = load_frf(run.frf_path.read_text())
        assert np.allclose(back.hv, run.frf.hv)


def test_random_odd_lines_see_lever_friction_as_distortion(tmp_path):
    levels = {}
    for friction_nm in (0.0, 0.05):
        with open_session(sim="fast", seed=3,
                          realism=RealismParams(coulomb_friction_nm=friction_nm)) as session:
            d = load_definition("fdft").with_acquisition(averages=4).with_excitation(
                signal="multisine", lines="random-odd")
            run = TestRunner(session.rig, session.operator, tmp_path, seed=1).run(
                d, {"code": "S01"}, f"nl-{friction_nm}")
            assert run.state == "done", run.reason
            levels[friction_nm] = run.frf.distortion_level_db
            assert run.frf.freq_hz.size == 27
    assert levels[0.05] >= levels[0.0] + 20, levels


def test_lines_without_multisine_are_refused():
    with pytest.raises(ValueError, match="excitation.lines applies to a multisine"):
        load_definition("cd").with_excitation(lines="random-odd")


def test_random_excitation_stops_on_precision_too(tmp_path):
    with open_session(sim="fast", seed=3) as session:
        d = load_definition("fdft").with_acquisition(averages=40, precision_db=1.5)
        run = TestRunner(session.rig, session.operator, tmp_path, seed=1).run(
            d, {"code": "S01"}, "random-precision")
    assert run.state == "done", run.reason
    assert run.frf.estimator == "welch" and 6 <= run.frf.n_averages < 40
    assert run.stop_reason.startswith("precision: every line within ±1.5 dB")
    gain = np.abs(run.frf.hv)
    lo, hi = run.frf.gain_ci95
    assert np.all(20 * np.log10(hi / gain) <= 1.5) and np.all(20 * np.log10(gain / lo) <= 1.5)
    assert json.loads(run.frf_path.read_text())["distortion_db"] is None
