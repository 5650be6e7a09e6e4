"""MAVLink 2 encoding of a simulated flight and the .tlog file.

Encoded with pymavlink's ``dialects.v20.common`` directly (not through
``companion.link``), so that a sign or frame error cannot hide in a table both sides
share. Each tlog record is an 8-byte big-endian UNIX-epoch µs stamp followed by the raw
MAVLink 2 packet (as MAVProxy, Mission Planner and QGroundControl write it).

Streams (sysid 1, compid 1, a fixed-wing generic autopilot): HEARTBEAT 1 Hz,
HIGHRES_IMU at the IMU rate (``time_usec`` boot µs; specific force FRD m/s^2, rad/s,
barometric fields from the ISA), ATTITUDE and LOCAL_POSITION_NED at ``state_rate_hz``
(``time_boot_ms`` on the same clock), GPS_GLOBAL_ORIGIN at the start and every 10 s.
The tlog stamp of a message is ``epoch_us + (boot time - boot_start)`` of its sample,
plus the IMU stamp jitter for HIGHRES_IMU, so a file is deterministic for a seed.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink

EPOCH_US_DEFAULT = 1_767_268_800_000_000  # 2026-01-01T12:00:00Z
BOOT_START_US = 60_000_000
FIELDS_ACC_GYRO = 0x3F
FIELDS_BARO = 0x0200 | 0x0400 | 0x0800 | 0x1000  # abs, diff pressure, pressure alt, temp


def isa(alt_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ISA troposphere: pressure (Pa), temperature (K), density (kg/m^3) at altitude (m)."""
    T = 288.15 - 0.0065 * alt_m
    p = 101325.0 * (T / 288.15) ** 5.255877
    rho = p / (287.05287 * T)
    return p, T, rho


@dataclass(frozen=True)
class TlogStreams:
    """Everything the tlog carries, on the IMU grid (time-first arrays)."""

    time_us: np.ndarray           # (N,) true sample times, boot µs
    imu_stamp_us: np.ndarray      # (N,) HIGHRES_IMU time_usec (jittered)
    accel_body_mps2: np.ndarray
    gyro_body_radps: np.ndarray
    euler_rad: np.ndarray
    omega_body_radps: np.ndarray
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    alt_msl_m: np.ndarray
    airspeed_mps: np.ndarray
    origin: tuple[float, float, float]  # lat deg, lon deg, alt m MSL


def encode(streams: TlogStreams, state_rate_hz: float = 50.0, heartbeat_hz: float = 1.0,
           origin_period_s: float = 10.0, epoch_us: int = EPOCH_US_DEFAULT,
           sysid: int = 1, compid: int = 1) -> bytes:
    """The tlog bytes of ``streams``."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    t = np.asarray(streams.time_us, dtype=np.int64)
    n = t.shape[0]
    if n == 0:
        return b""
    t0 = int(t[0])
    p_pa, temp_k, rho = isa(streams.alt_msl_m)
    q_pa = 0.5 * rho * streams.airspeed_mps ** 2
    lat0, lon0, alt0 = streams.origin
    lat_e7 = round(lat0 * 1e7)
    lon_e7 = round(lon0 * 1e7)
    alt_mm = round(alt0 * 1000.0)
    state_period_us = round(1e6 / state_rate_hz)
    hb_period_us = round(1e6 / heartbeat_hz)
    origin_period_us = round(origin_period_s * 1e6)
    out = bytearray()
    pack_stamp = struct.Struct(">Q").pack
    fields = FIELDS_ACC_GYRO | FIELDS_BARO
    acc = streams.accel_body_mps2.tolist()
    gyr = streams.gyro_body_radps.tolist()
    eul = streams.euler_rad.tolist()
    om = streams.omega_body_radps.tolist()
    pos = streams.pos_ned_m.tolist()
    vel = streams.vel_ned_mps.tolist()
    stamps = streams.imu_stamp_us.tolist()
    p_hpa = (p_pa / 100.0).tolist()
    q_hpa = (q_pa / 100.0).tolist()
    palt = streams.alt_msl_m.tolist()
    tc = (temp_k - 273.15).tolist()
    tl = t.tolist()
    for i in range(n):
        ti = tl[i]
        rel = ti - t0
        unix = epoch_us + ti - BOOT_START_US
        if rel % hb_period_us == 0:
            msg = mav.heartbeat_encode(
                mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC,
                mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                0, mavlink.MAV_STATE_ACTIVE)
            out += pack_stamp(unix) + msg.pack(mav)
        if rel % origin_period_us == 0:
            msg = mav.gps_global_origin_encode(lat_e7, lon_e7, alt_mm, ti)
            out += pack_stamp(unix) + msg.pack(mav)
        if rel % state_period_us == 0:
            ms = ti // 1000
            e = eul[i]
            w = om[i]
            msg = mav.attitude_encode(ms, e[0], e[1], e[2], w[0], w[1], w[2])
            out += pack_stamp(unix) + msg.pack(mav)
            x = pos[i]
            v = vel[i]
            msg = mav.local_position_ned_encode(ms, x[0], x[1], x[2], v[0], v[1], v[2])
            out += pack_stamp(unix) + msg.pack(mav)
        a = acc[i]
        g = gyr[i]
        st = stamps[i]
        msg = mav.highres_imu_encode(st, a[0], a[1], a[2], g[0], g[1], g[2],
                                     0.2, 0.0, 0.4, p_hpa[i], q_hpa[i], palt[i], tc[i], fields)
        out += pack_stamp(epoch_us + st - BOOT_START_US) + msg.pack(mav)
    return bytes(out)


def write_tlog(path: str | Path, data: bytes) -> None:
    Path(path).write_bytes(data)
