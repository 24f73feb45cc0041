"""The REST API through a real uvicorn server on 127.0.0.1, with httpx."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from analysis import strict_json
from analysis.frf_io import load_frf
from bench.service.auth import TokenStore
from protocols.states import EXCITING
from tests.service.conftest import LiveServer

SUBJECT = {"code": "S01", "sex": "female", "age_years": 26, "mass_kg": 53, "height_m": 1.72,
           "notes": ""}
SHORT = {"averages": 3, "record_s": 10.0}


def wait_state(client, run_id, states, timeout_s=120):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        run = client.get(f"/runs/{run_id}").json()
        if run["state"] in states:
            return run
        time.sleep(0.2)
    raise AssertionError(f"run {run_id} still {run['state']}")


def wait_phase(client, run_id, phases, timeout_s=120):
    """Wait until the run reports one of ``phases`` (its latest state event)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        run = client.get(f"/runs/{run_id}").json()
        if run["progress"].get("state") in phases:
            return run
        assert run["state"] in ("queued", "running"), run
        time.sleep(0.05)
    raise AssertionError(f"run {run_id} never reached {phases}: {run['progress']}")


def test_health_and_auth(live):
    with live.client(None) as anon:
        assert anon.get("/health").json()["status"] == "ok"
        r = anon.get("/rig")
        assert r.status_code == 401 and "bearer token" in r.json()["detail"]
        r = anon.get("/rig", headers={"Authorization": "Bearer wrong"})
        assert r.status_code == 401 and r.json()["detail"] == "unknown token"
    with live.client("viewer") as viewer:
        rig = viewer.get("/rig").json()
        assert rig["transport"]["simulated"] and rig["busy"] is False
        assert set(rig["nodes"]) >= {"encoder", "hub", "safety"}
        r = viewer.post("/subjects", json=SUBJECT)
        assert r.status_code == 403 and "viewer" in r.json()["detail"]
        assert viewer.post("/estop").status_code == 202  # any valid token may stop the rig
    with live.client("operator") as op:
        r = op.post("/subjects", json=SUBJECT)
        assert r.status_code == 201 and r.json()["code"] == "S01" and r.json()["id"] == 1
        assert op.post("/subjects", json=SUBJECT).status_code == 409
        bad = op.post("/subjects", json={**SUBJECT, "code": "S02", "mass_kg": 5})
        assert bad.status_code == 422 and "mass_kg" in json.dumps(bad.json())
        assert op.get("/subjects/99").status_code == 404
        assert op.post("/runs", json={"test": "cd", "subject_id": 99}).status_code == 404
        assert op.post("/runs", json={"test": "xyz", "subject_id": 1}).status_code == 422
        # CD at the random test's peak would leave the lever's envelope: refused, nothing moves
        peak = op.post("/runs", json={"test": "cd", "subject_id": 1, "signal": "multisine",
                                      "match": "peak"})
        assert peak.status_code == 422 and "±8° envelope" in peak.json()["detail"]
        assert op.get("/runs").json() == []
    spec = live.client("viewer").get("/openapi.json").json()
    assert "/runs/{run_id}/frf" in spec["paths"]


def test_full_run_busy_live_stream_and_results(live):
    op = live.client("operator")
    sid = op.post("/subjects", json=SUBJECT).json()["id"]
    seen = []
    # live status: the whole run's server-sent events, each one strict JSON (no NaN, Infinity)
    with live.client("viewer").stream("GET", "/events", params={"limit": 100000}) as stream:
        r = op.post("/runs", json={"test": "cd", "subject_id": sid, **SHORT})
        assert r.status_code == 202
        run_id = r.json()["id"]
        busy = op.post("/runs", json={"test": "fdft", "subject_id": sid, **SHORT})
        assert busy.status_code == 409 and "busy" in busy.json()["detail"]
        # a recording still being written is not sent (its length would not match the header)
        growing = op.get(f"/runs/{run_id}/recording")
        assert growing.status_code == 409 and "still recording" in growing.json()["detail"]
        for line in stream.iter_lines():
            if line.startswith("data: "):
                seen.append(strict_json.loads(line[6:]))
                if seen[-1].get("type") == "run" and seen[-1].get("state") == "done":
                    break
    assert any(e["type"] == "rig" for e in seen)
    assert any(e.get("run_id") == run_id for e in seen)
    estimates = [e for e in seen if e.get("type") == "estimate"]
    # the first estimates' upper gain bounds are not finite yet: they came as null
    assert estimates and any(None in e["gain_hi"] for e in estimates)
    assert estimates[-1]["n_averages"] == 3 and None not in estimates[-1]["gain_hi"]
    run = wait_state(op, run_id, {"done", "aborted", "failed"})
    assert run["state"] == "done", run["reason"]
    assert run["summary"]["n_averages"] == 3
    frf = strict_json.loads(op.get(f"/runs/{run_id}/frf").content)
    assert len(frf["freq_hz"]) == 71 and frf["run"]["test"] == "cd"
    rec = op.get(f"/runs/{run_id}/recording")
    assert rec.status_code == 200
    path = live.tmp / "got.mcap"
    path.write_bytes(rec.content)
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count > 100
    assert op.get(f"/subjects/{sid}/decomposition").status_code == 409  # exists, but only one test done


def test_abort_and_estop(live):
    op = live.client("operator")
    sid = op.post("/subjects", json=SUBJECT).json()["id"]
    run_id = op.post("/runs", json={"test": "cd", "subject_id": sid, "averages": 30}).json()["id"]
    wait_phase(op, run_id, EXCITING)  # the shaker drives: an abort now is an abort
    assert op.post(f"/runs/{run_id}/abort").status_code == 202
    run = wait_state(op, run_id, {"aborted", "failed", "done"})
    assert run["state"] == "aborted" and run["reason"] == "operator abort"
    assert op.post(f"/runs/{run_id}/abort").status_code == 409
    run_id = op.post("/runs", json={"test": "fdft", "subject_id": sid, "averages": 30}).json()["id"]
    wait_phase(op, run_id, EXCITING)
    estop = live.client("viewer").post("/estop")
    assert estop.status_code == 202 and estop.json()["aborted_run"] == run_id
    run = wait_state(op, run_id, {"aborted", "failed", "done"})
    assert run["state"] == "aborted" and run["reason"] == "operator abort"


def test_decomposition_and_report_after_four_tests(live):
    op = live.client("operator")
    sid = op.post("/subjects", json=SUBJECT).json()["id"]
    for test in ("cd", "fdft", "b2fol", "bdft"):
        run_id = op.post("/runs", json={"test": test, "subject_id": sid, **SHORT}).json()["id"]
        run = wait_state(op, run_id, {"done", "aborted", "failed"})
        assert run["state"] == "done", (test, run["reason"])
    doc = op.get(f"/subjects/{sid}/decomposition").json()
    assert set(doc["errors"]) == {"0.5-4", "4-7.5", "0.5-7.5"}
    adm = np.array(doc["h_adm"]["re"])
    assert adm[0] < 0
    html = op.get(f"/subjects/{sid}/report")
    assert html.status_code == 200 and html.text.count("data:image/png") == 5
    # a B2FOL of another task is the latest: the runs no longer belong together
    other = op.post("/runs", json={"test": "b2fol", "subject_id": sid, "task": "position",
                                   **SHORT}).json()["id"]
    assert wait_state(op, other, {"done", "aborted", "failed"})["state"] == "done"
    first = min(r["id"] for r in op.get("/runs", params={"subject": SUBJECT["code"],
                                                          "test": "fdft"}).json())
    for path in ("decomposition", "report"):
        r = op.get(f"/subjects/{sid}/{path}")
        assert r.status_code == 409, r.text
        assert r.json()["detail"] == (f"run {first} (fdft) and run {other} (b2fol) do not "
                                      "belong together: task 'relax' against 'position'")
    # invalidated, it is left out: the four that belong together are combined again
    assert op.post(f"/runs/{other}/validity", json={"valid": False, "reason": "wrong task"}
                   ).status_code == 200
    assert op.get(f"/subjects/{sid}/decomposition").json()["h_adm"]["re"] == doc["h_adm"]["re"]
    # later BDFTs along pitch and in two axes measure other FRFs: never taken for heave's
    for axes in ({"axis": "pitch"}, {"axes": ["heave", "surge"], "signal": "multisine"}):
        later = op.post("/runs", json={"test": "bdft", "subject_id": sid, **SHORT, **axes}
                        ).json()["id"]
        assert wait_state(op, later, {"done", "aborted", "failed"})["state"] == "done"
        again = op.get(f"/subjects/{sid}/decomposition").json()
        assert again["h_bdft_direct"] == doc["h_bdft_direct"], axes


def test_the_service_runs_its_rig_in_a_process_and_ends_it_on_stop(tmp_path):
    server = LiveServer(tmp_path, sim_transport="process").start()
    try:
        rig = server.manager.session.sim.process
        assert rig is not None and rig.poll() is None  # a child process of the service
        op = server.client("operator")
        sid = op.post("/subjects", json=SUBJECT).json()["id"]
        run_id = op.post("/runs", json={"test": "cd", "subject_id": sid, "averages": 2}
                         ).json()["id"]
        run = wait_state(op, run_id, {"done", "aborted", "failed"})
        assert run["state"] == "done", run["reason"]
        assert run["summary"]["n_averages"] == 2
    finally:
        server.stop()
    assert rig.wait(timeout=10) is not None  # stopping the service ended it


def test_multisine_run_with_precision_through_the_api(live):
    op = live.client("operator")
    sid = op.post("/subjects", json=SUBJECT).json()["id"]
    bad = op.post("/runs", json={"test": "b2fol", "subject_id": sid, "precision_deg": 5.0})
    assert bad.status_code == 422 and "precision_db" in json.dumps(bad.json())
    r = op.post("/runs", json={"test": "b2fol", "subject_id": sid, "lines": "random-odd",
                               "averages": 10, "precision_db": 1.0})
    assert r.status_code == 202, r.json()
    run = wait_state(op, r.json()["id"], {"done", "aborted", "failed"})
    assert run["state"] == "done", run["reason"]
    summary = run["summary"]
    assert summary["estimator"] == "periodic" and summary["n_averages"] < 10
    assert summary["stop_reason"].startswith("precision")
    assert summary["crest_factor"] <= 1.6 and summary["distortion_db"] < -40
    frf = op.get(f"/runs/{run['id']}/frf").json()
    assert frf["estimator"] == "periodic" and len(frf["freq_hz"]) == 27
    assert len(frf["distortion_db"]) == 44 and frf["stop_reason"] == summary["stop_reason"]


def test_the_combined_test_through_the_api_gives_both_frfs(live):
    op = live.client("operator")
    sid = op.post("/subjects", json=SUBJECT).json()["id"]
    r = op.post("/runs", json={"test": "fdbt", "subject_id": sid, "averages": 2,
                               "record_s": 5.0})  # 5 s periods: sooner converged
    assert r.status_code == 202, r.json()
    run = wait_state(op, r.json()["id"], {"done", "aborted", "failed"})
    assert run["state"] == "done", run["reason"]
    assert run["summary"]["frfs"] == ["h_fdft", "h_bdft"]
    first = op.get(f"/runs/{run['id']}/frf").json()
    bdft = op.get(f"/runs/{run['id']}/frf", params={"name": "h_bdft"}).json()
    assert first["name"] == "h_fdft" and bdft["name"] == "h_bdft"
    assert first["input"]["name"] == "stinger_torque" and bdft["input"]["name"] == "seat_accel"
    assert bdft["estimator"] == "mimo-interleaved" and bdft["n_averages"] == 2
    assert op.get(f"/runs/{run['id']}/frf", params={"name": "h_cd"}).status_code == 409


def test_a_run_in_several_axes_through_the_api_gives_one_frf_per_axis(live):
    op = live.client("operator")
    sid = op.post("/subjects", json=SUBJECT).json()["id"]
    r = op.post("/runs", json={"test": "bdft", "subject_id": sid, "averages": 2,
                               "axes": ["heave", "pitch"], "task": "relax"})
    assert r.status_code == 202, r.json()
    run = wait_state(op, r.json()["id"], {"done", "aborted", "failed"})
    assert run["state"] == "done", run["reason"]
    assert run["params"]["axes"] == ["heave", "pitch"]
    assert run["summary"]["frfs"] == ["h_bdft_heave", "h_bdft_pitch"]
    pitch = op.get(f"/runs/{run['id']}/frf", params={"name": "h_bdft_pitch"}).json()
    assert pitch["input"]["name"] == "imu_ay" and pitch["input_axis"] == "pitch"
    assert pitch["run"]["axes"] == ["heave", "pitch"]
    # axes on a shaker test: refused, naming why
    r = op.post("/runs", json={"test": "fdft", "subject_id": sid, "axes": "heave,pitch",
                               "task": "relax"})
    assert r.status_code == 422 and "axes applies to the tests that move the seat" in r.text


def test_a_prediction_from_the_runs_of_a_campaign(live):
    op = live.client("operator")
    sid = op.post("/subjects", json={**SUBJECT, "code": "P01"}).json()["id"]
    ids = {}
    for test in ("fdft", "bdft"):
        ids[test] = op.post("/runs", json={"test": test, "subject_id": sid, **SHORT}).json()["id"]
        assert wait_state(op, ids[test], {"done", "aborted", "failed"})["state"] == "done"
    body = {"bdft_run": ids["bdft"], "fdft_run": ids["fdft"], "mc_draws": 500,
            "change": {"kind": "deltas", "d_inertia_kgm2": 0.1, "d_static_moment_kgm": 0.05}}
    r = op.post("/predictions", json=body)
    assert r.status_code == 201, r.text
    doc = strict_json.loads(op.get(f"/predictions/{r.json()['id']}").content)
    frf = load_frf(json.dumps(doc["h_bdft"]))
    assert frf.estimator == "prediction" and frf.hv.size == len(doc["freq_hz"]) == 71
    assert doc["inputs"]["h_bdft"]["run"] == ids["bdft"] and len(doc["kappa"]) == 71
    assert [p["id"] for p in live.client("viewer").get("/predictions").json()] == [doc["id"]]
    # filed in the catalog, its id the database's: a lost document's id is not given again
    row = live.manager.catalog.prediction(doc["id"])
    assert (row.bdft_run, row.fdft_run, row.token_id) == (
        ids["bdft"], ids["fdft"], TokenStore.id_of(live.tokens["operator"]))
    Path(row.path).unlink()
    lost = op.get(f"/predictions/{doc['id']}")
    assert lost.status_code == 404 and "document" in lost.json()["detail"]
    assert op.post("/predictions", json=body).json()["id"] == doc["id"] + 1
    # the runs swapped: neither holds what its role needs
    swapped = op.post("/predictions", json={**body, "bdft_run": ids["fdft"],
                                            "fdft_run": ids["bdft"]})
    assert swapped.status_code == 409 and "h_bdft" in swapped.json()["detail"]
    assert op.post("/predictions", json={**body, "bdft_run": 9999}).status_code == 404
    unstable = op.post("/predictions", json={**body, "change": {"kind": "deltas",
                                                                "d_stiffness_nm": -50.0}})
    assert unstable.status_code == 409 and "statically unstable" in unstable.json()["detail"]
    posture = op.post("/predictions", json={**body, "change": {"kind": "lever",
                                                               "theta0_deg": 30.0}})
    assert posture.status_code == 422 and "theta0_deg" in posture.text
    assert live.client("viewer").post("/predictions", json=body).status_code == 403
    assert op.get("/predictions/77").status_code == 404
    # audited like every other action, on the run it started from
    assert [a["action"] for a in op.get(f"/runs/{ids['bdft']}").json()["trail"]] == [
        "run_started", "prediction_made", "prediction_made"]
    # an FDFT of another task does not belong with this BDFT; an invalid run is no start
    other = op.post("/runs", json={"test": "fdft", "subject_id": sid, "task": "position",
                                   **SHORT}).json()["id"]
    assert wait_state(op, other, {"done", "aborted", "failed"})["state"] == "done"
    apart = op.post("/predictions", json={**body, "fdft_run": other})
    assert apart.status_code == 409 and apart.json()["detail"] == (
        f"run {ids['bdft']} (bdft) and run {other} (fdft) do not belong together: task "
        "'relax' against 'position'")
    op.post(f"/runs/{ids['fdft']}/validity", json={"valid": False, "reason": "sneezed"})
    invalid = op.post("/predictions", json=body)
    assert invalid.status_code == 409 and "is invalid" in invalid.json()["detail"]


def test_the_service_measures_a_prototype_lever_on_its_simulated_rig(tmp_path):
    lever = tmp_path / "proto.toml"
    lever.write_text("[lever]\ndamping_nms_per_rad = 0.35\nmass_kg = 4.0\n")
    server = LiveServer(tmp_path, sim_lever=lever).start()
    try:
        op = server.client("operator")
        sid = op.post("/subjects", json=SUBJECT).json()["id"]
        run_id = op.post("/runs", json={"test": "cd", "subject_id": sid, **SHORT}).json()["id"]
        assert wait_state(op, run_id, {"done", "aborted", "failed"})["state"] == "done"
        recorded = op.get(f"/runs/{run_id}/frf").json()["run"]["lever"]
        assert recorded["damping_nms_per_rad"] == 0.35 and recorded["mass_kg"] == 4.0
    finally:
        server.stop()


def test_runs_are_filed_under_a_study_they_follow_with_their_task(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text('name = "lab-2027"\n[protocol]\nsignal = "multisine"\naverages = 10\n'
                     'precision_db = 1.0\n[[subjects]]\ncode = "S01"\nsex = "female"\n'
                     'age_years = 26\nmass_kg = 53\nheight_m = 1.72\n'
                     '[design]\ntasks = ["position", "force"]\nsessions = 2\n')
    server = LiveServer(tmp_path, studies=(study,)).start()
    try:
        op = server.client("operator")
        listed = op.get("/studies").json()
        assert listed == [{"name": "lab-2027", "protocol": {
            "signal": "multisine", "averages": 10, "record_s": None, "overlap": None,
            "precision_db": 1.0, "precision_deg": None, "match": None, "level": None,
            "lines": None}, "tasks": ["position", "force"],
            "sessions": 2, "subjects": ["S01"]}]
        sid = op.post("/subjects", json=SUBJECT).json()["id"]
        filed = {"test": "b2fol", "subject_id": sid, "signal": "multisine", "averages": 10,
                 "precision_db": 1.0, "study": "lab-2027", "session": 2, "task": "force"}
        refusals = [({**filed, "precision_db": 0.5}, 409, "precision_db = 0.5"),
                    ({**filed, "task": "relax"}, 409, "not relax"),
                    ({**filed, "session": 3}, 409, "no session 3"),
                    ({**filed, "study": "other"}, 404, "no study 'other'"),
                    ({k: v for k, v in filed.items() if k != "session"}, 422, "its session"),
                    ({"test": "cd", "subject_id": sid, "task": "force"}, 422, "has no task")]
        for body, status, why in refusals:
            r = op.post("/runs", json=body)
            assert r.status_code == status and why in r.json()["detail"], (body, r.json())
        assert op.get("/runs").json() == []  # nothing was filed, nothing moved
        # the options it leaves out are the study's, not the test's defaults
        r = op.post("/runs", json={k: v for k, v in filed.items()
                                   if k not in ("signal", "averages", "precision_db")})
        assert r.status_code == 202, r.json()
        run = wait_state(op, r.json()["id"], {"done", "aborted", "failed"})
        assert run["state"] == "done", run["reason"]
        assert (run["params"]["study"], run["params"]["session"], run["params"]["task"]) == \
            ("lab-2027", 2, "force")
        assert (run["params"]["signal"], run["params"]["averages"],
                run["params"]["precision_db"]) == ("multisine", 10, 1.0)
        doc = op.get(f"/runs/{run['id']}/frf").json()
        frf_run = json.loads(open(server.manager.catalog.run(run["id"]).frf_path).read())["run"]
        assert frf_run["task"] == "force"
        assert frf_run["context"] == {"study": "lab-2027", "session": 2, "display_lost_s": 0.0}
        assert doc["estimator"] == "periodic"
    finally:
        server.stop()
