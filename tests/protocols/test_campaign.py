"""The campaign on the simulated rig: four runs, decomposition.json, report.html."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from analysis import strict_json
from bench.cli import app


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("campaign")
    result = CliRunner().invoke(app, ["campaign", "--averages", "6", "--seed", "2",
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


def test_campaign_writes_runs_decomposition_and_report(campaign_dir):
    files = {p.name for p in campaign_dir.iterdir()}
    for test in ("cd", "fdft", "b2fol", "bdft"):
        assert any(f.endswith(f"-{test}.mcap") for f in files)
        assert any(f.endswith(f"-{test}.frf.json") for f in files)
    doc = json.loads((campaign_dir / "decomposition.json").read_text())
    for key in ("freq_hz", "h_cd", "h_fdft", "h_b2fol", "h_cdft", "h_adm", "h_bdft_direct",
                "h_bdft_reconstructed", "coherence", "errors"):
        assert key in doc
    assert set(doc["errors"]) == {"0.5-4", "4-7.5", "0.5-7.5"}
    assert set(doc["errors"]["0.5-7.5"]) == {"max_db", "rms_db", "max_deg", "rms_deg"}
    html = (campaign_dir / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 5


def test_reconstruction_matches_direct_within_1_db_and_5_deg(campaign_dir):
    doc = json.loads((campaign_dir / "decomposition.json").read_text())
    whole = doc["errors"]["0.5-7.5"]
    assert whole["max_db"] < 1.0 and whole["max_deg"] < 5.0
    # and H_ADM has the sign convention of science §1: negative real at low frequency
    adm = np.array(doc["h_adm"]["re"]) + 1j * np.array(doc["h_adm"]["im"])
    assert adm[0].real < 0


def test_every_json_the_campaign_writes_is_strict(campaign_dir):
    """FRF files, decomposition.json and every JSON message of every recording: no NaN or
    Infinity (a strict parser raises on them)."""
    files = sorted(campaign_dir.glob("*.json"))
    assert len(files) == 5
    for path in files:
        strict_json.loads(path.read_text())
    n = 0
    for mcap in sorted(campaign_dir.glob("*.mcap")):
        with open(mcap, "rb") as f:
            for schema, _, message in make_reader(f).iter_messages():
                if schema is not None and schema.encoding == "jsonschema":
                    strict_json.loads(message.data)
                    n += 1
    assert n > 1000
