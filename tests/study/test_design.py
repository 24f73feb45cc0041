"""A study file's bad value is refused naming the file, the field and the value."""

from __future__ import annotations

import pytest

from bench.study.design import StudyError, load_study


def test_a_bad_value_in_a_study_file_is_named_with_its_field_and_file(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text('name = "x"\n[design]\ntasks = ["relax", "dance"]\n')
    with pytest.raises(StudyError) as exc:
        load_study(path)
    assert f"{path}: design.tasks.1: 'dance' is not allowed: Input should be 'position', " \
        "'relax' or 'force'" in str(exc.value)
