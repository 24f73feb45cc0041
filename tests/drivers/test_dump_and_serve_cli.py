"""``bench rig dump`` against a running simulated rig, and ``bench serve``'s configuration."""

from __future__ import annotations

from pathlib import Path

import pytest
import uvicorn
from typer.testing import CliRunner

import bench.service.api as api
import icd
from bench.cli import app
from bench.session import free_loopback_port
from drivers.dump import describe_frame, parse_ids
from sim_hw.model.linear import PhysicalSetup
from sim_hw.pacing import EmbeddedSimRig


def test_rig_dump_decodes_the_bus_and_the_platform_link():
    port = free_loopback_port()
    with EmbeddedSimRig(channel="dump-rig", mavlink_port=port, mode="realtime",
                        setup=PhysicalSetup.for_test("b2fol")):
        r = CliRunner().invoke(app, ["rig", "dump", "--can", "virtual://dump-rig", "--mavlink",
                                     f"udpout:127.0.0.1:{port}", "--seconds", "1.5"])
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert any("CLOCK" in ln and "fs=512 Hz hub running" in ln for ln in lines)
    assert any("SAFETY" in ln and "lever locked" in ln and "grip contact" in ln for ln in lines)
    enc = next(ln for ln in lines if "ENC_DATA" in ln)
    assert "lever_angle [+0.38" in enc and enc.endswith("rad")  # θ0 = 22° = 0.384 rad
    assert any("MAV 1/1 HEARTBEAT" in ln and "state=parked" in ln for ln in lines)


def test_rig_dump_filters_ids_and_says_when_nothing_arrives():
    r = CliRunner().invoke(app, ["rig", "dump", "--can", "virtual://nobody-here",
                                 "--seconds", "0.2"])
    assert r.exit_code == 1 and "no CAN frame arrived on virtual://nobody-here" in r.output
    assert parse_ids("clock,0x100, STATUS_HUB") == {icd.CLOCK, icd.ENC_DATA, icd.STATUS_BASE + 6}
    with pytest.raises(ValueError, match="'0xZZ' is neither a frame name"):
        parse_ids("0xZZ")
    assert "MALFORMED: 3 bytes" in describe_frame(icd.ENC_DATA, b"\x00\x01\x02")
    assert "k_until=1234" in describe_frame(icd.SIM_GRANT, icd.encode_grant(1234))


@pytest.fixture
def served(monkeypatch):
    """``bench serve`` up to the point it would start uvicorn: the configuration it uses."""
    seen = {}
    monkeypatch.setattr(api, "create_app", lambda cfg: seen.setdefault("cfg", cfg))
    monkeypatch.setattr(uvicorn, "run", lambda app_, host, port, **kw: seen.update(
        host=host, port=port))
    return seen


def test_serve_keeps_the_service_files_values(served, tmp_path):
    f = tmp_path / "service.toml"
    f.write_text('[service]\nhost = "127.0.0.2"\nport = 8123\ndata_dir = "/srv/d"\n'
                 'tokens_file = "/etc/t.json"\nsim = "realtime"\n')
    r = CliRunner().invoke(app, ["serve", "--service-config", str(f)])
    assert r.exit_code == 0, r.output
    cfg = served["cfg"]
    assert (served["host"], served["port"]) == ("127.0.0.2", 8123)
    assert (cfg.data_dir, cfg.tokens_file, cfg.sim) == (Path("/srv/d"), Path("/etc/t.json"),
                                                        "realtime")


def test_serve_options_win_over_the_file(served, tmp_path):
    f = tmp_path / "service.toml"
    f.write_text('[service]\nhost = "127.0.0.2"\nport = 8123\ndata_dir = "/srv/d"\n')
    r = CliRunner().invoke(app, ["serve", "--service-config", str(f), "--port", "9001",
                                 "--data", str(tmp_path / "d"), "--tokens", "t.json"])
    assert r.exit_code == 0, r.output
    cfg = served["cfg"]
    assert (served["host"], served["port"]) == ("127.0.0.2", 9001)
    assert (cfg.data_dir, cfg.tokens_file) == (tmp_path / "d", Path("t.json"))
    r = CliRunner().invoke(app, ["serve", "--service-config", str(f), "--sim", "slow"])
    assert r.exit_code == 2 and "sim" in r.output
