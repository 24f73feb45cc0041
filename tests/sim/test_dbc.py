"""``icd/rig.dbc`` against the project's codec: every frame of ≥ 10 s of simulated-rig traffic,
in every set-up, decoded by cantools from the DBC and by ``icd`` (bulk numpy for data frames,
the per-frame dataclasses for the rest), signal by signal, to the last count."""

from __future__ import annotations

import can
import numpy as np
import pytest

import icd
from icd.calibration import Calibration
from sim_hw.model.linear import PhysicalSetup
from sim_hw.rig import FaultRequest
from tests.sim.host import FS

cantools = pytest.importorskip("cantools")

SETUPS = [PhysicalSetup.for_test(t) for t in ("cd", "fdft", "b2fol", "bdft")]


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(icd.DBC_PATH))


def _capture(make_sim) -> list[can.Message]:
    """3 s of traffic per set-up (12 s), shaker enabled and driven, faults on the way, on
    python-can's own virtual bus (a sniffer is one more endpoint)."""
    sim, host = make_sim(interface="virtual")
    sniffer = can.Bus(interface="virtual", channel=sim.channel)
    try:
        host.grant(51)
        assert host.shaker_cmd(int(icd.ShakerCommand.ENABLE), 7)[2] == int(icd.AckResult.DONE)
        t = np.arange(20 * FS) / FS
        host.start_drive(1.5 * np.sin(2 * np.pi * 2.0 * t))
        for i, setup in enumerate(SETUPS):
            sim.rig.set_setup(hand_on_grip=setup.hand_on_grip, lever_locked=setup.lever_locked,
                              shaker_attached=True)
            if i == 2:
                sim.rig.inject(FaultRequest(kind="node_fault", node="grip_load_cell", error=2))
            host.grant(host.k + 3 * FS)
        sim.rig.inject(FaultRequest(kind="estop"))
        host.grant(host.k + FS)
        frames = []
        while (m := sniffer.recv(0.0)) is not None:
            frames.append(m)
        return frames
    finally:
        sniffer.shutdown()


def _per_frame(aid: int, data: bytes) -> dict[str, int]:
    """The project's per-frame decode, named as the DBC names the signals."""
    if aid == icd.CLOCK:
        c = icd.Clock.decode(data)
        return {"k_now": c.k_now, "fs_hz": c.fs_hz, "hub_state": c.hub_state}
    if aid == icd.SAFETY:
        s = icd.Safety.decode(data)
        return {"estop": s.estop, "lever_locked": s.lever_locked,
                "shaker_attached": s.shaker_attached, "grip_contact": s.grip_contact,
                "k_now": s.k_now}
    if icd.STATUS_BASE < aid <= icd.STATUS_BASE + 8:
        st = icd.Status.decode(data)
        return {"state": st.state, "error": st.error, "k_now": st.k_now}
    if aid == icd.SHK_ACK:
        a = icd.ShakerAck.decode(data)
        return {"cmd": a.cmd, "seq": a.seq, "result": a.result, "module_state": a.module_state}
    if aid == icd.SHK_BUF:
        b = icd.ShakerBuffer.decode(data)
        bits = {f"interlock_{f.name.lower()}": int(bool(b.interlocks & f)) for f in icd.Interlock}
        return {"k_end": b.k_end, "underruns": b.underruns, "module_state": b.module_state,
                **bits}
    if aid == icd.HOST_HB:
        h = icd.HostHeartbeat.decode(data)
        return {"counter": h.counter, "host_state": h.host_state}
    if aid == icd.SHK_CMD:
        c = icd.ShakerCmd.decode(data)
        return {"cmd": c.cmd, "seq": c.seq}
    if aid == icd.SIM_GRANT:
        return {"k_until": icd.decode_grant(data)}
    raise AssertionError(f"no per-frame decoder for 0x{aid:03X}")


_TRIPLET_SIGNALS = {icd.ENC_DATA: ("k0", "lever_angle_"), icd.FORCE_DATA: ("k0", "stinger_force_"),
                    icd.ACC_DATA: ("k0", "seat_accel_"), icd.SHK_DRIVE: ("k0", "drive_voltage_")}
_CAL = Calibration()
_SCALES = {icd.ENC_DATA: _CAL.angle_rad_per_count, icd.FORCE_DATA: _CAL.force_n_per_count,
           icd.ACC_DATA: _CAL.accel_m_s2_per_count, icd.SHK_DRIVE: _CAL.drive_v_per_count,
           icd.IMU_ACC: _CAL.imu_accel_m_s2_per_count, icd.IMU_GYR: _CAL.imu_rate_rad_s_per_count}


def _triplet_names(aid: int) -> list[str]:
    if aid in _TRIPLET_SIGNALS:
        k, prefix = _TRIPLET_SIGNALS[aid]
        return [k] + [f"{prefix}{j}" for j in range(3)]
    if aid == icd.FT6_A:
        return ["k", "raw_ch0", "raw_ch1", "raw_ch2"]
    if aid == icd.FT6_B:
        return ["k", "raw_ch3", "raw_ch4", "raw_ch5"]
    if aid == icd.IMU_ACC:
        return ["k", "specific_force_x", "specific_force_y", "specific_force_z"]
    if aid == icd.IMU_GYR:
        return ["k", "rate_x", "rate_y", "rate_z"]
    return ["k", "drive_voltage", "coil_current", "reserved"]  # SHK_MON


def test_dbc_decodes_every_frame_like_the_project(make_sim, db):
    frames = [m for m in _capture(make_sim) if len(m.data) == 8]
    by_id: dict[int, list[bytes]] = {}
    for m in frames:
        by_id.setdefault(m.arbitration_id, []).append(bytes(m.data))
    rig_ids = set(icd.RIG_IDS)
    assert rig_ids <= set(by_id), f"frame types never seen: {sorted(rig_ids - set(by_id))}"
    assert {icd.HOST_HB, icd.SHK_CMD, icd.SHK_DRIVE, icd.SIM_GRANT} <= set(by_id)
    print(f"\nDBC round trip: {len(frames)} frames of {len(by_id)} types")
    clock_k = [icd.Clock.decode(p).k_now for p in by_id[icd.CLOCK]]
    assert max(clock_k) - min(clock_k) >= 10 * FS  # ≥ 10 s of rig time

    for aid, payloads in by_id.items():
        msg = db.get_message_by_frame_id(aid)
        dbc_raw = [msg.decode(p, scaling=False, decode_choices=False) for p in payloads]
        if aid in icd.DATA_IDS or aid == icd.SHK_DRIVE:
            rec = np.frombuffer(b"".join(payloads), dtype=icd.TRIPLET_DTYPE)
            names = _triplet_names(aid)
            np.testing.assert_array_equal([d[names[0]] for d in dbc_raw], rec["k"])
            for j, name in enumerate(names[1:]):
                np.testing.assert_array_equal([d[name] for d in dbc_raw], rec["v"][:, j],
                                              err_msg=f"{msg.name}.{name}")
            if aid in _SCALES:  # the DBC's scaling is the default calibration
                scaled = [msg.decode(p)[names[1]] for p in payloads[:50]]
                np.testing.assert_allclose(scaled, rec["v"][:50, 0] * _SCALES[aid], rtol=1e-12)
        else:
            for p, d in zip(payloads, dbc_raw):
                mine = _per_frame(aid, p)
                assert {k: d[k] for k in mine} == {k: int(v) for k, v in mine.items()}, msg.name
    # the traffic exercised the values, not only the layouts
    safety = [_per_frame(icd.SAFETY, p) for p in by_id[icd.SAFETY]]
    assert {s["lever_locked"] for s in safety} == {0, 1} and any(s["estop"] for s in safety)
    grip_status = [_per_frame(icd.STATUS_BASE + 3, p) for p in by_id[icd.STATUS_BASE + 3]]
    assert {s["error"] for s in grip_status} == {0, 2}


def test_dbc_and_codec_name_the_same_frames(db):
    ids = {m.frame_id for m in db.messages}
    assert ids == set(icd.RIG_IDS) | set(icd.HOST_IDS)
    for m in db.messages:
        assert m.length == 8 and not m.is_extended_frame
