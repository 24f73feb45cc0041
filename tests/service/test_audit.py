"""Who did what: token ids, labels, revocation, and the audit trail in the catalog and in the
run's recording."""

from __future__ import annotations

import json

from mcap.reader import make_reader
from typer.testing import CliRunner

from bench.cli import app
from bench.service.auth import TokenStore
from tests.service.test_api import EXCITING, SUBJECT, wait_phase, wait_state


def test_trail_names_who_started_and_who_stopped_the_run(live):
    store = TokenStore(live.config.tokens_file)
    second = store.add("operator", label="second operator")
    op, op2 = live.client("operator"), live.client(None)
    op2.headers["Authorization"] = f"Bearer {second}"
    sid = op.post("/subjects", json=SUBJECT).json()["id"]
    run_id = op.post("/runs", json={"test": "cd", "subject_id": sid, "averages": 30}).json()["id"]
    wait_phase(op, run_id, EXCITING)  # an abort before the excitation starts ends "failed"
    assert op2.post(f"/runs/{run_id}/abort").status_code == 202
    run = wait_state(op, run_id, {"done", "aborted", "failed"})
    assert run["state"] == "aborted"
    first_id, second_id = store.id_of(live.tokens["operator"]), store.id_of(second)
    trail = [(a["action"], a["token_id"], a["role"]) for a in run["trail"]]
    assert trail == [("run_started", first_id, "operator"), ("run_aborted", second_id, "operator")]
    assert run["trail"][1]["label"] == "second operator"
    with open(live.tmp / "data" / f"run-{run_id}-cd.mcap", "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    recorded = json.loads(meta["audit"]["trail"])
    assert [(a["action"], a["token_id"]) for a in recorded] == [t[:2] for t in trail]


def test_token_list_and_revoke_end_a_token_at_once(live):
    path = str(live.config.tokens_file)
    viewer = live.client("viewer")
    assert viewer.get("/subjects").status_code == 200
    token_id = TokenStore.id_of(live.tokens["viewer"])
    listed = CliRunner().invoke(app, ["token", "list", "--tokens", path])
    assert listed.exit_code == 0 and token_id in listed.output and "viewer" in listed.output
    assert CliRunner().invoke(app, ["token", "revoke", token_id, "--tokens", path]).exit_code == 0
    r = viewer.get("/subjects")
    assert r.status_code == 401 and r.json()["detail"] == "unknown token"
    assert CliRunner().invoke(app, ["token", "revoke", token_id, "--tokens", path]).exit_code == 1
    assert live.client("operator").get("/subjects").status_code == 200  # the others stay
