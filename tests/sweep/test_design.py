"""Sweep files and designs: keys from parameters, and bad input refused before any task."""

from __future__ import annotations

import pytest

from bench.sweep.design import SweepError, design, load_sweep

BASE = """name = "t"
seed = 7
[grid]
signal = ["random", "multisine"]
averages = [8, 16]
[pilots]
seeds = [1, 2]
realism = ["off"]
[run]
tests = ["bdft"]
"""


def _sweep(tmp_path, text=BASE):
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    return load_sweep(path), str(path)


def test_the_design_is_every_combination_keyed_by_its_parameters(tmp_path):
    sweep, src = _sweep(tmp_path)
    tasks = design(sweep, src)
    assert len(tasks) == 2 * 2 * 2 and len({t.key for t in tasks}) == 8
    # editing the design (one more value) keeps every existing task's key and seed
    more, _ = _sweep(tmp_path, BASE.replace("averages = [8, 16]", "averages = [8, 16, 32]"))
    bigger = {t.key: t.seed for t in design(more, src)}
    assert all(bigger[t.key] == t.seed for t in tasks) and len(bigger) == 12
    # the key says the parameters: another pilot seed is another task
    assert tasks[0].params() == {"options": {"signal": "random", "averages": 8},
                                 "pilot_seed": 1, "realism": "off", "test": "bdft"}


def test_a_seeded_random_design_is_a_reproducible_subset(tmp_path):
    sweep, src = _sweep(tmp_path, BASE + "[random]\nn = 3\n")
    a, b = design(sweep, src), design(sweep, src)
    assert [t.key for t in a] == [t.key for t in b] and len(a) == 3


@pytest.mark.parametrize("edit, match", [
    (("[grid]", "[grid]\ncolour = ['red']"), r"grid\.colour: \['red'\] is not allowed: Extra inputs are not permitted"),
    (("averages = [8, 16]", "averages = [1]"), r"grid\.averages: \[1\] is not allowed: 1: Input should be greater than or equal to 2"),
    (("tests = [\"bdft\"]", "tests = []"), r"run\.tests: \[\] is not allowed: List should have at least 1 item"),
    (("seeds = [1, 2]", "seeds = []"), r"pilots\.seeds: \[\] is not allowed: List should have at least 1 item"),
    (("tests = [\"bdft\"]", "tests = [\"xyz\"]"), r"run\.tests\.0: 'xyz' is not allowed: Input should be"),
    (("signal = [\"random\", \"multisine\"]", "signal = [\"random\"]\nlines = [\"random-odd\"]"),
     r"bdft with averages = 8, signal = 'random', lines = 'random-odd': excitation.lines"),
    (("[grid]", "[grid\n"), r"not valid TOML"),
])
def test_bad_input_names_the_key_and_the_file_before_any_task(tmp_path, edit, match):
    path = tmp_path / "sweep.toml"
    path.write_text(BASE.replace(*edit, 1))
    with pytest.raises(SweepError, match=match) as info:
        design(load_sweep(path), str(path))
    assert str(path) in str(info.value)
