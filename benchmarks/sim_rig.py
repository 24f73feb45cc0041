"""Benchmark: the simulated rig's speed.

1. Virtual time, shaker drive streaming, every sensor frame encoded, sent on python-can's
   ``virtual`` bus, on the in-process frame-array bus, and over the shared-memory rings to a rig
   in a process of its own, and decoded by a consumer: rig seconds per wall second (target
   ≥ 100×), and the ratio of the rings to the in-process bus measured in the same run.
2. Physics stepping alone (the FDFT model, 0.1 s blocks): rig seconds per wall second
   (target ≥ 1000×).
3. Real time, standalone-style: frame counts over ``--realtime-s`` seconds against nominal
   (target within 0.5 %), and the CPU the rig thread's process used.

Run: ``python -m benchmarks.sim_rig [--rig-s 60] [--realtime-s 30]``.
"""

from __future__ import annotations

import argparse
import os
import struct
import time

import can
import numpy as np

from bench.session import free_loopback_port
from sim_hw.model import INPUTS, DiscretePlant, PhysicalSetup, RigPhysics, build_model
from sim_hw.process import RigProcess
from sim_hw.rig import SimRigConfig
from sim_hw.pacing import EmbeddedSimRig

FS = 512
TRIPLET = struct.Struct("<Hhhh")


def virtual_time(rig_s: float, span: int = 51, interface: str = "virtual") -> tuple[float, int]:
    """Rig seconds per wall second and frames decoded, host granting ``span`` samples."""
    n = int(rig_s * FS)
    drive = 0.1 * np.random.default_rng(0).standard_normal(n + 4 * span)
    mv = np.rint(drive * 1000).astype(int)
    setup = PhysicalSetup.for_test("fdft")
    if interface == "bdft_ring":  # the rig in a process of its own
        rig = RigProcess(SimRigConfig(), mavlink_port=free_loopback_port(), setup=setup,
                         channel="bench-rig")
    else:
        rig = EmbeddedSimRig(SimRigConfig(), channel="bench-rig",
                             mavlink_port=free_loopback_port(), setup=setup, interface=interface)
    with rig:
        bus = can.Bus(interface=interface, channel="bench-rig")
        send = bus.send
        recv_many = getattr(bus, "recv_many", None)
        recv_array = getattr(bus, "recv_array", None)
        frames = 0
        sums = np.zeros(3)
        t0 = time.perf_counter()
        send(can.Message(arbitration_id=0x200, data=struct.pack("<IB3x", 0, 1),
                         is_extended_id=False))
        send(can.Message(arbitration_id=0x210, data=bytes([1, 1, 0, 0, 0, 0, 0, 0]),
                         is_extended_id=False))
        k, hb, sent = 0, 0, 0
        while k < n:
            end = min(n, k + span)
            hb += 1
            send(can.Message(arbitration_id=0x200, data=struct.pack("<IB3x", hb, 1),
                             is_extended_id=False))
            while sent < end + 2 * span:
                send(can.Message(arbitration_id=0x211, is_extended_id=False,
                                 data=TRIPLET.pack(sent & 0xFFFF, *mv[sent: sent + 3])))
                sent += 3
            send(can.Message(arbitration_id=0x7F0, data=struct.pack("<I4x", end),
                             is_extended_id=False))
            done = False
            while not done:
                if recv_array is not None:  # decoded in bulk, as the host's CAN layer does
                    arr = recv_array(5.0)
                    frames += len(arr)
                    trip = arr[(arr["can_id"] >= 0x100) & (arr["can_id"] <= 0x105)]
                    sums[0] += trip["data"].view("<i2")[:, 1].sum()
                    clocks = arr[arr["can_id"] == 0x080]
                    done = bool(len(clocks)) and int(
                        clocks["data"][-1, :4].view("<u4")[0]) == end
                    continue
                batch = recv_many(5.0) if recv_many else [bus.recv(5.0)]
                for m in batch:
                    frames += 1
                    aid = m.arbitration_id
                    if 0x100 <= aid <= 0x105:
                        _, a, b, c = TRIPLET.unpack(m.data)
                        sums[0] += a
                    elif aid == 0x080 and struct.unpack_from("<I", m.data)[0] == end:
                        done = True
            k = end
        wall = time.perf_counter() - t0
        bus.shutdown()
    return rig_s / wall, frames


def physics_only(rig_s: float, block: int = 51) -> float:
    model = build_model(RigPhysics(), PhysicalSetup.for_test("fdft"))
    plant = DiscretePlant(model, FS)
    n = int(rig_s * FS)
    u = np.zeros((len(INPUTS), n))
    u[0] = np.random.default_rng(1).standard_normal(n)
    t0 = time.perf_counter()
    for i in range(0, n, block):
        plant.step(u[:, i: i + block])
    return rig_s / (time.perf_counter() - t0)


def real_time(seconds: float) -> tuple[dict[int, int], float, float]:
    with EmbeddedSimRig(SimRigConfig(), channel="bench-rt", mavlink_port=free_loopback_port(),
                        mode="realtime") as sim:
        bus = can.Bus(interface="virtual", channel="bench-rt")
        counts: dict[int, int] = {}
        cpu0, t0 = os.times(), time.monotonic()
        k_first = None
        while time.monotonic() - t0 < seconds:
            m = bus.recv(0.1)
            if m is None:
                continue
            counts[m.arbitration_id] = counts.get(m.arbitration_id, 0) + 1
            if k_first is None:
                k_first = sim.rig.k
        cpu1, wall = os.times(), time.monotonic() - t0
        bus.shutdown()
    cpu = (cpu1.user - cpu0.user + cpu1.system - cpu0.system) / wall
    return counts, wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rig-s", type=float, default=60.0)
    ap.add_argument("--realtime-s", type=float, default=30.0)
    args = ap.parse_args()

    v_rate, frames = virtual_time(args.rig_s)
    i_rate, _ = virtual_time(args.rig_s, interface="bdft_inproc")
    r_rate, _ = virtual_time(args.rig_s, interface="bdft_ring")
    p_rate = physics_only(args.rig_s * 5)
    print(f"simulated rig, fs = {FS} Hz")
    print(f"{'what':<58}{'rig s / wall s':>16}{'target':>9}")
    print(f"{'virtual time, drive streamed, frames sent+decoded (0.1 s grants)':<58}"
          f"{v_rate:>16.1f}{'>= 100':>9}")
    print(f"{'  the same on the in-process frame-array bus (bdft_inproc)':<58}{i_rate:>16.1f}{'>= 100':>9}")
    print(f"{'  the rig in its own process, shared-memory rings':<58}{r_rate:>16.1f}"
          f"{'>= 100':>9}")
    print(f"{'  ratio rings / bdft_inproc':<58}{r_rate / i_rate:>16.2f}")
    print(f"{'physics stepping alone (FDFT model, 0.1 s blocks)':<58}{p_rate:>16.1f}"
          f"{'>= 1000':>9}")
    print(f"frames decoded in {args.rig_s:g} rig s: {frames} ({frames / args.rig_s:.0f}/rig s)")
    if args.realtime_s > 0:
        counts, wall, cpu = real_time(args.realtime_s)
        nominal = {0x103: FS, 0x104: FS, 0x105: FS, 0x100: FS / 3, 0x080: 10.0, 0x291: 20.0}
        print(f"real time over {wall:.1f} s wall (CPU {100 * cpu:.0f} % of one core, "
              f"consumer included):")
        for aid, rate in nominal.items():
            got = counts.get(aid, 0)
            print(f"  0x{aid:03X}: {got} frames, nominal {rate * wall:.0f}, "
                  f"{100 * (got / (rate * wall) - 1):+.2f} %")


if __name__ == "__main__":
    main()
