"""A study file's bad value is refused naming the file, the field and the value; a resume
skips only what this software filed under this protocol."""

from __future__ import annotations

import json

import pytest

from bench.study.design import StudyError, load_study


def test_a_bad_value_in_a_study_file_is_named_with_its_field_and_file(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text('name = "x"\n[design]\ntasks = ["relax", "dance"]\n')
    with pytest.raises(StudyError) as exc:
        load_study(path)
    assert f"{path}: design.tasks.1: 'dance' is not allowed: Input should be 'position', " \
        "'relax' or 'force'" in str(exc.value)


STUDY = """
name = "resume-study"
[protocol]
signal = "multisine"
averages = 30
[population]
size = 2
seed = 7
[design]
tasks = ["position", "relax"]
sessions = 1
"""


def test_a_resume_skips_only_sessions_filed_by_this_version_under_this_protocol(tmp_path):
    """Of three filed sessions, only the one this software filed under this study's protocol
    is skipped; one of another protocol, then of another version, is run again; without
    --resume every session runs."""
    from analysis import strict_json
    from bench.study.runner import SESSION_FILE, _jobs, session_dir
    from protocols.version import SOFTWARE_VERSION
    from sim_hw.model.population import draw_population

    (tmp_path / "study.toml").write_text(STUDY)
    study = load_study(tmp_path / "study.toml")
    protocol = json.loads(strict_json.dumps(study.protocol.model_dump()))
    a, b = (p.code for p in draw_population(2, 7))
    filed = {a: {"software": SOFTWARE_VERSION, "protocol": protocol},
             b: {"software": SOFTWARE_VERSION, "protocol": {**protocol, "averages": 60}}}
    for code, doc in filed.items():
        folder = session_dir(tmp_path, code, 1)
        folder.mkdir(parents=True)
        (folder / SESSION_FILE).write_text(json.dumps(doc))
    todo, skipped, stale = _jobs(study, tmp_path, resume=True)
    assert skipped == [f"{a}/session-1"]
    assert stale == [f"{b}/session-1"] and [name for name, _, _ in todo] == stale
    (session_dir(tmp_path, b, 1) / SESSION_FILE).write_text(json.dumps(
        {"software": "0.0.1", "protocol": protocol}))
    assert _jobs(study, tmp_path, resume=True)[2] == [f"{b}/session-1"]
    assert [name for name, _, _ in _jobs(study, tmp_path, resume=False)[0]] == \
        [f"{a}/session-1", f"{b}/session-1"]
