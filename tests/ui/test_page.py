"""The control-room page in a real browser: sign in, subjects, a run watched live to the end
with working downloads, an abort from the page, a viewer's disabled and refused actions, and a
dropped stream that comes back with a fresh snapshot."""

from __future__ import annotations

import json
import time

import pytest
import pyuff

from tests.service.test_api import wait_state

MCAP_MAGIC = b"\x89MCAP0\r\n"


def _add_subject(page, code: str) -> None:
    page.fill("#subject-code", code)
    page.fill("input[name=age_years]", "26")
    page.fill("input[name=mass_kg]", "53")
    page.fill("input[name=height_m]", "1.72")
    page.click("#subject-add")
    page.wait_for_selector(f"#subjects-table >> text={code}")
    page.wait_for_function(
        f"[...document.querySelectorAll('#start-subject option')].some(o => o.text === '{code}')")


def _start(page, code: str, test: str, averages: int, record_s: float) -> None:
    page.select_option("#start-test", test)
    page.select_option("#start-subject", label=code)
    page.fill("#start-averages", str(averages))
    page.fill("#start-record", str(record_s))
    page.click("#start")


def test_operator_runs_a_cd_test_and_watches_it_live(page_as, server, tmp_path):
    page = page_as("operator")
    _add_subject(page, "S01")
    page.wait_for_selector("#checklist-cd >> text=Shaker stinger attached")
    assert page.is_enabled("#start") and page.is_disabled("#abort")  # nothing runs yet
    _start(page, "S01", "cd", averages=8, record_s=5.0)
    page.wait_for_selector("#run-state.state-running", timeout=30_000)
    page.wait_for_function("document.getElementById('abort').disabled === false")
    assert page.is_disabled("#start")  # one run at a time
    seen = set()
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        n = page.get_attribute("#bode-panel", "data-averages")
        if n:
            seen.add(int(n))
        if page.query_selector("#run-state.state-done"):
            break
        time.sleep(0.05)
    page.wait_for_selector("#run-state.state-done", timeout=5_000)
    # the last estimate may be drawn just after the run's end shows (a virtual-time run is fast)
    page.wait_for_function("document.getElementById('bode-panel').dataset.averages === '8'",
                           timeout=10_000)
    seen.add(8)
    # the run is over: abort no longer applies, a new run may start
    page.wait_for_function("document.getElementById('start').disabled === false")
    assert page.is_disabled("#abort")
    page.screenshot(path=str(tmp_path / "run-done-1280.png"), full_page=True)
    assert page.inner_text("#run-averages") == "8/8"
    assert len(seen) >= 2, f"the Bode plot redrew for averages {seen} only"
    # the gain trace has every line of the band: 0.6 … 7.4 Hz at 0.2 Hz
    n_points = page.evaluate("window.BENCH.plots['bode-gain'].data[0].length")
    assert n_points == 35
    assert page.evaluate("window.BENCH.plots['bode-gain'].axes[1].label") == "gain (rad/(N m))"
    # downloads, fetched with the page's own session
    row = page.locator("#runs-table tr", has_text="CD").first
    mcap = page.request.get(server.url + row.locator("a.dl-mcap").get_attribute("href"))
    assert mcap.status == 200 and mcap.body()[:8] == MCAP_MAGIC
    frf = page.request.get(server.url + row.locator("a.dl-frf").get_attribute("href")).json()
    assert frf["n_averages"] == 8 and len(frf["freq_hz"]) == 35
    uff = page.request.get(server.url + row.locator("a.dl-uff").get_attribute("href"))
    (tmp_path / "run.uff").write_bytes(uff.body())
    ds = pyuff.UFF(str(tmp_path / "run.uff")).read_sets()
    assert ds["func_type"] == 4 and abs(ds["x"][0] - frf["freq_hz"][0]) < 1e-9
    assert abs(ds["data"][3].real - frf["hv"]["re"][3]) < 1e-9 * abs(frf["hv"]["re"][3]) + 1e-15
    # the per-run plot draws the final FRF
    row.locator("button.plot-run").click()
    page.wait_for_function("document.getElementById('bode-title').textContent.includes('final')")
    # from the first average to done, every event parsed and drawn: not one console error
    assert page.console_errors == []


def test_abort_from_the_page_turns_the_excitation_off(page_as, server, tmp_path):
    page = page_as("operator", 1920, 1080)
    _add_subject(page, "S02")
    before = max((r["id"] for r in server.client("viewer").get("/runs").json()), default=0)
    _start(page, "S02", "cd", averages=60, record_s=10.0)
    page.wait_for_function(  # the run just started, whatever ran before it
        f"document.getElementById('run-id')?.textContent.includes('#{before + 1}')")
    page.wait_for_selector("#run-averages", timeout=60_000)  # acquiring: the shaker drives
    assert "acquiring" in page.inner_text("#run-phase")
    page.screenshot(path=str(tmp_path / "acquiring-1920.png"), full_page=True)
    run_id = int(page.inner_text("#run-id").split("·")[0].strip("# "))
    page.click("#abort")
    page.wait_for_selector("#run-state.state-aborted", timeout=30_000)
    run = wait_state(server.client("operator"), run_id, {"aborted"})
    assert run["reason"] == "operator abort"
    assert [a["action"] for a in run["trail"]] == ["run_started", "run_aborted"]
    rig = server.client("viewer").get("/rig").json()
    assert rig["shaker"]["state"] == "disabled" and not rig["busy"]


def test_a_viewer_sees_everything_and_can_do_nothing(page_as, server):
    page = page_as("viewer")
    for button in ("#start", "#subject-add", "#abort"):
        assert page.is_disabled(button), button
    assert "viewer" in page.inner_text("#who")
    page.wait_for_selector("#runs-table")
    # the server refuses regardless of the page
    r = page.request.post(server.url + "/ui/subjects", headers={"HX-Request": "true"},
                          form={"code": "V1", "sex": "male", "age_years": "30",
                                "mass_kg": "70", "height_m": "1.8"})
    assert r.status == 403 and "viewer" in r.json()["detail"]
    r = page.request.post(server.url + "/ui/runs", headers={"HX-Request": "true"},
                          form={"test": "cd", "subject_id": "1", "averages": "2",
                                "record_s": "2"})
    assert r.status == 403


def test_a_dropped_stream_shows_a_banner_and_comes_back_with_a_snapshot(page_as, server):
    page = page_as("operator")
    page.wait_for_function("document.body.dataset.stream === 'up'")
    page.evaluate("document.getElementById('rig-clock').dataset.stale = '1'")
    server.manager.hub.drop_all()
    page.wait_for_selector("#conn-banner:not([hidden])", timeout=10_000)
    page.wait_for_selector("#conn-banner[hidden]", state="attached", timeout=15_000)
    # the snapshot re-rendered the rig panel: the marked element is gone
    page.wait_for_function("!document.querySelector('#rig-clock[data-stale]')")
    assert json.loads(page.evaluate("JSON.stringify(document.body.dataset)"))["stream"] == "up"


def test_a_random_odd_multisine_run_with_precision_from_the_form(page_as, server):
    page = page_as("operator")
    _add_subject(page, "S03")
    page.select_option("#start-test", "b2fol")
    page.select_option("#start-subject", label="S03")
    page.fill("#start-averages", "12")
    page.select_option("#start-signal", "random-odd")
    page.fill("#start-precision", "1.0")
    page.select_option("#start-task", "position")
    page.click("#start")
    page.wait_for_selector("#run-state.state-done", timeout=60_000)
    # the runs table follows the run's end on the stream: wait for its result cell
    page.wait_for_selector("#runs-table tr:has-text('B2FOL') td.run-result:has-text('periodic')",
                           timeout=10_000)
    row = page.locator("#runs-table tr", has_text="B2FOL").first
    result = row.locator("td.run-result").inner_text()
    averages = int(result.split(", ")[1].split()[0])
    assert result.startswith("periodic, ") and 6 <= averages < 12 and "crest 1." in result, result
    assert "distortion" in result and "precision: every line within ±1 dB" in result, result
    assert row.locator("td.run-task").inner_text() == "position"
    # the seat moved: the subject's exposure today is on the page, as the catalog has it
    sid = [s["id"] for s in page.request.get(server.url + "/subjects").json()
           if s["code"] == "S03"][0]
    today = page.request.get(server.url + f"/subjects/{sid}/exposure").json()
    assert today["runs"] == 1 and today["a8_m_s2"] > 0
    cell = page.locator(f"#subjects-table td.subject-exposure[data-subject='{sid}']")
    cell.wait_for(timeout=10_000)
    assert cell.inner_text().strip() == f"{today['a8_m_s2']:.3f} / 0.50", cell.inner_text()
    assert cell.get_attribute("data-runs") == "1"
    frf = page.request.get(server.url + row.locator("a.dl-frf").get_attribute("href")).json()
    assert frf["estimator"] == "periodic" and len(frf["freq_hz"]) == 27


def test_the_combined_run_shows_both_controls_and_both_frfs(page_as, server, tmp_path):
    page = page_as("operator")
    _add_subject(page, "S04")
    before = max((r["id"] for r in server.client("viewer").get("/runs").json()), default=0)
    page.select_option("#start-signal", "multisine")  # the combined test is periodic only
    _start(page, "S04", "fdbt", averages=2, record_s=5.0)
    page.wait_for_function(  # this run, whatever ran before it
        f"document.getElementById('run-id')?.textContent.includes('#{before + 1}')")
    page.wait_for_selector("#run-state.state-done", timeout=90_000)
    # one control plot per excited part, each titled with its channel (in virtual time the
    # run outpaces the page: its last frames may be drawn after the run has ended)
    titles_js = ("['control-plot', 'control-plot-1'].map(id => window.BENCH.plots[id] ? "
                 "window.BENCH.plots[id].root.querySelector('.u-title').textContent : '')")
    page.wait_for_function(f"(t => t[0].includes('stinger_force') && t[1].includes('seat_accel')"
                           f")({titles_js})", timeout=60_000)
    titles = page.evaluate(titles_js)
    assert all(t.startswith("frame ") for t in titles), titles
    page.wait_for_selector("#runs-table tr:has-text('FDBT') button.plot-run[data-frf=h_bdft]",
                           timeout=60_000)  # a page on a busy machine catches up late
    page.screenshot(path=str(tmp_path / "fdbt-done.png"), full_page=True)
    row = page.locator("#runs-table tr", has_text="FDBT").first
    for name, pair in (("h_fdft", "theta_cd / stinger_torque"),
                       ("h_bdft", "theta_cd / seat_accel")):
        row.locator(f"button.plot-run[data-frf={name}]").click()
        page.wait_for_function(f"document.getElementById('bode-title').textContent"
                               f".includes('{name}): {pair}')")
    title = page.evaluate("document.getElementById('bode-title').textContent")
    assert "17 of 35 lines between its actuator's (spline of 1/H)" in title, title
    page.screenshot(path=str(tmp_path / "fdbt-h_bdft.png"), full_page=True)
    n_lines = page.evaluate("window.BENCH.plots['bode-gain'].data[0].length")
    frf = page.request.get(server.url + row.locator("a.dl-frf-h_bdft").get_attribute("href"))
    doc = frf.json()
    assert doc["name"] == "h_bdft" and doc["estimator"] == "mimo-interleaved"
    assert n_lines == len(doc["freq_hz"]) == 35  # 0.6 … 7.4 Hz at 0.2 Hz: the seat's FRF drawn


def test_a_lever_prediction_is_listed_and_drawn_like_a_run(page_as, server, tmp_path):
    op = server.client("operator")
    sid = op.post("/subjects", json={"code": "P09", "sex": "male", "age_years": 40,
                                     "mass_kg": 80, "height_m": 1.80}).json()["id"]
    ids = {}
    for test in ("fdft", "bdft"):
        ids[test] = op.post("/runs", json={"test": test, "subject_id": sid, "averages": 3,
                                           "record_s": 10.0}).json()["id"]
        assert wait_state(op, ids[test], {"done", "aborted", "failed"})["state"] == "done"
    r = op.post("/predictions", json={"bdft_run": ids["bdft"], "fdft_run": ids["fdft"],
                                      "mc_draws": 200, "change": {
                                          "kind": "deltas", "d_inertia_kgm2": 0.2}})
    assert r.status_code == 201, r.text
    pid = r.json()["id"]
    page = page_as("viewer")  # reading and plotting need no operator
    page.wait_for_selector(f"#prediction-row-{pid}", timeout=15_000)
    assert "d_inertia_kgm2 +0.2" in page.inner_text(f"#prediction-row-{pid}")
    page.click(f"#prediction-row-{pid} button.plot-prediction")
    page.wait_for_function(
        "document.getElementById('bode-title').textContent.startsWith('prediction')")
    assert page.evaluate("window.BENCH.plots['bode-gain'].data[0].length") == 71
    page.screenshot(path=str(tmp_path / "prediction-1280.png"), full_page=True)
    assert page.console_errors == []


def test_the_rig_panel_shows_the_six_axes_and_the_legs_against_their_stroke(page_as, server,
                                                                             tmp_path):
    """The platform parked and level: the pose in six axes and each leg's length, as a bar
    against its stroke, equal to the ICD's joint table worked out here; node 8 listed."""
    import math

    page = page_as("viewer")
    page.wait_for_selector("#leg-6", timeout=20_000)
    pose = page.inner_text("#rig-pose")
    assert "heave -200.0 mm" in pose and "pitch +0.0 °" in pose, pose
    base = [(0.7825, -0.1663), (0.7825, 0.1663), (-0.2472, 0.7608), (-0.5353, 0.5945),
            (-0.5353, -0.5945), (-0.2472, -0.7608)]
    top = [(0.3680, -0.4087), (0.3680, 0.4087), (0.1700, 0.5231), (-0.5380, 0.1144),
           (-0.5380, -0.1144), (0.1700, -0.5231)]
    for i, ((bx, by), (px, py)) in enumerate(zip(base, top), start=1):
        meter = page.locator(f"#leg-{i}")
        value = float(meter.get_attribute("value"))
        assert value == pytest.approx(math.dist((px, py, 0.20), (bx, by, 0.80)), abs=1e-6)
        assert float(meter.get_attribute("min")) == 0.733
        assert float(meter.get_attribute("max")) == 1.133
    assert page.locator("#rig >> text=seat imu").count() == 1
    page.screenshot(path=str(tmp_path / "rig-six-axes.png"), full_page=True)
    assert page.console_errors == []


def test_a_run_in_two_axes_shows_each_axis_and_sway_as_a_noise_floor(page_as, server, tmp_path):
    """BDFT in heave and sway from the form: one plot button per axis, heave drawn as an FRF,
    sway (which does not reach the lever, science.md §9) as a noise floor."""
    page = page_as("operator")
    _add_subject(page, "S06")
    before = max((r["id"] for r in server.client("viewer").get("/runs").json()), default=0)
    page.fill("#start-axes", "heave,sway")
    page.select_option("#start-signal", "multisine")  # several axes: multisines only
    _start(page, "S06", "bdft", averages=3, record_s=10.0)
    page.wait_for_function(
        f"document.getElementById('run-id')?.textContent.includes('#{before + 1}')")
    page.wait_for_selector("#run-state.state-done", timeout=90_000)
    row = page.locator(f"#run-row-{before + 1}")
    row.locator("button.plot-run[data-frf=h_bdft_sway]").wait_for(timeout=60_000)
    assert "BDFT · heave + sway" in row.locator(".run-test").inner_text()
    row.locator("button.plot-run[data-frf=h_bdft_heave]").click()
    page.wait_for_function("document.getElementById('bode-panel').dataset.noiseFloor === 'false'")
    title = page.evaluate("document.getElementById('bode-title').textContent")
    assert "h_bdft_heave): theta_cd / seat_accel" in title and "its axis's" in title, title
    row.locator("button.plot-run[data-frf=h_bdft_sway]").click()
    page.wait_for_function("document.getElementById('bode-panel').dataset.noiseFloor === 'true'")
    title = page.evaluate("document.getElementById('bode-title').textContent")
    assert "h_bdft_sway): theta_cd / imu_fy" in title and "noise floor" in title, title
    page.screenshot(path=str(tmp_path / "two-axes-sway-floor.png"), full_page=True)
    assert page.console_errors == []
