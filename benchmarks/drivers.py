"""Benchmark: the host's CAN layer.

1. Frames per second through the whole CAN layer — bus, the layer's reader thread, filing, bulk
   numpy decoding, sample-index unwrapping and alignment into calibrated blocks — for the rig's
   own frame mix, on the in-process ``bdft_inproc`` bus and on python-can's ``virtual`` bus
   (target ≥ 50 000 frames/s, 20× the rig's ≈ 2 400 frames/s).
2. Decoding alone, per-frame ``struct`` against bulk numpy (why the layer files raw payloads).
3. Optionally (``--check-s 60``) ``bench rig check`` against the real-time standalone simulated
   rig, which must report zero lost samples.

Run from the repository root: ``python -m benchmarks.drivers [--rig-s 60] [--check-s 60]``
(as a module: a script named drivers.py would shadow the drivers package).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

import can
import numpy as np

from bench.session import free_loopback_port
from icd.calibration import Calibration
from drivers.can_layer import CanLayer
from drivers.streams import Block, SensorStreams
from sim_hw.model.linear import PhysicalSetup
from sim_hw.rig import SimRig, SimRigConfig

FS = 512



def rig_frames(rig_s: float) -> list[list[can.Message]]:
    """The simulated rig's frames for ``rig_s`` seconds, in 0.1 s batches."""
    rig = SimRig(SimRigConfig(), None, PhysicalSetup.for_test("fdft"))
    batches = []
    for _ in range(int(rig_s * 10)):
        rig.advance(51)
        batches.append(rig.take_frames())
    return batches


def through_layer(batches: list[list[can.Message]], interface: str) -> tuple[float, int, int]:
    """Frames per second from first send to the last aligned block; frames, samples."""
    name = f"bench-drv-{interface}"
    rx = can.Bus(interface=interface, channel=name)
    tx = can.Bus(interface=interface, channel=name)
    layer = CanLayer(rx, FS)
    streams = SensorStreams(layer, Calibration())
    n_frames = sum(len(b) for b in batches)
    samples = 0
    done = threading.Event()
    t0 = time.perf_counter()

    def produce() -> None:
        send_many = getattr(tx, "send_many", None)
        for batch in batches:
            if send_many:
                send_many(batch)
            else:
                for m in batch:
                    tx.send(m)
        done.set()

    producer = threading.Thread(target=produce)
    producer.start()
    target = len(batches) * 51 - 600
    while samples < target:
        time.sleep(0.005)
        samples += sum(item.n for item in streams.poll() if isinstance(item, Block))
        if done.is_set() and layer.counters["frames"] >= n_frames:
            samples += sum(item.n for item in streams.poll() if isinstance(item, Block))
            break
    wall = time.perf_counter() - t0
    producer.join()
    layer.close()
    rx.shutdown()
    tx.shutdown()
    return layer.counters["frames"] / wall, layer.counters["frames"], samples


def decode_only(batches: list[list[can.Message]]) -> tuple[float, float]:
    frames = [m for b in batches for m in b if 0x100 <= m.arbitration_id <= 0x105]
    fmt = struct.Struct("<Hhhh")
    t0 = time.perf_counter()
    out = [fmt.unpack(m.data) for m in frames]
    t_struct = time.perf_counter() - t0
    payloads = [bytes(m.data) for m in frames]
    dtype = np.dtype([("k", "<u2"), ("v", "<i2", (3,))])
    t0 = time.perf_counter()
    rec = np.frombuffer(b"".join(payloads), dtype=dtype)
    _ = rec["v"].astype(float) * 0.02
    t_numpy = time.perf_counter() - t0
    del out
    return len(frames) / t_struct, len(frames) / t_numpy


def rig_check_realtime(seconds: float) -> dict:
    ports = [free_loopback_port(k) for k in (socket.SOCK_STREAM, socket.SOCK_STREAM,
                                             socket.SOCK_DGRAM)]
    can_port, ctl_port, mav_port = ports
    proc = subprocess.Popen([sys.executable, "-m", "bench.cli", "sim-rig", "--realtime",
                             "--can-port", str(can_port), "--mavlink-port", str(mav_port),
                             "--control-port", str(ctl_port)],
                            stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        proc.stdout.readline()
        out = subprocess.run([sys.executable, "-m", "bench.cli", "rig", "check", "--can",
                              f"socketcand://127.0.0.1:{can_port}/can0", "--mavlink",
                              f"udpout:127.0.0.1:{mav_port}", "--seconds", str(seconds),
                              "--json"], capture_output=True, text=True,
                             timeout=seconds + 60)
        return json.loads(out.stdout)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=10)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rig-s", type=float, default=60.0)
    ap.add_argument("--check-s", type=float, default=0.0)
    args = ap.parse_args()
    batches = rig_frames(args.rig_s)
    print(f"CAN layer, {args.rig_s:g} s of the rig's frames "
          f"({sum(len(b) for b in batches) / args.rig_s:.0f} frames per rig second)")
    print(f"{'path':<58}{'frames/s':>12}{'x rig rate':>12}")
    for interface in ("bdft_inproc", "virtual"):
        rate, frames, samples = through_layer(batches, interface)
        print(f"{'bus → reader thread → layer → aligned blocks, ' + interface:<58}{rate:>12.0f}"
              f"{rate / 2168:>12.1f}")
    s_rate, n_rate = decode_only(batches)
    print(f"{'decode data frames: struct per frame':<58}{s_rate:>12.0f}")
    print(f"{'decode data frames: numpy in bulk':<58}{n_rate:>12.0f}{n_rate / s_rate:>11.1f}x")
    if args.check_s > 0:
        report = rig_check_realtime(args.check_s)
        lost = {k: v["lost_samples"] for k, v in report["channels"].items()}
        rates = {k: round(v["rate_hz"], 2) for k, v in report["channels"].items()}
        print(f"bench rig check --seconds {args.check_s:g} against the real-time standalone "
              f"rig: lost samples {sum(lost.values())}, rates {sorted(set(rates.values()))} Hz, "
              f"nodes {sorted({n['state'] for n in report['nodes'].values()})}")


if __name__ == "__main__":
    main()
