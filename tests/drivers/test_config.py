"""Rig configuration files: the example loads; bad files name the key and the reason."""

from __future__ import annotations

from pathlib import Path

import pytest

from drivers.config import RigConfig, RigConfigError, load_lever, load_rig_config
from drivers.transport import open_can

EXAMPLE = Path(__file__).parents[2] / "deploy" / "rig.example.toml"


def test_example_configuration_loads_with_icd_defaults():
    cfg = load_rig_config(EXAMPLE)
    assert cfg.can == "socketcan://can0"
    assert cfg.calibration.angle_rad_per_count == 2e-5
    assert cfg.calibration.grip_c[2, 2] == 0.04
    assert cfg.limits.heave_m <= 0.15


@pytest.mark.parametrize("load, body, match", [(load_rig_config, *case) for case in [
    ("[rig]\ncan = 'udp_multicast://x'\n", r"can: .*scheme"),
    ("[rig]\ncan = 'socketcand://127.0.0.1/can0'\n", r"can: .*HOST:PORT/CHANNEL"),
    ("[rig.limits]\ndrive_v = -1\n", r"limits\.drive_v: -1 is not allowed: Input should be greater than 0"),
    ("[rig.limits]\nheave_m = 0.5\n", r"limits\.heave_m: 0\.5 is not allowed: Input should be less than or equal"),
    ("[rig.calibration]\ngrip_matrix = [[1.0]]\n", r"calibration\.grip_matrix"),
    ("[rig]\ncolour = 'red'\n", r"colour: 'red' is not allowed: Extra inputs are not permitted"),
    ("[rig\n", r"not valid TOML"),
    ("[rig]\nmavlink = 'serial:/dev/ttyS0'\n", r"mavlink: .*udpout"),
    ("[rig.virtual_time]\nstep_s = 0.25\n", r"virtual_time\.step_s: 0\.25 is not allowed: Input should be less than 0\.25"),
]] + [(load_lever, *case) for case in [  # a lever file: a prototype's, or the simulated rig's
    ("[lever]\nmass_kg = -1\n", r"lever: mass_kg: -1 is not allowed: Input should be greater than 0"),
    ("mass_kg = 4\n", r"a lever file has a \[lever\] table"),
    ("[lever]\nk_lever_nm_per_rad = 0.1\n", r"not positive: the lever would fall over"),
]])
def test_bad_files_name_key_and_reason(tmp_path, load, body, match):
    path = tmp_path / "config.toml"
    path.write_text(body)
    with pytest.raises(RigConfigError, match=match) as info:
        load(path)
    assert str(path) in str(info.value)


def test_missing_file():
    with pytest.raises(RigConfigError, match="no such file"):
        load_rig_config("/nonexistent/rig.toml")


@pytest.mark.parametrize("url, interface, kwargs", [
    ("socketcan://can0", "socketcan", {"channel": "can0"}),
    ("virtual://rig", "virtual", {"channel": "rig"}),
    ("inproc://rig", "bdft_inproc", {"channel": "rig"}),
    ("socketcand://127.0.0.1:29536/can0", "socketcand",
     {"host": "127.0.0.1", "port": 29536, "channel": "can0"}),
    ("socketcand://10.1.2.3:4000/vcan7", "socketcand",
     {"host": "10.1.2.3", "port": 4000, "channel": "vcan7"}),
])
def test_an_accepted_url_is_the_bus_opened(monkeypatch, url, interface, kwargs):
    """What the configuration accepts is what the CAN layer opens (no bus is connected)."""
    opened = {}
    monkeypatch.setattr("drivers.transport.can.Bus",
                        lambda **kw: opened.update(kw) or "bus")
    assert open_can(RigConfig(can=url).can) == "bus"
    assert opened.pop("interface") == interface
    assert {k: opened[k] for k in kwargs} == kwargs


def test_command_line_links_replace_only_what_they_name():
    cfg = RigConfig(can="socketcan://can0", mavlink="udpout:127.0.0.1:14999")
    assert cfg.with_links() is cfg
    assert cfg.with_links(can="virtual://x").mavlink == "udpout:127.0.0.1:14999"
    assert cfg.with_links(mavlink="udpout:127.0.0.1:1").can == "socketcan://can0"
    with pytest.raises(ValueError, match="CAN URL"):
        cfg.with_links(can="udp_multicast://x")


def test_rig_check_keeps_the_files_mavlink_url_when_can_is_given(tmp_path, monkeypatch):
    """``bench rig check --config F --can URL`` talks to F's platform, not the default one."""
    from typer.testing import CliRunner

    from bench.cli import app

    path = tmp_path / "rig.toml"
    path.write_text("[rig]\ncan = 'socketcan://can0'\nmavlink = 'udpout:127.0.0.1:14999'\n")
    seen = {}

    def refuse(cfg, **kw):
        seen["cfg"] = cfg
        raise OSError("no rig here")

    monkeypatch.setattr("drivers.rig.RigConnection.open", refuse)
    result = CliRunner().invoke(app, ["rig", "check", "--config", str(path),
                                      "--can", "virtual://elsewhere"])
    assert result.exit_code == 1, result.output
    assert seen["cfg"].can == "virtual://elsewhere"
    assert seen["cfg"].mavlink == "udpout:127.0.0.1:14999"
