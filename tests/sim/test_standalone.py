"""`bench sim-rig` as its own process: socketcand, MAVLink UDP, clean exit on SIGTERM."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import can
import pytest
from pymavlink import mavutil

from tests.sim.host import free_port


def _wait_line(proc: subprocess.Popen, timeout_s: float = 20.0) -> str:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if line.startswith("sim-rig"):
            return line
        if proc.poll() is not None:
            break
    raise AssertionError(f"sim-rig did not start: {proc.stderr.read() if proc.stderr else ''}")


@pytest.mark.parametrize("mode", ["--realtime"])
def test_standalone_rig_speaks_socketcand_and_mavlink_and_exits_cleanly(mode):
    can_port, ctl_port, mav_port = free_port(), free_port(), free_port(socket.SOCK_DGRAM)
    proc = subprocess.Popen(
        [sys.executable, "-m", "bench.cli", "sim-rig", mode, "--can-port", str(can_port),
         "--mavlink-port", str(mav_port), "--control-port", str(ctl_port),
         "--pilot", "sex=male,mass_kg=80,height_m=1.78", "--task", "position",
         "--setup", "fdft"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        _wait_line(proc)
        bus = can.Bus(interface="socketcand", host="127.0.0.1", port=can_port, channel="can0")
        counts: dict[int, int] = {}
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            m = bus.recv(0.5)
            if m is not None:
                counts[m.arbitration_id] = counts.get(m.arbitration_id, 0) + 1
        safety = None
        while safety is None:
            m = bus.recv(1.0)
            if m is not None and m.arbitration_id == 0x0A0:
                safety = bytes(m.data)
        bus.shutdown()
        # ≈ 2 s of real time: 512 FT6_A frames per second, 10 CLOCK frames per second
        assert 700 <= counts.get(0x103, 0) <= 1100
        assert 14 <= counts.get(0x080, 0) <= 22
        assert safety[:4] == bytes([0, 0, 1, 1])  # the FDFT set-up: hand on, stinger on
        mav = mavutil.mavlink_connection(f"udpout:127.0.0.1:{mav_port}", source_system=255,
                                         source_component=190)
        mav.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                               mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = mav.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        assert hb is not None and hb.custom_mode == 1 and hb.get_srcSystem() == 1
        mav.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "sim-rig stopped" in out
    for port, kind in ((can_port, socket.SOCK_STREAM), (ctl_port, socket.SOCK_STREAM),
                       (mav_port, socket.SOCK_DGRAM)):
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind(("127.0.0.1", port))  # nothing left listening
