"""``bench export --uff``: an FRF JSON as UFF 58, re-read by pyuff line for line."""

from __future__ import annotations

import numpy as np
import pyuff
from scipy import signal
from typer.testing import CliRunner

from analysis.frf import estimate
from analysis.frf_base import Channel
from bench.cli import app


def test_export_writes_a_uff58_that_pyuff_reads_back(tmp_path):
    rng = np.random.default_rng(0)
    fs = 128.0
    x = rng.standard_normal(int(40 * fs))
    y = signal.lfilter([0.2, 0.1], [1.0, -0.5], x)
    frf = estimate(x, y, fs, record_s=4.0, band_hz=(0.5, 7.5),
                   input=Channel("stinger_torque", "N m"), output=Channel("theta_cd", "rad"))
    src = tmp_path / "run-cd.frf.json"
    src.write_text(frf.to_json())
    r = CliRunner().invoke(app, ["export", str(src)])
    assert r.exit_code == 0, r.output
    ds = pyuff.UFF(str(tmp_path / "run-cd.uff")).read_sets()
    assert ds["func_type"] == 4 and ds["id3"] == "theta_cd / stinger_torque"
    np.testing.assert_allclose(ds["x"], frf.freq_hz, rtol=1e-9)
    np.testing.assert_allclose(ds["data"], frf.hv, rtol=1e-9)
    assert ds["ordinate_axis_units_lab"] == "rad/N m"
    bad = tmp_path / "bad.frf.json"
    bad.write_text("{}")
    r = CliRunner().invoke(app, ["export", str(bad)])
    assert r.exit_code == 2 and "cannot read" in r.output
