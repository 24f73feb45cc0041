"""Lever prediction on measured FRFs (realism off): a campaign on the default lever predicts
BDFT on each redesign, which the simulated rig then measures on the redesigned lever; the same
from the combined test's two FRFs and from a prototype's CD run; bad input refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats
from typer.testing import CliRunner

from analysis.decomposition import decompose
from analysis.frf_io import load_frf
from analysis.line_errors import line_errors
from analysis.prediction import LeverChange, monte_carlo, predict, predict_via_decomposition
from bench.cli import app
from bench.predict import (PredictionInputs, agreement, campaign_inputs, change_from_cd,
                           read_input, run_prediction)
from bench.session import open_session
from protocols.definition import load_definition
from protocols.runner import TestRunner
from tests.test_prediction import OLD, REDESIGNS, redesign

AVERAGES = 8


def coverage_floor(n_lines: int) -> float:
    """The share of lines inside their 95 % region that a correct error analysis falls below
    only 2.5 % of the time (binomial): asked for 95 % itself, a right estimate would fail
    about half the time on a band of 71 lines."""
    return float(stats.binom.ppf(0.025, n_lines, 0.95)) / n_lines


def _run(out, test, *, lever=None, seed=0, signal=None, averages=AVERAGES):
    with open_session(sim="fast", seed=seed, lever=lever) as session:
        runner = TestRunner(session.rig, session.operator, out, seed=seed)
        d = load_definition(test).with_acquisition(averages=averages)
        if signal:
            d = d.with_excitation(signal=signal)
        run = runner.run(d, {"code": "S01"}, f"{test}-{seed}")
    assert run.state == "done", run.reason
    return run.frf_paths


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    out = tmp_path_factory.mktemp("predict")
    old = {t: _run(out / "old", t, seed=s)[f"h_{t}"]
           for t, s in (("fdft", 1), ("bdft", 2), ("cd", 3), ("b2fol", 9))}
    fdbt = _run(out / "old", "fdbt", seed=4, signal="multisine", averages=6)
    new = {name: _run(out / name.replace(" ", "_"), "bdft", lever=redesign(**kw), seed=5)
           ["h_bdft"] for name, kw in REDESIGNS.items()}
    new_cd = _run(out / "all_four_cd", "cd", lever=redesign(**REDESIGNS["all four"]),
                  seed=6)["h_cd"]
    return {"out": out, "old": old, "fdbt": fdbt, "new": new, "new_cd": new_cd}


def _inputs(measured) -> PredictionInputs:
    return PredictionInputs(read_input("h_bdft", measured["old"]["bdft"]),
                            read_input("h_fdft", measured["old"]["fdft"]))


@pytest.mark.parametrize("name", REDESIGNS)
def test_each_redesign_predicted_then_measured_agrees_within_both_bands(measured, name):
    inputs = _inputs(measured)
    assert inputs.bdft.lever == OLD  # the run recorded the lever it was measured on
    change = LeverChange.between(inputs.bdft.lever, redesign(**REDESIGNS[name]))
    p = run_prediction(inputs, change, mc_draws=10_000)
    direct = read_input("h_bdft", measured["new"][name])
    assert direct.lever == redesign(**REDESIGNS[name])
    whole = agreement(p, direct.frf)["0.5-7.5 Hz"]
    assert whole["inside_share"] >= coverage_floor(whole["n_lines"]), whole
    # first order and Monte Carlo agree on the half-widths wherever κ < 10
    calm = p.kappa < 10
    for frf in ("h_bdft", "h_fdft"):
        ratio = p.mc[frf].radius95[calm] / getattr(p, frf).ci95_radius()[calm]
        assert np.all(np.abs(ratio - 1) < 0.10), (frf, ratio.min(), ratio.max())


def test_the_two_routes_on_measured_frfs_differ_by_the_reconstruction_error(measured):
    cd, b2 = load_frf(measured["old"]["cd"]), load_frf(measured["old"]["b2fol"])
    inputs = _inputs(measured)
    f0, g0 = inputs.fdft.frf, inputs.bdft.frf
    change = LeverChange.between(OLD, redesign(**REDESIGNS["all four"]))
    via = predict_via_decomposition(cd.hv, line_errors(f0), line_errors(b2), OLD, change,
                                    f0.freq_hz)
    g0_rec = decompose(cd, f0, b2, OLD.h_cdft).h_bdft  # the reconstructed H_BDFT
    rec = predict(g0_rec, line_errors(f0), change, f0.freq_hz)
    np.testing.assert_allclose(via.h_bdft.hv, rec.h_bdft.hv, rtol=1e-12)
    np.testing.assert_allclose(via.h_fdft.hv, rec.h_fdft.hv, rtol=1e-12)
    # with the direct H_BDFT, the prediction moves by the reconstruction error / (1 + F₀ΔZ)
    direct = predict(line_errors(g0), line_errors(f0), change, f0.freq_hz)
    den = 1 + f0.hv * change.delta_z(f0.freq_hz)
    np.testing.assert_allclose(direct.h_bdft.hv - via.h_bdft.hv, (g0.hv - g0_rec) / den,
                               rtol=1e-9, atol=1e-15)
    assert np.max(np.abs(g0.hv / g0_rec - 1)) > 1e-4  # a real difference, not a tautology


def test_from_the_combined_tests_two_frfs_with_their_cross_covariance(measured):
    inputs = PredictionInputs(read_input("h_bdft", measured["fdbt"]["h_bdft"]),
                              read_input("h_fdft", measured["fdbt"]["h_fdft"]))
    assert inputs.bdft.frf.estimator == "mimo-interleaved"
    change = LeverChange.between(OLD, redesign(**REDESIGNS["all four"]))
    p = run_prediction(inputs, change, mc_draws=4000)
    direct = load_frf(measured["new"]["all four"])
    whole = agreement(p, direct)["0.5-7.5 Hz"]
    assert whole["inside_share"] >= coverage_floor(whole["n_lines"]), whole
    # the cross-covariance matters here, and both error analyses take it: the first-order
    # radius with it differs from the one without, and the Monte Carlo follows the former
    g0, f0 = line_errors(inputs.bdft.frf), line_errors(inputs.fdft.frf)
    apart = predict(g0, f0, change, p.freq_hz).h_bdft.ci95_radius()
    together = p.h_bdft.ci95_radius()
    assert np.median(np.abs(together / apart - 1)) > 0.05
    mc_apart = monte_carlo(g0, f0, change, p.freq_hz, n=4000).get("h_bdft").radius95
    assert np.median(np.abs(p.mc["h_bdft"].radius95 / together - 1)) < \
        np.median(np.abs(mc_apart / together - 1))
    assert np.median(np.abs(p.mc["h_bdft"].radius95 / together - 1)) < 0.1


def test_from_a_prototypes_cd_run(measured):
    old_cd = read_input("h_cd", measured["old"]["cd"])
    new_cd = read_input("h_cd", measured["new_cd"])
    new = redesign(**REDESIGNS["all four"])
    change = change_from_cd(old_cd, new_cd, new.s_kgm - OLD.s_kgm, OLD.theta0_deg)
    exact = LeverChange.between(OLD, new)
    sd = np.sqrt(np.diag(change.cov))
    for got, want, s in zip((change.d_inertia_kgm2, change.d_damping_nms,
                             change.d_stiffness_nm),
                            (exact.d_inertia_kgm2, exact.d_damping_nms, exact.d_stiffness_nm),
                            sd):
        assert abs(got - want) < 4 * s + 1e-9, (got, want, s)
    p = run_prediction(_inputs(measured), change, mc_draws=0)
    whole = agreement(p, load_frf(measured["new"]["all four"]))["0.5-7.5 Hz"]
    assert whole["inside_share"] >= coverage_floor(whole["n_lines"]), whole


def test_the_command_writes_a_prediction_every_frf_reader_reads(measured, tmp_path):
    lever = tmp_path / "new.toml"
    new = redesign(**REDESIGNS["c x3"])
    lever.write_text("[lever]\n" + "".join(f"{k} = {v!r}\n" for k, v in new.model_dump().items()
                                           if v is not None))
    r = CliRunner().invoke(app, ["predict", "--bdft", str(measured["old"]["bdft"]), "--fdft",
                                 str(measured["old"]["fdft"]), "--lever", str(lever), "--out",
                                 str(tmp_path / "p"), "--compare",
                                 str(measured["new"]["c x3"]), "--mc-draws", "2000"])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "p" / "lever.prediction.json").read_text())
    for name in ("h_bdft", "h_fdft"):
        frf = load_frf(json.dumps(doc[name]))
        assert frf.estimator == "prediction" and frf.hv.size == len(doc["freq_hz"])
    assert doc["inputs"]["h_bdft"]["run"] and doc["change"]["d_damping_nms"] > 0
    whole = doc["comparison"]["0.5-7.5 Hz"]
    assert whole["inside_share"] >= coverage_floor(whole["n_lines"]), whole
    assert "data:image/png;base64," in (tmp_path / "p" / "lever.prediction.html").read_text()


def _refused(args, out):
    r = CliRunner().invoke(app, ["predict", *args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert not out.exists()  # nothing written
    return " ".join(r.output.split())


def test_bad_input_is_refused_naming_it_and_nothing_is_written(measured, tmp_path):
    old = measured["old"]
    out = tmp_path / "never"
    assert "not the theta_cd / seat_accel of h_bdft" in _refused(
        ["--bdft", str(old["cd"]), "--fdft", str(old["fdft"]),
         "--delta-damping-nms", "0.1"], out)
    posture = tmp_path / "posture.toml"
    posture.write_text("[lever]\ntheta0_deg = 30.0\n")
    assert "θ0" in _refused(["--bdft", str(old["bdft"]), "--fdft", str(old["fdft"]),
                             "--lever", str(posture)], out)
    assert "statically unstable" in _refused(
        ["--bdft", str(old["bdft"]), "--fdft", str(old["fdft"]),
         "--delta-stiffness-nm", "-5"], out)
    other_grid = _run(tmp_path / "grid", "fdft", seed=8, averages=2)["h_fdft"]
    doc = json.loads(other_grid.read_text())
    assert "different frequency grids" in _refused(
        ["--bdft", str(old["bdft"]), "--fdft", str(_regridded(doc, tmp_path)),
         "--delta-damping-nms", "0.1"], out)
    assert "--cd" in _refused(["--bdft", str(old["bdft"]), "--fdft", str(old["fdft"]),
                               "--cd", str(old["cd"])], out)


def _regridded(doc, tmp_path):
    """The same FRF file on every other line: another grid."""
    for key in ("freq_hz", "gxx", "gyy", "coherence"):
        doc[key] = doc[key][::2]
    for key in ("gxy", "hv", "h1", "h2"):
        doc[key] = {"re": doc[key]["re"][::2], "im": doc[key]["im"][::2]}
    for key in ("lo", "hi"):
        doc["gain_ci95"][key] = doc["gain_ci95"][key][::2]
    doc["phase_ci95_deg"] = doc["phase_ci95_deg"][::2]
    path = tmp_path / "regridded.frf.json"
    path.write_text(json.dumps(doc))
    return path


def test_monte_carlo_draws_are_reproducible(measured):
    inputs = _inputs(measured)
    change = LeverChange(d_inertia_kgm2=0.1, theta0_deg=OLD.theta0_deg)
    g0, f0 = line_errors(inputs.bdft.frf), line_errors(inputs.fdft.frf)
    a = monte_carlo(g0, f0, change, inputs.bdft.frf.freq_hz, n=500, seed=3)
    b = monte_carlo(g0, f0, change, inputs.bdft.frf.freq_hz, n=500, seed=3)
    np.testing.assert_array_equal(a["h_bdft"].radius95, b["h_bdft"].radius95)


def _file_as(src: Path, folder: Path, name: str, **run: object) -> Path:
    """``src``'s FRF file copied to ``folder/name`` with its run document changed."""
    doc = json.loads(Path(src).read_text())
    doc["run"] = {**doc["run"], **run}
    path = folder / name
    path.write_text(json.dumps(doc))
    return path


def test_a_campaign_folder_is_paired_by_its_runs_not_by_file_names(measured, tmp_path):
    """Two campaigns in one folder, named so that sorting the names would pair the newer
    BDFT with the older FDFT: the FRFs are paired by the campaign their runs say."""
    old = measured["old"]
    a = {"context": {"campaign": "A"}, "started_at": "2026-12-01T10:00:00+0000"}
    b = {"context": {"campaign": "B"}, "started_at": "2026-12-02T10:00:00+0000"}
    _file_as(old["bdft"], tmp_path, "z-bdft.frf.json", **a)
    newest_bdft = _file_as(old["bdft"], tmp_path, "a-bdft.frf.json", **b)
    _file_as(old["fdft"], tmp_path, "z-fdft.frf.json", **b)
    _file_as(old["fdft"], tmp_path, "a-fdft.frf.json", **a)
    got = campaign_inputs(tmp_path)
    assert got["h_bdft"].path == newest_bdft
    assert got["h_fdft"].path.name == "z-fdft.frf.json"
    assert {got[r].run["context"]["campaign"] for r in ("h_bdft", "h_fdft")} == {"B"}
    # one campaign whose runs held the pilot to other tasks is refused, naming both
    _file_as(old["fdft"], tmp_path, "z-fdft.frf.json", task="position", **b)
    with pytest.raises(ValueError, match=r"a-bdft.frf.json and z-fdft.frf.json are not of one "
                       r"campaign: task 'relax' against 'position'"):
        campaign_inputs(tmp_path)
