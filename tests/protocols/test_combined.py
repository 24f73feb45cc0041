"""The combined fdbt test and the combined campaign on the simulated rig, against the model."""

from __future__ import annotations

import json

import numpy as np
import pytest

import icd
from analysis.frf_io import load_frf
from bench.report import write_report
from bench.session import open_session
from protocols.campaign import run_campaign
from protocols.definition import load_definition
from protocols.runner import TestRunner
from sim_hw.model.exact import exact_combined, exact_frfs


def test_the_model_says_the_combined_set_up_measures_h_fdft_and_the_bare_lever_h_bdft():
    f = np.arange(5, 76) / 10.0
    combined, separate = exact_combined(f), exact_frfs(f)
    for name in ("h_fdft", "h_bdft"):
        assert np.max(np.abs(combined[name] / separate[name] - 1)) < 1e-9  # < 0.01 dB


@pytest.fixture(scope="module")
def combined(tmp_path_factory):
    """A separate multisine BDFT for comparison, then a combined campaign (CD, B2FOL, fdbt)."""
    out = tmp_path_factory.mktemp("combined")
    with open_session(sim="fast", seed=7) as session:
        runner = TestRunner(session.rig, session.operator, out, seed=4)
        bdft = runner.run(load_definition("bdft").with_acquisition(averages=6).with_excitation(
            signal="multisine"), {"code": "S01"}, "cmb-bdft-separate")
        defs = {t: load_definition(t).with_acquisition(averages=4).with_excitation(
            signal="multisine") for t in ("cd", "b2fol", "fdbt")}
        result = run_campaign(runner, defs, {"code": "S01"}, run_prefix="cmb",
                              protocol="combined")
        yield session, result, bdft, out


def _inside(combined, name):
    session, result, _, _ = combined
    frf = result.runs["fdbt"].frfs[name]
    truth = exact_frfs(frf.freq_hz, session.physics)[name]
    return np.mean(np.abs(frf.hv - truth) <= frf.ci95_radius())


@pytest.mark.parametrize("name", ["h_fdft", "h_bdft"])
def test_fdbt_frfs_are_inside_their_bounds(combined, name):
    assert _inside(combined, name) >= 0.9


def test_the_combined_run_leaves_the_shaker_module_disabled_not_faulted(combined):
    """Both actuators are switched off, the shaker first: a module left enabled while the
    platform parks runs out of drive and trips its underrun fault."""
    session, result, _, _ = combined
    assert result.runs["fdbt"].state == "done"
    module = session.sim.rig.shaker
    assert module.state == icd.ModuleState.DISABLED, module.interlocks
    assert session.rig.layer.shaker_module_state == icd.ModuleState.DISABLED


def test_fdbt_gives_both_frfs_to_0_05_db(combined):
    session, result, _, out = combined
    assert result.complete, {t: r.reason for t, r in result.runs.items()}
    run = result.runs["fdbt"]
    assert set(run.frfs) == {"h_fdft", "h_bdft"}
    truth = exact_frfs(run.frf.freq_hz, session.physics)
    for name, frf in run.frfs.items():
        assert frf.estimator == "mimo-interleaved" and frf.n_averages == 4
        # 71 lines: the seat on 0.5, 0.7 … 7.5 Hz, the shaker on 0.4, 0.6 … 7.6 Hz
        assert frf.interpolated.sum() == {"h_fdft": 36, "h_bdft": 35}[name]
        ratio = frf.hv / truth[name]
        assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) <= 0.05, name
        assert np.max(np.abs(np.degrees(np.angle(ratio)))) <= 0.3, name
        assert not frf.ill_conditioned.any()
        doc = json.loads((out / f"cmb-fdbt.{name}.frf.json").read_text())
        assert doc["name"] == name and doc["run"]["test"] == "fdbt"
        assert np.allclose(load_frf(json.dumps(doc)).hv, frf.hv)
    # both controls held their channel's part within ±1 dB while acquiring
    assert set(run.crest_factors) == {"stinger_force", "seat_accel"}
    acquiring = [c for c in run.control if c["converged"]]
    assert {c["part"] for c in acquiring} == {0, 1}


def test_the_report_says_which_lines_are_between_an_actuators_lines(combined):
    session, result, _, out = combined
    text = write_report(result, {"code": "S01"}, out / "report.html").read_text()
    assert ("H_FDFT on 36 of 71 lines and H_BDFT on 35 of 71 lines come from a cubic spline "
            "of 1/H") in text


def test_combined_reconstruction_and_agreement_with_a_separate_bdft(combined):
    _, result, bdft, out = combined
    for band in result.comparison.bands.values():
        assert band.max_abs_mag_db <= 0.3 and band.max_abs_phase_deg <= 2.0
    doc = json.loads((out / "decomposition.json").read_text())
    assert doc["protocol"] == "combined" and doc["runs"]["bdft"] == "cmb-fdbt"
    assert bdft.state == "done", bdft.reason
    both = result.frfs["bdft"]
    apart = np.abs(both.hv - bdft.frf.hv)
    assert np.mean(apart <= both.ci95_radius() + bdft.frf.ci95_radius()) >= 0.9


def test_the_alternating_design_gives_both_frfs_too(tmp_path):
    """Both actuators on every line, the seat negated in every second block of three periods
    (the first after each switch discarded): three pairs, inside the bounds and to 0.05 dB."""
    d = load_definition("fdbt").with_acquisition(averages=3)
    doc = d.model_dump()
    doc["second"]["design"] = "alternating"
    d = type(d).model_validate(doc)
    with open_session(sim="fast", seed=7) as session:
        run = TestRunner(session.rig, session.operator, tmp_path, seed=4).run(
            d, {"code": "S01"}, "alternating")
        truth = exact_frfs(run.frf.freq_hz, session.physics)
    assert run.state == "done", run.reason
    for name, frf in run.frfs.items():
        assert frf.estimator == "mimo-periodic" and frf.n_averages == 3
        ratio = frf.hv / truth[name]
        assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) <= 0.05, name
        assert np.mean(np.abs(frf.hv - truth[name]) <= frf.ci95_radius()) >= 0.9, name


@pytest.mark.parametrize("change, problem", [
    ({"excitation": {"band_hz": (0.5, 1.0)}}, "at least 8 lines, got 6"),
    ({"acquisition": {"record_s": 2.0}}, "no line below the set's first, 1"),
])
def test_an_interleaved_design_needs_lines_enough_and_a_line_below_the_first(change, problem):
    d = load_definition("fdbt")
    with pytest.raises(ValueError, match=problem):
        if "excitation" in change:
            d.with_excitation(**change["excitation"])
        else:
            d.with_acquisition(**change["acquisition"])


def test_a_combined_test_refuses_random_excitation():
    with pytest.raises(ValueError, match="multisines only"):
        load_definition("fdbt").with_excitation(signal="random")
