"""Consent and vibration exposure through the service: refusals before anything moves, and a
default BDFT test's filed exposure against a hand calculation from its recording."""

from __future__ import annotations

import datetime as dt

import numpy as np
import orjson
import pytest
from mcap.reader import make_reader
from scipy import signal

from bench.service.auth import TokenStore
from tests.service.conftest import LiveServer
from tests.service.test_api import SUBJECT, wait_state


def _wk_by_hand(accel: np.ndarray, fs_hz: float) -> float:
    """W_k-weighted rms the other way round: the standard's four analog filters, each made
    digital by the bilinear transform and run in time (lfilter)."""
    w = {k: 2 * np.pi * f for k, f in dict(w1=0.4, w2=100.0, w3=12.5, w4=12.5, w5=2.37,
                                           w6=3.35).items()}
    q = 1 / np.sqrt(2)
    filters = [
        ([1, 0, 0], [1, w["w1"] / q, w["w1"] ** 2]),  # high pass
        ([w["w2"] ** 2], [1, w["w2"] / q, w["w2"] ** 2]),  # low pass
        ([1 / w["w3"], 1], [1 / w["w4"] ** 2, 1 / (0.63 * w["w4"]), 1]),  # a-v transition
        (np.array([1 / w["w5"] ** 2, 1 / (0.91 * w["w5"]), 1]) * (w["w5"] / w["w6"]) ** 2,
         [1 / w["w6"] ** 2, 1 / (0.91 * w["w6"]), 1]),  # upward step
    ]
    y = accel - accel.mean()
    for num, den in filters:
        b, a = signal.bilinear(num, den, fs=fs_hz)
        y = signal.lfilter(b, a, y)
    return float(np.sqrt(np.mean(y**2)))


def _seat_accel(path: str) -> np.ndarray:
    blocks = []
    with open(path, "rb") as f:
        for _, _, m in make_reader(f).iter_messages(topics=["/raw/block"]):
            doc = orjson.loads(m.data)
            blocks.append((doc["k0"], doc["channels"]["seat_accel"]))
    blocks.sort()
    return np.nan_to_num(np.concatenate([np.array(v, dtype=float) for _, v in blocks]))


def test_a_default_bdft_tests_exposure_matches_its_recording(tmp_path):
    server = LiveServer(tmp_path).start()
    try:
        op = server.client("operator")
        sid = op.post("/subjects", json=SUBJECT).json()["id"]
        assert op.get(f"/subjects/{sid}/exposure").json()["a8_m_s2"] == 0
        run = wait_state(op, op.post("/runs", json={"test": "bdft", "subject_id": sid}
                                     ).json()["id"], {"done", "aborted", "failed"}, 300)
        assert run["state"] == "done", run["reason"]
        filed = run["summary"]["exposure"]
        recording = server.manager.catalog.run(run["id"]).recording
        accel = _seat_accel(recording)
        fs = server.manager.session.rig.config.fs_hz
        by_hand = _wk_by_hand(accel, fs)
        assert abs(filed["wk_rms_m_s2"] / by_hand - 1) < 0.005, (filed, by_hand)
        assert filed["duration_s"] == accel.size / fs
        assert filed["a8_m_s2"] == pytest.approx(
            filed["wk_rms_m_s2"] * np.sqrt(filed["duration_s"] / 28800), rel=1e-12)
        today = op.get(f"/subjects/{sid}/exposure").json()
        assert today["runs"] == 1 and today["a8_m_s2"] == filed["a8_m_s2"]
    finally:
        server.stop()


def test_consent_and_the_daily_limit_refuse_before_anything_moves(tmp_path):
    server = LiveServer(tmp_path, require_consent=True, exposure_limit_a8_m_s2=0.05).start()
    try:
        op = server.client("operator")
        sid = op.post("/subjects", json=SUBJECT).json()["id"]
        short = {"subject_id": sid, "averages": 12, "record_s": 10.0}
        k0 = server.manager.session.rig.clock.k
        r = op.post("/runs", json={"test": "b2fol", **short})
        assert r.status_code == 409 and "no consent on record for 'bdft-bench/1'" in \
            r.json()["detail"]
        assert op.get("/runs").json() == [] and server.manager.session.rig.clock.k == k0
        # a hands-off test needs no consent
        cd = op.post("/runs", json={"test": "cd", "subject_id": sid, "averages": 3})
        assert cd.status_code == 202
        wait_state(op, cd.json()["id"], {"done"})
        c = op.post(f"/subjects/{sid}/consents",
                    json={"date": dt.date.today().isoformat(), "protocol_version": "other/2"})
        assert c.status_code == 201
        assert c.json()["recorded_by"] == TokenStore.id_of(server.tokens["operator"])
        assert op.post("/runs", json={"test": "b2fol", **short}).status_code == 409
        op.post(f"/subjects/{sid}/consents", json={"date": "2026-12-01",
                                                   "protocol_version": "bdft-bench/1"})
        bad = op.post(f"/subjects/{sid}/consents", json={"date": "01/12/2026",
                                                         "protocol_version": "bdft-bench/1"})
        assert bad.status_code == 422 and "date" in bad.text
        first = op.post("/runs", json={"test": "b2fol", **short})
        assert first.status_code == 202, first.json()
        assert wait_state(op, first.json()["id"], {"done", "aborted", "failed"})["state"] == \
            "done"
        today = op.get(f"/subjects/{sid}/exposure").json()
        assert 0 < today["a8_m_s2"] < 0.05 and today["limit_a8_m_s2"] == 0.05
        n_runs = len(op.get("/runs").json())
        again = op.post("/runs", json={"test": "bdft", **short})
        detail = again.json()["detail"]
        assert again.status_code == 409 and "past the limit 0.050 m/s²" in detail, detail
        assert f"subject {SUBJECT['code']}: 1 seat test(s)" in detail
        assert f"today so far: A(8) {today['a8_m_s2']:.3f} m/s²" in detail
        assert len(op.get("/runs").json()) == n_runs  # nothing filed, nothing moved
    finally:
        server.stop()
