"""A small study on the simulated rig, end to end: bands against the exact FRFs of the same
pilots, fits against the sessions' truth, repeatability against the simulator's known
session spread, and the study file's errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from analysis.decomposition import DEFAULT_BANDS_HZ
from analysis.pilot_model import PilotParams, PilotTask
from analysis.population_stats import gain_phase_percentiles, min_n_for_min_max
from bench.cli import app
from bench.study.design import load_study, task_order
from bench.study.report import FRFS, load_sessions, write_study_report
from bench.study.runner import run_study
from sim_hw.model import RigPhysics, exact_frfs
from sim_hw.model.params import Subject
from sim_hw.model.population import draw_population, session_spread_db

STUDY = """
name = "suite-study"
[protocol]
signal = "multisine"
precision_db = 0.5
averages = 30
[population]
size = 3
seed = 7
[design]
tasks = ["position", "relax", "force"]
sessions = 2
"""
#: a listed subject (a real rig's study names its subjects)
LISTED = """
[[subjects]]
code = "{code}"
sex = "female"
age_years = 30
mass_kg = 60
height_m = 1.7
"""
WITHOUT_POPULATION = STUDY.replace("[population]\nsize = 3\nseed = 7\n", "")
NAMED = ("k_a_n_per_m", "b_a_ns_per_m", "m_a_kg", "spine_hz", "spine_zeta")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study")
    (folder / "study.toml").write_text(STUDY)
    s = load_study(folder / "study.toml")
    out = folder / "out"
    result = run_study(s, out)
    assert not result.failed, result.failed
    js, page = write_study_report(out, s.name)
    return s, out, json.loads(js.read_text()), page


def _exact(session, task):
    physics = RigPhysics(subject=Subject(**session.anthropometry.model_dump()),
                         lever=session.lever)
    return exact_frfs(session.freq_hz, physics, session.truth[task])


def test_bands_match_the_exact_frfs_of_the_same_pilots(study):
    _, out, doc, _ = study
    sessions = load_sessions(out)
    codes = doc["subjects"]
    medians = {}
    for task in PilotTask:
        per_subject = np.array([np.mean([_exact(s, task)["h_bdft"] for s in sessions
                                         if s.code == c], axis=0) for c in codes])
        gain, _ = gain_phase_percentiles(per_subject)
        band = doc["bands"][task]["h_bdft"]
        assert band["N"] == 3
        for i, q in enumerate((5, 25, 50, 75, 95)):
            if q in (25, 50, 75):
                err = np.abs(np.asarray(band["gain_db"][f"p{q}"]) - gain[i])
                assert err.max() < 0.3, (task, q, err.max())
        medians[task] = np.asarray(band["gain_db"]["p50"])
    # the three tasks are visibly different: peak frequency and height of the median
    f = np.asarray(doc["freq_hz"])
    peak = {t: f[np.argmax(m)] for t, m in medians.items()}
    assert peak["force"] < peak["relax"] < peak["position"], peak
    assert medians["force"].max() > medians["relax"].max() + 3 > medians["position"].max() + 3


def test_fits_cover_the_true_session_parameters(study):
    _, _, doc, _ = study
    inside, total = {n: 0 for n in NAMED}, 0
    for task in PilotTask:
        fits = doc["fits"][task]
        assert fits["N"] == 6
        for n in NAMED:
            assert fits["identified_fraction"][n] == 1.0, (task, n)
            inside[n] += fits["truth_coverage"][n] * fits["N"]
        total += fits["N"]
    # the force task's reflex gains cannot be told from zero: reported, not returned silently
    force = doc["fits"]["force"]["per_session"][0]["parameters"]
    assert not force["k_p_n_per_m"]["identified"] and force["k_p_n_per_m"]["note"]
    for n in NAMED:
        assert inside[n] / total >= 0.9, (n, inside[n], total)


def test_property_mean_regenerates_through_the_simulator(study):
    _, out, doc, _ = study
    lever = load_sessions(out)[0].lever
    f = np.asarray(doc["freq_hz"])
    for task in PilotTask:
        pilot = PilotParams.model_validate(doc["fits"][task]["pilot"])
        physics = RigPhysics(lever=lever)
        exact = exact_frfs(f, physics, pilot)
        for frf in FRFS:
            ours = np.asarray(doc["bands"][task][frf]["property_mean"]["gain_db"])
            assert np.max(np.abs(20 * np.log10(np.abs(exact[frf])) - ours)) < 0.1, (task, frf)
        assert doc["bands"][task]["h_bdft"]["min_max_note"].startswith("N = 3 < 46")
    assert min_n_for_min_max() == 46


def test_repeatability_interval_holds_the_known_session_spread(study):
    s, out, doc, _ = study
    sessions = load_sessions(out)
    pilots = draw_population(s.population.size, s.population.seed)
    inside = cells = 0
    for task in PilotTask:
        s_w = session_spread_db(pilots, task, sessions[0].freq_hz, sessions[0].lever,
                                s.population.seed, DEFAULT_BANDS_HZ)
        for (frf, band), sd in s_w.items():
            rep = doc["repeatability"][task][frf][band.removesuffix(" Hz")]
            cells += 1
            inside += rep["ci95_db"][0] <= 2.77 * sd <= rep["ci95_db"][1]
    assert cells == 27 and inside / cells >= 0.85, (inside, cells)


def test_sessions_record_a_counterbalanced_task_order(study):
    s, out, _, page = study
    orders = {(p.index, k): task_order(p.index, k, s.design.tasks)
              for p in draw_population(6, 0) for k in (1, 2)}
    assert len({orders[(i, 1)] for i in range(6)}) == 6  # each order once over six subjects
    for path in sorted(out.glob("*/session-*/session.json")):
        doc = json.loads(path.read_text())
        assert sorted(doc["task_order"]) == sorted(s.design.tasks)
        assert set(doc["runs"]) == {"cd", *s.design.tasks}
        run = json.loads((path.parent / doc["runs"]["relax"]["bdft"]["frf"]).read_text())["run"]
        assert run["task"] == "relax"
        assert run["context"] == {"study": "suite-study", "session": doc["session"]}
    assert "N = 3" in page.read_text()


@pytest.mark.parametrize("text, where", [
    (STUDY.replace('"force"]', '"yield"]'), "design.tasks.2"),
    (STUDY.replace("precision_db", "precison_db"), "protocol.precison_db"),
    (STUDY.replace("averages = 30", "averages = 1"), "protocol.averages"),
    (STUDY.replace('"relax", "force"', '"relax", "relax"'), "design"),
    (WITHOUT_POPULATION + LISTED.format(code="P01") + LISTED.format(code="P01"),
     "duplicate subject code(s) P01"),
])
def test_bad_study_files_are_refused_naming_file_and_field(tmp_path, text, where):
    path = tmp_path / "s.toml"
    path.write_text(text)
    result = CliRunner().invoke(app, ["study", "run", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2, result.output
    flat = " ".join(result.output.split())
    assert str(path) in flat.replace(" ", "") or str(path) in flat
    assert where in flat
    assert not (tmp_path / "o").exists()  # refused before anything ran


def test_a_session_that_does_not_follow_the_study_protocol_is_refused(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(WITHOUT_POPULATION + LISTED.format(code="P01"))
    result = CliRunner().invoke(app, ["study", "session", str(path), "--subject", "P01",
                                      "--session", "1", "--precision-db", "1.0",
                                      "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    flat = " ".join(result.output.split())
    assert "precision_db = 1.0" in flat and "0.5" in flat
    result = CliRunner().invoke(app, ["study", "session", str(path), "--subject", "P02",
                                      "--session", "1", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "no subject 'P02'" in " ".join(result.output.split())
    assert not (tmp_path / "o").exists()
