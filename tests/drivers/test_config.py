"""Rig configuration files: the example loads; bad files name the key and the reason."""

from __future__ import annotations

from pathlib import Path

import pytest

from drivers.config import RigConfig, RigConfigError, load_rig_config

EXAMPLE = Path(__file__).parents[2] / "deploy" / "rig.example.toml"


def test_example_configuration_loads_with_icd_defaults():
    cfg = load_rig_config(EXAMPLE)
    assert cfg.can == "socketcan://can0"
    assert cfg.calibration.angle_rad_per_count == 2e-5
    assert cfg.calibration.grip_c[2, 2] == 0.04
    assert cfg.limits.heave_m <= 0.15


@pytest.mark.parametrize("body, match", [
    ("[rig]\ncan = 'udp_multicast://x'\n", r"can: .*scheme"),
    ("[rig]\ncan = 'socketcand://127.0.0.1/can0'\n", r"can: .*HOST:PORT/CHANNEL"),
    ("[rig.limits]\ndrive_v = -1\n", r"limits\.drive_v: Input should be greater than 0"),
    ("[rig.limits]\nheave_m = 0.5\n", r"limits\.heave_m: Input should be less than or equal"),
    ("[rig.calibration]\ngrip_matrix = [[1.0]]\n", r"calibration\.grip_matrix"),
    ("[rig]\ncolour = 'red'\n", r"colour: Extra inputs are not permitted"),
    ("[rig\n", r"not valid TOML"),
    ("[rig]\nmavlink = 'serial:/dev/ttyS0'\n", r"mavlink: .*udpout"),
    ("[rig.virtual_time]\nstep_s = 0.25\n", r"virtual_time\.step_s: Input should be less than 0\.25"),
])
def test_bad_files_name_key_and_reason(tmp_path, body, match):
    path = tmp_path / "rig.toml"
    path.write_text(body)
    with pytest.raises(RigConfigError, match=match) as info:
        load_rig_config(path)
    assert str(path) in str(info.value)


def test_missing_file():
    with pytest.raises(RigConfigError, match="no such file"):
        load_rig_config("/nonexistent/rig.toml")


def test_urls_accepted():
    for url in ("socketcan://can0", "virtual://rig", "inproc://rig",
                "socketcand://127.0.0.1:29536/can0"):
        assert RigConfig(can=url).can == url
