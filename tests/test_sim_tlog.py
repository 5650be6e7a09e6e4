"""A simulated .tlog decodes with pymavlink at the stated rates, units and clock."""

from __future__ import annotations

import math
import os
import struct

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from sitl_replay.sensors import ImuConfig
from sitl_replay.simulate import SimOptions, simulate
from sitl_replay.tlog_writer import BOOT_START_US, EPOCH_US_DEFAULT
from sitl_replay.truth import read_truth

pytestmark = pytest.mark.slow


def _decode(path):
    conn = mavutil.mavlink_connection(str(path))
    msgs: dict[str, list] = {}
    while True:
        m = conn.recv_match()
        if m is None:
            break
        msgs.setdefault(m.get_type(), []).append(m)
    return msgs


def _records(path):
    """(stamp_us, packet bytes) of each tlog record, parsed by hand."""
    data = path.read_bytes()
    out = []
    i = 0
    while i < len(data):
        (stamp,) = struct.unpack(">Q", data[i:i + 8])
        assert data[i + 8] == 0xFD  # MAVLink 2 start byte
        plen = data[i + 9]
        n = 10 + plen + 2 + (13 if data[i + 10] & 1 else 0)
        out.append((stamp, data[i + 8:i + 8 + n]))
        i += 8 + n
    return out


@pytest.fixture(scope="module")
def run_c(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim_tlog")
    res = simulate("C", out, SimOptions(seed=3))
    return res, _decode(res.tlog_path), read_truth(res.truth_path)


@pytest.fixture(scope="module")
def run_c_jitter(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim_tlog_j")
    res = simulate("C", out, SimOptions(seed=3, imu=ImuConfig(stamp_jitter_us=2000)))
    return res, _decode(res.tlog_path)


def test_every_stream_is_there_at_its_rate(run_c) -> None:
    _, msgs, truth = run_c
    n = len(truth)
    assert len(msgs["HIGHRES_IMU"]) == n
    assert len(msgs["ATTITUDE"]) == len(msgs["LOCAL_POSITION_NED"]) == (n - 1) // 4 + 1
    assert len(msgs["HEARTBEAT"]) == 31
    assert len(msgs["GPS_GLOBAL_ORIGIN"]) == 4
    t_imu = np.array([m.time_usec for m in msgs["HIGHRES_IMU"]])
    assert np.all(np.diff(t_imu) == 5000) and t_imu[0] == BOOT_START_US
    t_att = np.array([m.time_boot_ms for m in msgs["ATTITUDE"]])
    assert np.all(np.diff(t_att) == 20) and t_att[0] == BOOT_START_US // 1000
    t_lp = np.array([m.time_boot_ms for m in msgs["LOCAL_POSITION_NED"]])
    np.testing.assert_array_equal(t_lp, t_att)


def test_sender_is_a_fixed_wing_generic_autopilot_sysid_1_compid_1(run_c) -> None:
    _, msgs, _ = run_c
    for m in msgs["HEARTBEAT"] + msgs["HIGHRES_IMU"][:5]:
        assert m.get_srcSystem() == 1 and m.get_srcComponent() == 1
    hb = msgs["HEARTBEAT"][0]
    assert hb.type == mavutil.mavlink.MAV_TYPE_FIXED_WING
    assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mavutil.mavlink.MAV_STATE_ACTIVE


def test_records_are_big_endian_unix_stamps_then_mavlink2_packets(run_c) -> None:
    res, _, truth = run_c
    recs = _records(res.tlog_path)
    stamps = np.array([s for s, _ in recs])
    assert np.all(np.diff(stamps) >= 0)
    assert stamps[0] == EPOCH_US_DEFAULT
    assert stamps[-1] == EPOCH_US_DEFAULT + int(truth.time_us[-1]) - BOOT_START_US


def test_imu_is_specific_force_and_rates_with_the_stated_noise(run_c) -> None:
    _, msgs, truth = run_c
    imu = msgs["HIGHRES_IMU"]
    acc = np.array([[m.xacc, m.yacc, m.zacc] for m in imu])
    gyr = np.array([[m.xgyro, m.ygyro, m.zgyro] for m in imu])
    assert all(m.fields_updated & 0x3F == 0x3F for m in imu[:10])
    da = acc - truth.f_imu_body_mps2
    dg = gyr - truth.omega_body_radps
    # 6001 x 3 samples: the sample sigma is within ~2 % of the true one
    np.testing.assert_allclose(da.std(axis=0), 0.01 * 9.80665, rtol=0.05)
    np.testing.assert_allclose(dg.std(axis=0), math.radians(0.1), rtol=0.05)
    assert np.max(np.abs(da.mean(axis=0))) < 4 * 0.0981 / math.sqrt(len(imu))
    # specific force: about -2 g on z in the 60 deg steady turn, the sign of lift
    assert -21.0 < np.mean(acc[:1800, 2]) < -18.0
    # barometric fields plausible for ~1000 m
    assert 880.0 < imu[0].abs_pressure < 915.0
    assert abs(imu[0].pressure_alt - truth.alt_msl_m[0]) < 1.0


def test_attitude_and_local_position_carry_the_truth(run_c) -> None:
    _, msgs, truth = run_c
    att = msgs["ATTITUDE"]
    lp = msgs["LOCAL_POSITION_NED"]
    idx = np.arange(0, len(truth), 4)
    eul = np.array([[m.roll, m.pitch, m.yaw] for m in att])
    rates = np.array([[m.rollspeed, m.pitchspeed, m.yawspeed] for m in att])
    pos = np.array([[m.x, m.y, m.z] for m in lp])
    vel = np.array([[m.vx, m.vy, m.vz] for m in lp])
    d_eul = np.angle(np.exp(1j * (eul - truth.euler_rad[idx])))
    assert np.max(np.abs(d_eul)) < 1e-6
    assert np.max(np.abs(rates - truth.omega_body_radps[idx])) < 1e-6
    assert np.max(np.abs(pos - truth.pos_ned_m[idx])) < 1e-3 * np.max(np.abs(pos)) + 1e-3
    assert np.max(np.abs(vel - truth.vel_ned_mps[idx])) < 1e-4


def test_gps_global_origin_is_the_truth_origin(run_c) -> None:
    _, msgs, truth = run_c
    lat0, lon0, alt0 = truth.origin
    for m in msgs["GPS_GLOBAL_ORIGIN"]:
        assert m.latitude == round(lat0 * 1e7)
        assert m.longitude == round(lon0 * 1e7)
        assert m.altitude == round(alt0 * 1000)
    t = [m.time_usec for m in msgs["GPS_GLOBAL_ORIGIN"]]
    assert t == [60_000_000, 70_000_000, 80_000_000, 90_000_000]


def test_jitter_moves_the_imu_stamps_only(run_c, run_c_jitter) -> None:
    _, msgs, truth = run_c
    _, msgs_j = run_c_jitter
    a = np.array([[m.xacc, m.yacc, m.zacc] for m in msgs["HIGHRES_IMU"]])
    a_j = np.array([[m.xacc, m.yacc, m.zacc] for m in msgs_j["HIGHRES_IMU"]])
    np.testing.assert_array_equal(a, a_j)
    late = np.array([m.time_usec for m in msgs_j["HIGHRES_IMU"]]) - truth.time_us
    assert late.min() >= 0 and late.max() <= 2000
    assert late.std() > 400  # U(0, 2000): sigma 577 µs
    t_att = [m.time_boot_ms for m in msgs_j["ATTITUDE"]]
    assert t_att == [m.time_boot_ms for m in msgs["ATTITUDE"]]
