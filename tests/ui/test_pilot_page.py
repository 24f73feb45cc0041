"""The pilot's page in a real browser on the real-time simulated rig, through a BDFT run: the
marker follows the recorded lever, the phases and the instruction follow the run, and a
sample reaches the page within the latency bound (measured from the sample's rig time)."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from protocols.pilot_display import LET_GO, PILOT_INSTRUCTIONS
from protocols.recording import read_channel
from tests.service.conftest import LiveServer
from tests.service.test_api import wait_state
from tests.ui.conftest import watched_page

#: the page's scale: ±5° about θ0 over the SVG's 1000 units, a 20-unit marker
_SCALE_DEG, _H, _MARKER_H = 5.0, 1000.0, 20.0


@pytest.fixture(scope="module")
def realtime_server(tmp_path_factory):
    s = LiveServer(tmp_path_factory.mktemp("pilot"), sim="realtime").start()
    yield s
    s.stop()


def _sign_in(browser, server, role: str):
    ctx = browser.new_context(viewport={"width": 1920, "height": 1080})
    page = watched_page(ctx)
    page.goto(server.url + "/pilot")
    page.fill("input[name=token]", server.tokens[role])
    page.click("text=Show")
    page.wait_for_function("window.PILOT && window.PILOT.last !== null", timeout=20_000)
    return ctx, page


def test_a_display_token_shows_the_pilot_page_and_nothing_else(browser, realtime_server):
    server = realtime_server
    store = server.app.state.tokens
    token = store.add("display", "cockpit monitor")
    ctx = browser.new_context()
    page = ctx.new_page()
    page.goto(server.url + "/")  # the control room's sign-in
    page.fill("input[name=token]", token)
    page.click("text=Sign in")
    page.wait_for_url("**/pilot")  # a display token is sent to the pilot's page
    page.wait_for_function("window.PILOT && window.PILOT.last !== null", timeout=20_000)
    assert page.request.get(server.url + "/runs").status == 403
    assert page.request.get(server.url + "/ui/stream").status == 403
    ctx.close()


def test_the_pilot_page_follows_a_bdft_run(browser, realtime_server, tmp_path):
    server = realtime_server
    ctx, page = _sign_in(browser, server, "viewer")
    op = server.client("operator")
    sid = op.post("/subjects", json={"code": "P1", "sex": "female", "age_years": 26,
                                     "mass_kg": 53, "height_m": 1.72}).json()["id"]
    # kiosk: nothing to scroll, the words readable from 1 m (≥ 48 px)
    assert page.evaluate("document.scrollingElement.scrollHeight <= window.innerHeight")
    for part in ("#instruction", "#phase", "#readout"):
        size = page.evaluate(f"parseFloat(getComputedStyle(document.querySelector('{part}'))"
                             ".fontSize)")
        assert size >= 48, (part, size)
    assert page.inner_text("#instruction") == ""  # no run: the lever alone
    assert page.evaluate("document.getElementById('target').getAttribute('visibility')") \
        == "hidden"
    run_id = op.post("/runs", json={"test": "bdft", "subject_id": sid, "averages": 2,
                                    "record_s": 2.0, "task": "position"}).json()["id"]
    seen: dict[str, str] = {}
    deadline = time.monotonic() + 150
    while time.monotonic() < deadline:
        phase = page.evaluate("window.PILOT.last.phase")
        if phase not in seen:
            seen[phase] = page.inner_text("#instruction")
            page.screenshot(path=str(tmp_path / f"pilot-{phase}.png"))
        if phase == "acquiring":  # the marker is where the last event says, on the scale
            drawn = page.evaluate("[window.PILOT.last.angle_deg, window.PILOT.last.theta0_deg,"
                                  " +document.getElementById('marker').getAttribute('y')]")
            angle, theta0, y = drawn
            expected = min(_H, max(0.0, _H / 2 - (angle - theta0) / _SCALE_DEG * _H / 2))
            assert y == pytest.approx(expected - _MARKER_H / 2, abs=1e-6)
        if phase in ("done", "aborted"):
            break
        time.sleep(0.2)
    run = wait_state(op, run_id, {"done"})
    phases = page.evaluate("window.PILOT.phases")
    assert [p for p in phases if p in ("ramping", "acquiring", "done")] == \
        ["ramping", "acquiring", "done"], phases
    assert seen["acquiring"] == PILOT_INSTRUCTIONS["position"]
    assert seen["done"] == LET_GO
    trace = np.array(page.evaluate("window.PILOT.trace"))  # k, t_rig_s, arrival (ms), angle
    # the marker follows the recorded lever: each event's angle is the recording's θ0 + θ_cd
    k0, theta_cd = read_channel(server.manager.catalog.run(run_id).recording, "theta_cd")
    k = trace[:, 0].astype(int)
    inside = (k >= k0) & (k < k0 + theta_cd.size)
    assert inside.sum() > 500
    recorded = 22.0 + np.degrees(theta_cd[k[inside] - k0])
    np.testing.assert_allclose(trace[inside, 3], recorded, atol=1e-6)
    assert np.ptp(recorded) > 0.05  # the seat moved the lever, and the marker with it
    # ≥ 30 updates a second, and the latency from the sample on the rig to the page
    rate_hz = (inside.sum() - 1) / ((trace[inside, 2][-1] - trace[inside, 2][0]) / 1000)
    runner = server.manager.session.sim.runner
    latency_ms = trace[:, 2] - 1000 * np.array([runner.sample_time_s(int(kk)) for kk in k])
    p50, p95 = np.percentile(latency_ms, [50, 95])
    print(f"pilot page: {rate_hz:.1f} updates/s, latency p50 {p50:.1f} ms, p95 {p95:.1f} ms, "
          f"max {latency_ms.max():.1f} ms over {k.size} events; load {os.getloadavg()}")
    assert rate_hz >= 30.0
    assert 0.0 <= p50 and p95 <= 250.0
    assert page.console_errors == []
    ctx.close()
