"""Strict JSON: every non-finite number written as null, and refused when read strictly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis import strict_json
from analysis.frf import estimate
from analysis.frf_io import load_frf


def test_non_finite_numbers_become_null_numpy_values_plain():
    doc = {"a": [1.5, math.inf, -math.inf, math.nan], "b": np.array([2.0, np.inf]),
           "c": np.float64("nan"), "d": (np.int64(3), "x"), "e": {"f": np.array([[1, 2]])}}
    text = strict_json.dumps(doc)
    assert strict_json.loads(text) == {"a": [1.5, None, None, None], "b": [2.0, None],
                                       "c": None, "d": [3, "x"], "e": {"f": [[1, 2]]}}


@pytest.mark.parametrize("text", ['{"x": NaN}', '[Infinity]', '{"y": [1, -Infinity]}'])
def test_the_strict_reader_refuses_what_python_writes_by_default(text):
    with pytest.raises(ValueError, match="not strict JSON"):
        strict_json.loads(text)


def test_an_frf_with_an_unbounded_gain_writes_null_and_reads_back():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(1024)
    frf = estimate(x, 2.0 * x + 0.1 * rng.standard_normal(1024), 512.0, record_s=2.0)
    assert frf.n_averages == 1 and np.all(np.isinf(frf.gain_ci95[1]))  # one average: no bound
    doc = strict_json.loads(frf.to_json())
    assert set(doc["gain_ci95"]["hi"]) == {None}
    back = load_frf(frf.to_json())
    np.testing.assert_array_equal(back.hv, frf.hv)
    assert np.all(np.isinf(back.gain_ci95[1]))
