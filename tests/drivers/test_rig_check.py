"""`bench rig check` in-process (--sim) and against the standalone rig (socketcand + UDP)."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import urllib.request

from typer.testing import CliRunner

from bench.cli import app
from tests.sim.host import free_port
from tests.sim.test_standalone import _wait_line

NAMES = {"lever_angle", "theta_cd", "stinger_force", "stinger_torque", "seat_accel", "grip_fx",
         "grip_fy", "grip_fz", "grip_mx", "grip_my", "grip_mz", "grip_torque", "drive_voltage",
         "coil_current", "imu_fx", "imu_fy", "imu_fz", "imu_wx", "imu_wy", "imu_wz", "imu_ax",
         "imu_ay", "imu_az"}


def _check(report: dict, seconds: float) -> None:
    assert set(report["channels"]) == NAMES
    for name, c in report["channels"].items():
        assert c["lost_samples"] == 0, name
        assert abs(c["rate_hz"] - 512) < 512 * 0.05 / seconds + 1, name
    assert all(n["state"] == "ok" for n in report["nodes"].values())
    assert report["safety"] == {"estop": False, "lever_locked": False, "shaker_attached": True,
                                "grip_contact": False}
    assert report["platform"]["state"] == "parked"
    assert report["nodes"]["seat_imu"]["state"] == "ok"  # node 8, on by default
    # parked 0.20 m below neutral and level: each leg is its neutral vector moved 0.20 m
    # down (ICD §6.1's joint table, written out here)
    base = [(0.7825, -0.1663), (0.7825, 0.1663), (-0.2472, 0.7608), (-0.5353, 0.5945),
            (-0.5353, -0.5945), (-0.2472, -0.7608)]
    top = [(0.3680, -0.4087), (0.3680, 0.4087), (0.1700, 0.5231), (-0.5380, 0.1144),
           (-0.5380, -0.1144), (0.1700, -0.5231)]
    expected = [math.dist((px, py, 0.20), (bx, by, 0.80)) for (bx, by), (px, py) in zip(base, top)]
    legs = report["platform"]["legs_m"]
    assert max(abs(a - b) for a, b in zip(legs, expected)) < 1e-6, (legs, expected)
    assert abs(report["channels"]["imu_fz"]["mean"]) < 0.01  # tared: level and at rest
    assert abs(report["channels"]["lever_angle"]["mean"] - 0.38397) < 1e-4


def test_rig_check_sim_json():
    result = CliRunner().invoke(app, ["rig", "check", "--sim", "--seconds", "2", "--json"])
    assert result.exit_code == 0, result.output
    _check(json.loads(result.output), 2.0)


def test_rig_check_tare_and_missing_node_exit_code():
    result = CliRunner().invoke(app, ["rig", "check", "--sim", "--seconds", "1", "--json",
                                      "--tare"])
    assert result.exit_code == 0
    grip = json.loads(result.output)["channels"]["grip_fz"]
    assert abs(grip["mean"]) < 0.01  # tared: hand off reads zero
    result = CliRunner().invoke(app, ["rig", "check", "--can", "inproc://nobody-here",
                                      "--virtual-time", "--seconds", "1"])
    assert result.exit_code == 1 and "cannot read the rig" in result.output


def test_rig_check_against_the_standalone_rig_in_real_time():
    can_port, ctl_port, mav_port = free_port(), free_port(), free_port(socket.SOCK_DGRAM)
    proc = subprocess.Popen(
        [sys.executable, "-m", "bench.cli", "sim-rig", "--realtime", "--can-port", str(can_port),
         "--mavlink-port", str(mav_port), "--control-port", str(ctl_port)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        _wait_line(proc)
        cmd = [sys.executable, "-m", "bench.cli", "rig", "check", "--can",
               f"socketcand://127.0.0.1:{can_port}/can0", "--mavlink",
               f"udpout:127.0.0.1:{mav_port}", "--seconds", "3", "--json"]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        _check(json.loads(out.stdout), 3.0)
        # a silent node makes the check fail
        req = urllib.request.Request(f"http://127.0.0.1:{ctl_port}/fault", method="POST",
                                     data=b'{"kind": "node_silent", "node": "encoder"}')
        urllib.request.urlopen(req, timeout=5).read()
        cmd[cmd.index("--seconds") + 1] = "1"
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert out.returncode == 1
        assert json.loads(out.stdout)["nodes"]["encoder"]["state"] in ("missing", "lost")
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=10)
    assert proc.returncode == 0
