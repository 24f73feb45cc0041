"""Every record length the command line accepts runs to the end: the control keeps its own
frames (``control.frame_s``) whatever ``record_s`` the acquisition uses."""

from __future__ import annotations

import numpy as np
import pytest

from bench.session import open_session
from protocols.definition import TEST_NAMES, load_definition
from protocols.runner import TestRunner
from sim_hw.model.exact import exact_frf

RECORD_S = (2.0, 5.0, 10.0, 20.0)

#: measured with rig seeds 5–12 (runner seed 2), 15 lines 0.5–7.5 Hz, ≥ 90 % asked: ≤ 1 miss
_CD_2S_BOUNDS = pytest.mark.xfail(strict=True, reason=(
    "CD with 2 s records: the two band-edge lines carry Hann leakage bias (0.5 Hz next to the "
    "0.32 Hz lever mode, 7.5 Hz at the excitation's upper edge). 0.5 Hz is outside the 95 % "
    "bounds for 8 seeds of 8, 7.5 Hz for 4 of 8 (2 of 8 with 0.1 s grants); seed 5 misses "
    "both: 13 of 15 lines (86.7 %). Periodic excitation (issue 12) removes the leakage."))


@pytest.fixture
def session():
    """A fresh rig per case: each outcome depends on its own seeds only."""
    s = open_session(sim="fast", seed=5)
    yield s
    s.close()


@pytest.mark.parametrize(("test", "record_s"), [
    pytest.param(test, record_s, marks=_CD_2S_BOUNDS if (test, record_s) == ("cd", 2.0) else (),
                 id=f"{test}-{record_s}")
    for test in TEST_NAMES for record_s in RECORD_S])
def test_each_record_length_completes_inside_the_exact_bounds(session, tmp_path, test, record_s):
    d = load_definition(test).with_acquisition(averages=4 if record_s < 20 else 3,
                                               record_s=record_s)
    assert d.control.frame_s == load_definition(test).control.frame_s
    result = TestRunner(session.rig, session.operator, tmp_path, seed=2).run(
        d, {"code": "S01"}, f"r-{test}-{record_s:g}")
    assert result.state == "done", result.reason
    frames = next(i for i, c in enumerate(result.control) if c["converged"]) + 1
    print(f"\n{test} record_s={record_s:g}: converged after {frames} control frames")
    frf = result.frf
    assert frf.record_s == record_s and np.allclose(np.diff(frf.freq_hz), 1.0 / record_s)
    truth = exact_frf(test, frf.freq_hz, session.physics)
    assert np.mean(np.abs(frf.hv - truth) <= frf.ci95_radius()) >= 0.9
    assert result.frf_path is not None and result.frf_path.exists()


def test_impossible_combinations_are_refused_before_excitation(session, tmp_path):
    with pytest.raises(ValueError, match=r"lines every 1 Hz.*set --record-s to 2 s or longer"):
        load_definition("cd").with_acquisition(record_s=1.0)
    d = load_definition("cd").with_acquisition(record_s=2.3, averages=2)
    k_before = session.rig.clock.k
    result = TestRunner(session.rig, session.operator, tmp_path).run(d, {}, "refused")
    assert result.state == "failed"
    assert "1177.6 samples at 512 Hz" in result.reason and "--record-s" in result.reason
    assert session.rig.clock.k == k_before and result.recording is None  # nothing moved
