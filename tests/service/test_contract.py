"""The API keeps the contract it publishes: schemathesis, every phase (examples, coverage,
fuzzing, stateful along the document's links) and every check, against ``bench serve``'s app
on 127.0.0.1, for an operator and for a viewer token. It must find nothing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ST = Path(sys.executable).with_name("st")


@pytest.mark.skipif(not ST.exists(), reason="schemathesis is a test dependency")
@pytest.mark.parametrize(("role", "examples"), [("operator", 20), ("viewer", 10)])
def test_schemathesis_finds_nothing(live, role, examples, tmp_path):
    log = tmp_path / "strict-json.log"
    env = {**os.environ, "SCHEMATHESIS_HOOKS": "tests.service.st_hooks",
           "BENCH_STRICT_JSON_LOG": str(log)}
    out = subprocess.run(
        [str(ST), "run", f"{live.url}/openapi.json", "-H",
         f"Authorization: Bearer {live.tokens[role]}", "--checks", "all",
         "--max-examples", str(examples), "--seed", "20261213", "--no-color"],
        cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    summary = out.stdout[out.stdout.rfind("SUMMARY"):]
    print(summary)
    assert out.returncode == 0, out.stdout[-6000:] + out.stderr[-2000:]
    n_operations = sum(len(ops) for ops in live.client().get("/openapi.json").json()[
        "paths"].values())
    assert f"Tested: {n_operations}" in summary, summary  # every operation, none skipped
    for phase in ("Coverage", "Fuzzing", "Stateful"):
        assert f"✅ {phase}" in summary, summary
    # the strict-JSON check ran on the responses and on the event stream's events
    checked = log.read_text().splitlines()
    assert len(checked) > 50 and any(c.startswith("text/event-stream") for c in checked)


def test_openapi_declares_errors_media_types_and_bounds(live):
    doc = live.client().get("/openapi.json").json()
    paths = doc["paths"]
    run = paths["/runs/{run_id}"]["get"]
    assert {"401", "404", "422"} <= set(run["responses"])
    err = run["responses"]["404"]["content"]["application/json"]["schema"]["$ref"]
    assert err.endswith("/ErrorOut")
    param = run["parameters"][0]["schema"]
    assert (param["minimum"], param["maximum"]) == (1, 2**53 - 1)
    assert "application/x-mcap" in paths["/runs/{run_id}/recording"]["get"]["responses"]["200"][
        "content"]
    assert "text/event-stream" in paths["/events"]["get"]["responses"]["200"]["content"]
    assert "403" in paths["/runs"]["post"]["responses"]
    assert "413" in paths["/subjects"]["post"]["responses"]
    op = live.client()
    r = op.get("/subjects/-97887916298917052416")
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["path", "subject_id"]
    r = op.post("/subjects", content=b'{"code": "' + b"x" * 70000 + b'"}',
                headers={"Content-Type": "application/json"})
    assert r.status_code == 413 and "larger than 65536 bytes" in r.json()["detail"]
    r = op.request("OPTIONS", "/runs")
    assert r.status_code == 405 and r.headers["allow"] == "GET, POST"
