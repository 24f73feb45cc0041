"""The pilot's display: lidia's rpctask datagrams decoded by ``struct`` against the recording
they were made from, the display samples' times, bad addresses, and a display that is lost
(UDP refused, no page) counted without stopping the run."""

from __future__ import annotations

import json
import re
import socket
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from analysis.lever import LeverParams
from bench.cli import app
from bench.session import free_loopback_port, open_session
from drivers.config import PilotDisplayConfig
import icd
from analysis.pilot_model import PilotTask
from drivers import rpctask
from drivers.can_layer import DATA_IDS, DataFrames
from drivers.rpctask import RPCTASK_FIELDS, UdpDisplay, parse_udp_url, rpctask_datagrams
from icd.calibration import Calibration
from protocols.definition import load_definition
from protocols.pilot_display import PILOT_INSTRUCTIONS, PilotDisplay, PilotPhase
from protocols.recording import read_channel
from protocols.runner import TestRunner
from tests.conftest import short_frames

FS = 512


class Listener:
    """A UDP display on 127.0.0.1 that keeps every datagram (a thread; stops itself)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.port = self.sock.getsockname()[1]
        self.datagrams: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.datagrams.append(self.sock.recv(2048))
            except socket.timeout:
                continue

    def close(self) -> list[bytes]:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sock.close()
        return self.datagrams


def _flat(output: str) -> str:
    """A command's output without rich's panel borders and line breaks."""
    return " ".join(re.sub("[│╭╮╰╯─]", " ", output).split())


def _shown(recording: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The recording's /pilot_display: each display sample's index and what it showed."""
    ks, cols = [], {c: [] for c in ("collective", "target", "low", "up")}
    with open(recording, "rb") as f:
        for _, _, msg in make_reader(f).iter_messages(topics=["/pilot_display"]):
            doc = json.loads(msg.data)
            ks += doc["k"]
            for c in cols:
                cols[c] += doc[c]
    return np.array(ks), {c: np.array(v) for c, v in cols.items()}


class _Layer:
    """What a display needs of a CAN layer: a tap, fed by the test."""

    def add_data_tap(self, tap) -> None:
        self.tap = tap

    def remove_data_tap(self, tap) -> None:
        pass


class _Recorder:
    """What a display needs of a run's recorder: its messages, kept."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, int, dict]] = []

    def write(self, topic: str, k: int, doc: dict) -> None:
        self.messages.append((topic, k, doc))


@pytest.mark.parametrize("batch_s", [0.0, 0.5])
def test_display_samples_are_the_latest_sample_of_each_fiftieth_of_a_second(batch_s):
    """Encoder frames (three samples each, among other streams' frames) in batches of random
    length, one frame lost: a display sample at every ⌊n·512/50⌋ that arrived, with that
    sample's angle, whether made as filed or in half-second batches."""
    layer, cal = _Layer(), Calibration()
    display = PilotDisplay(layer, cal, LeverParams(), PilotDisplayConfig(), FS,
                           batch_s=batch_s)
    recorder = _Recorder()
    display.begin_run("r", load_definition("bdft"), PilotTask.POSITION, recorder=recorder)
    n_frames = 20 * FS // 3
    k = 3 * np.arange(n_frames)
    counts = (1000 * np.sin(np.arange(3 * n_frames) / 50)).astype(np.int16).reshape(-1, 3)
    lost = 1234
    keep = np.arange(n_frames) != lost
    enc = DATA_IDS.index(icd.ENC_DATA)
    rng = np.random.default_rng(0)
    start = 0
    kept = np.flatnonzero(keep)
    while start < kept.size:
        stop = start + int(rng.integers(1, 40))
        idx = kept[start:stop]
        other = np.full(idx.size, DATA_IDS.index(icd.FORCE_DATA))
        layer.tap(DataFrames(np.concatenate([np.full(idx.size, enc), other]),
                             np.concatenate([k[idx], k[idx]]),
                             np.concatenate([counts[idx], 0 * counts[idx]])))
        start = stop
    display.end_run()
    ks = [k for _, _, doc in recorder.messages for k in doc["k"]]
    coll = np.array([c for _, _, doc in recorder.messages for c in doc["collective"]])
    assert {topic for topic, _, _ in recorder.messages} == {"/pilot_display"}
    want = [n * FS // 50 for n in range(20 * 50) if n * FS // 50 < 3 * n_frames]
    want = [t for t in want if t // 3 != lost]
    assert ks == want
    angle = np.degrees(counts.ravel()[want] * cal.angle_rad_per_count)
    np.testing.assert_allclose(coll, angle / 44.0, rtol=1e-12)


def test_rpctask_datagram_is_lidias_fourteen_big_endian_doubles():
    payload = rpctask_datagrams([0.25, 0.75], 0.5, 0.45, 0.55)
    datagrams = [payload[:112], payload[112:]]
    assert len(payload) == 224
    fields = dict(zip(RPCTASK_FIELDS, struct.unpack(">14d", datagrams[1])))
    assert fields == {"pitch_ctrl": 0.5, "roll_ctrl": 0.5, "pwr_ctrl": 0.75,
                      "pitch_target": 0.5, "roll_target": 0.5, "pwr_target": 0.5,
                      "cyc_ftr": 0.0, "coll_ftr": 0.0, "up_bdr_cyc": 1.0, "low_bdr_cyc": 0.0,
                      "right_bdr_cyc": 1.0, "left_bdr_cyc": 0.0, "up_bdr_coll": 0.55,
                      "low_bdr_coll": 0.45}
    # lidia's rpctask reads the first eight with unpack_from(">8d") and the borders at 64
    assert struct.unpack_from(">6d", datagrams[0], 64)[4:] == (0.55, 0.45)


@pytest.mark.parametrize("sendmmsg", [True, False])
def test_udp_display_sends_every_datagram_whole(sendmmsg, monkeypatch):
    if not sendmmsg:
        monkeypatch.setattr(rpctask, "_SENDMMSG", None)
    listener = Listener()
    display = UdpDisplay(f"udp://127.0.0.1:{listener.port}")
    payload = rpctask_datagrams(np.linspace(0, 1, 150), 0.5, 0.4, 0.6)  # > one batch
    assert display.send(payload)
    time.sleep(0.2)
    got = listener.close()
    display.close()
    assert display.sent == 150 and b"".join(got) == payload


@pytest.mark.parametrize(("url", "why"), [
    ("udp://127.0.0.1", "port must be 1–65535"),
    ("udp://127.0.0.1:0", "port must be 1–65535"),
    ("udp://127.0.0.1:70000", "out of range"),
    ("udp://127.0.0.1:abc", "Port could not be cast"),
    ("tcp://127.0.0.1:5004", "scheme must be udp"),
    ("udp://:5004", "host is missing"),
    ("udp://127.0.0.1:5004/x", "nothing after it"),
])
def test_a_malformed_display_address_is_refused_naming_it(url, why):
    with pytest.raises(ValueError, match=why) as exc:
        parse_udp_url(url)
    assert repr(url) in str(exc.value)
    with pytest.raises(ValueError, match=why):
        PilotDisplayConfig(udp=url)
    assert parse_udp_url("127.0.0.1:5004") == ("127.0.0.1", 5004)


def test_the_lever_travel_holds_the_reference_angle():
    assert LeverParams().travel_range_deg == (0.0, 44.0)  # the paper's lever
    assert LeverParams().travel_fraction(22.0) == 0.5
    assert LeverParams(theta0_deg=10.0).travel_range_deg == (-12.0, 32.0)
    assert LeverParams(travel_deg=(10.0, 50.0)).travel_fraction(20.0) == 0.25
    with pytest.raises(ValueError, match="travel_deg 25–44° must hold the reference angle"):
        LeverParams(travel_deg=(25.0, 44.0))


def test_bench_run_streams_the_lever_to_a_lidia_display(tmp_path):
    """Realism off, BDFT in the position task with --pilot-display: every datagram decodes
    to the recorded lever at its display sample, the mark at θ0 and the task's ±1° band,
    50 per second of rig time."""
    listener = Listener()
    out = tmp_path / "run"
    result = CliRunner().invoke(app, [
        "run", "bdft", "--task", "position", "--averages", "2", "--record-s", "5",
        "--sim-transport", "thread", "--pilot-display", f"udp://127.0.0.1:{listener.port}",
        "--out", str(out)])
    datagrams = listener.close()
    assert result.exit_code == 0, result.output
    recording = next(out.glob("*.mcap"))
    ks, shown = _shown(recording)
    rows = np.array([struct.unpack(">14d", d) for d in datagrams])
    # the run's datagrams are the ones it recorded, in order (the listener may also hold
    # the session's before the run)
    start = len(rows) - ks.size
    assert start >= 0 and np.array_equal(rows[start:, 2], shown["collective"])
    run_rows = rows[start:]
    k0, theta_cd = read_channel(recording, "theta_cd")
    theta0, (lo, hi) = 22.0, (0.0, 44.0)
    inside = (ks >= k0) & (ks < k0 + theta_cd.size)
    assert inside.mean() > 0.95  # the display runs from the run's first samples to its last
    expected = (theta0 + np.degrees(theta_cd[ks[inside] - k0]) - lo) / (hi - lo)
    assert np.max(np.abs(run_rows[inside, 2] - expected)) < 0.002
    assert np.ptp(run_rows[:, 2]) > 0.01  # the seat moves the lever, and the display shows it
    np.testing.assert_array_equal(run_rows[:, 5], 0.5)  # the mark: θ0 is half the travel
    np.testing.assert_allclose(run_rows[:, 13], (theta0 - 1.0) / 44.0, rtol=1e-12)
    np.testing.assert_allclose(run_rows[:, 12], (theta0 + 1.0) / 44.0, rtol=1e-12)
    np.testing.assert_array_equal(run_rows[:, [0, 1, 3, 4]], 0.5)  # no cyclic: centred
    rig_s = (ks[-1] - ks[0]) / FS
    assert ks.size / rig_s >= 49.0 and set(np.diff(ks)) <= {10, 11}


def test_a_malformed_display_is_refused_before_anything_moves(tmp_path):
    result = CliRunner().invoke(app, ["run", "bdft", "--pilot-display", "udp://127.0.0.1:0",
                                      "--sim-transport", "thread", "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert "--pilot-display" in _flat(result.output) and "udp://127.0.0.1:0" in result.output
    assert not list(tmp_path.glob("*.mcap"))


@pytest.mark.parametrize("command", [
    ["campaign"], ["study", "session", "study.toml", "--subject", "S1", "--session", "1",
                   "--out", "study"]])
def test_every_command_that_moves_a_seat_refuses_a_malformed_display(command, tmp_path):
    result = CliRunner().invoke(app, [*command, "--pilot-display", "udp://127.0.0.1"])
    assert result.exit_code == 2, result.output
    said = _flat(result.output)
    assert "--pilot-display" in said and "'udp://127.0.0.1': the port must be 1–65535" in said


def test_an_aborted_run_tells_the_pilot_to_let_go(tmp_path):
    with open_session(sim="fast") as session:
        display = session.open_display()
        abort = threading.Event()

        def abort_when_acquiring(e: dict) -> None:
            if e.get("state") == "acquiring":
                abort.set()

        runner = TestRunner(session.rig, session.operator, tmp_path,
                            on_event=abort_when_acquiring, abort_event=abort, display=display)
        d = short_frames(load_definition("bdft")).with_acquisition(averages=4)
        result = runner.run(d, {}, "aborted", task="position")
        _, view = display.view()
    assert result.state == "aborted"
    assert view["phase"] == "aborted" and view["instruction"] == "Let go of the grip"


def _bdft_run(tmp_path: Path, **display) -> tuple:
    """A short BDFT run (position task) on the virtual-time rig holding a display."""
    with open_session(sim="fast") as session:
        notices: list[str] = []
        events: list[dict] = []
        display = session.open_display(notify=notices.append, **display)
        runner = TestRunner(session.rig, session.operator, tmp_path, on_event=events.append,
                            display=display)
        d = short_frames(load_definition("bdft")).with_acquisition(averages=2)
        result = runner.run(d, {}, "bdft-display", task="position")
        return result, notices, events, display


def test_a_refused_udp_display_is_said_once_and_counted_and_the_run_goes_on(tmp_path):
    port = free_loopback_port()  # nobody listens there: the kernel answers ICMP unreachable
    result, notices, events, display = _bdft_run(tmp_path, udp=f"udp://127.0.0.1:{port}")
    assert result.state == "done", result.reason
    assert len(notices) == 1 and "refuses the datagrams" in notices[0]
    assert [e["type"] for e in events].count("display") == 1
    lost = result.context["display_lost_s"]
    run_s = (result.k_excitation_off or 0) / FS
    assert 0.5 * run_s < lost <= run_s + 2.0, (lost, run_s)  # refused all along
    frf = json.loads(result.frf_paths["h_bdft"].read_text())
    assert frf["run"]["context"]["display_lost_s"] == lost
    assert display.udp.refused > 0


def test_no_page_while_a_pilot_test_acquires_counts_as_lost(tmp_path):
    """Where the page is the pilot's display, acquiring with none open (here: for 10 ms of
    wall time) counts the acquisition's rig seconds as lost, said once; with a page open,
    nothing is lost."""
    with open_session(sim="fast") as session:
        cfg = session.rig.config
        said: list[str] = []
        session.display = PilotDisplay(session.rig.layer, cfg.calibration, cfg.lever,
                                       PilotDisplayConfig(page_timeout_s=0.01), cfg.fs_hz,
                                       page_required=True, notify=said.append)
        runner = TestRunner(session.rig, session.operator, tmp_path, display=session.display)
        d = short_frames(load_definition("bdft")).with_acquisition(averages=2)
        time.sleep(0.05)  # the display has had no page for longer than its timeout
        unseen = runner.run(d, {}, "no-page", task="relax")
        with session.display.page_client():
            seen = runner.run(d, {}, "with-page", task="relax")
    acquired_s = 2 * 5.0
    assert unseen.state == "done" and seen.state == "done"
    assert acquired_s - 0.5 <= unseen.context["display_lost_s"] <= acquired_s + 0.5
    assert len(said) == 1 and "no /pilot page open" in said[0]
    assert seen.context["display_lost_s"] == 0.0


def test_the_cue_follows_the_run_and_says_the_task(tmp_path):
    with open_session(sim="fast") as session:
        display = session.open_display()
        phases: list[str] = []
        instructions: set[str] = set()
        progress: list[tuple[float, float]] = []

        def watch(e: dict) -> None:
            _, view = display.view()
            if view is not None and (not phases or phases[-1] != view["phase"]):
                phases.append(view["phase"])
            if view is not None:
                instructions.add(view["instruction"])
                if view["phase"] == "acquiring" and view["progress"] is not None:
                    progress.append((view["progress"], view["rig_s_left"]))

        runner = TestRunner(session.rig, session.operator, tmp_path, on_event=watch,
                            display=display)
        d = short_frames(load_definition("b2fol")).with_acquisition(averages=2)
        result = runner.run(d, {}, "b2fol-cue", task="force")
        assert result.state == "done", result.reason
        _, final = display.view()
    assert phases[-1] == PilotPhase.DONE and final["phase"] == "done"
    assert [p for p in phases if p in ("ramping", "acquiring", "done")] == \
        ["ramping", "acquiring", "done"]
    assert PILOT_INSTRUCTIONS["force"] in instructions
    assert "Let go of the grip" in instructions  # the tare, and the end
    assert final["band_deg"] is None and final["target_deg"] == 22.0  # force: no band
    # acquiring: the share done grows to the end of the 2 × 5 s of records, the time left
    # falls with it
    done, left = np.array(progress).T
    assert np.all(np.diff(done) >= 0) and done[-1] > 0.8 and done[0] < 0.2
    np.testing.assert_allclose(done * 10.0 + left, 10.0, atol=1e-9)
