"""A synthetic MAVLink 2 tlog of an analytic level coordinated turn, with exact truth.

Used by the link, replay and daemon tests (and bench/bench_daemon.py) so they do not
depend on the JSBSim simulator. It encodes with pymavlink directly, never through
``companion.link``, so an encoding error there cannot hide behind a shared table.

The turn: constant speed ``speed_mps`` and yaw rate ``turn_rate_radps``, bank
phi = atan(V w / g), level; c.g. at the NED origin at boot time ``start_us``.
Body rates (p, q, r) = w (-sin(theta), sin(phi) cos(theta), cos(phi) cos(theta)),
constant in body axes, so the specific force at an IMU at R_A is
f = L_BI (a - g) + w x (w x R_A).
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass
from pathlib import Path

os.environ["MAVLINK20"] = "1"

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

G_MPS2 = 9.80665
UNIX_BASE_US = 1_767_225_600_000_000  # 2026-01-01T00:00:00Z


@dataclass(frozen=True)
class TurnTruth:
    """Truth at the IMU sample times (true, unjittered), c.g., NED."""

    time_us: np.ndarray  # (N,)
    pos_ned_m: np.ndarray  # (N, 3)
    vel_ned_mps: np.ndarray  # (N, 3)
    euler_rad: np.ndarray  # (N, 3)
    turn: SteadyTurn

    def position_at(self, time_us: np.ndarray | int) -> np.ndarray:
        """Exact c.g. position at any time (also beyond the log), (..., 3)."""
        return self.turn.position_at(np.asarray(time_us))


@dataclass(frozen=True)
class SteadyTurn:
    speed_mps: float = 121.92  # 400 ft/s
    turn_rate_radps: float = math.radians(14.5)
    start_us: int = 60_000_000

    @property
    def bank_rad(self) -> float:
        return math.atan(self.speed_mps * self.turn_rate_radps / G_MPS2)

    def yaw_at(self, time_us: np.ndarray) -> np.ndarray:
        return self.turn_rate_radps * (np.asarray(time_us, dtype=np.float64)
                                       - self.start_us) * 1e-6

    def position_at(self, time_us: np.ndarray) -> np.ndarray:
        psi = self.yaw_at(time_us)
        if self.turn_rate_radps == 0.0:
            t_s = (np.asarray(time_us, dtype=np.float64) - self.start_us) * 1e-6
            return np.stack([self.speed_mps * t_s, 0 * t_s, 0 * t_s], axis=-1)
        radius = self.speed_mps / self.turn_rate_radps
        return np.stack([radius * np.sin(psi), radius * (1.0 - np.cos(psi)), 0.0 * psi], axis=-1)

    def velocity_at(self, time_us: np.ndarray) -> np.ndarray:
        psi = self.yaw_at(time_us)
        return np.stack([self.speed_mps * np.cos(psi), self.speed_mps * np.sin(psi),
                         0.0 * psi], axis=-1)

    def body_rates_radps(self) -> np.ndarray:
        phi = self.bank_rad
        w = self.turn_rate_radps
        return np.array([0.0, w * math.sin(phi), w * math.cos(phi)])

    def specific_force_body_mps2(self, imu_offset_body_m: np.ndarray) -> np.ndarray:
        """Constant in body axes: f_cg = (0, 0, -sqrt((V w)^2 + g^2)) plus the lever arm."""
        f_cg = np.array([0.0, 0.0, -math.hypot(self.speed_mps * self.turn_rate_radps, G_MPS2)])
        w = self.body_rates_radps()
        r = np.asarray(imu_offset_body_m, dtype=np.float64)
        return f_cg + np.cross(w, np.cross(w, r))


def _mav(sysid: int, compid: int) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


def write_turn_tlog(path: Path, *, duration_s: float = 20.0, turn: SteadyTurn | None = None,
                    imu_offset_body_m: tuple[float, float, float] = (3.048, 0.0, 0.0),
                    accel_noise_mps2: float = 0.0981, gyro_noise_radps: float = 0.001745,
                    seed: int = 1, sysid: int = 1, compid: int = 1, imu_rate_hz: float = 200.0,
                    state_rate_hz: float = 50.0, jitter_us: float = 0.0,
                    extra_sysid: int | None = None, unix_imu: bool = False) -> TurnTruth:
    """Write ``path`` and return the truth. ``jitter_us``: std of a send-time stamp jitter
    added to HIGHRES_IMU ``time_usec`` (the true sample clock stays uniform).
    ``extra_sysid``: also interleave HIGHRES_IMU from another vehicle (to be ignored).
    ``unix_imu``: HIGHRES_IMU time_usec in UNIX time (UNIX_BASE_US + boot time), the
    other messages still on time_boot_ms."""
    turn = turn or SteadyTurn()
    rng = np.random.default_rng(seed)
    mav = _mav(sysid, compid)
    other = _mav(extra_sysid, compid) if extra_sysid is not None else None
    n_imu = round(duration_s * imu_rate_hz)
    dt_us = round(1e6 / imu_rate_hz)
    t_imu = turn.start_us + dt_us * np.arange(n_imu, dtype=np.int64)
    state_every = round(imu_rate_hz / state_rate_hz)
    f_body = turn.specific_force_body_mps2(np.asarray(imu_offset_body_m))
    w_body = turn.body_rates_radps()
    acc = f_body + accel_noise_mps2 * rng.standard_normal((n_imu, 3))
    gyr = w_body + gyro_noise_radps * rng.standard_normal((n_imu, 3))
    jitter = (np.round(jitter_us * rng.standard_normal(n_imu)).astype(np.int64)
              if jitter_us > 0 else np.zeros(n_imu, dtype=np.int64))
    pos = turn.position_at(t_imu)
    vel = turn.velocity_at(t_imu)
    yaw = turn.yaw_at(t_imu)
    phi = turn.bank_rad
    records: list[tuple[int, bytes]] = []

    def add(t_us: int, msg, link: mavlink2.MAVLink = mav) -> None:
        records.append((UNIX_BASE_US + int(t_us), msg.pack(link)))

    add(turn.start_us - 1000, mavlink2.MAVLink_gps_global_origin_message(
        int(35.0e7), int(-117.0e7), int(1500e3), int(UNIX_BASE_US + turn.start_us)))
    for k in range(n_imu):
        t = int(t_imu[k])
        if k % round(imu_rate_hz) == 0:
            add(t, mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_GENERIC, 0, 0,
                mavlink2.MAV_STATE_ACTIVE, 3))
        stamp = t + int(jitter[k])
        imu_time = stamp + (UNIX_BASE_US if unix_imu else 0)
        add(stamp, mavlink2.MAVLink_highres_imu_message(
            imu_time, *acc[k], *gyr[k], 0.2, 0.0, 0.4, 1013.0, 0.0, 0.0, 20.0, 0x3F, 0))
        if other is not None and k % 4 == 0:
            add(stamp, mavlink2.MAVLink_highres_imu_message(
                stamp, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0x3F, 0), other)
        if k % state_every == 0:
            ms = t // 1000
            yaw_k = math.remainder(yaw[k], 2 * math.pi)
            add(t, mavlink2.MAVLink_attitude_message(ms, phi, 0.0, yaw_k, *w_body))
            add(t, mavlink2.MAVLink_local_position_ned_message(ms, *pos[k], *vel[k]))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        for stamp_us, raw in records:
            f.write(struct.pack(">Q", stamp_us))
            f.write(raw)
    euler = np.column_stack([np.full(n_imu, phi), np.zeros(n_imu), yaw])
    return TurnTruth(t_imu, pos, vel, euler, turn)


def read_tlog_messages(path: Path) -> list:
    """Every message of a tlog through pymavlink's own mavutil (the reference reader)."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while True:
        m = conn.recv_msg()
        if m is None:
            break
        if m.get_type() != "BAD_DATA":
            out.append(m)
    conn.close()
    return out


def test_synthetic_turn_tlog_decodes_to_its_truth(tmp_path: Path) -> None:
    turn = SteadyTurn()
    truth = write_turn_tlog(tmp_path / "turn.tlog", duration_s=2.0, accel_noise_mps2=0.0,
                            gyro_noise_radps=0.0, imu_offset_body_m=(0.0, 0.0, 0.0))
    msgs = read_tlog_messages(tmp_path / "turn.tlog")
    imu = [m for m in msgs if m.get_type() == "HIGHRES_IMU"]
    pos = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert len(imu) == 400 and len(pos) == 100
    assert [m.time_usec for m in imu] == truth.time_us.tolist()
    # Specific force: the centripetal acceleration V w along body y-z, gravity; |f| = sqrt
    f = np.array([[m.xacc, m.yacc, m.zacc] for m in imu])
    expect = math.hypot(turn.speed_mps * turn.turn_rate_radps, G_MPS2)
    assert np.max(np.abs(np.linalg.norm(f, axis=1) - expect)) < 1e-5
    p = np.array([[m.x, m.y, m.z] for m in pos])
    t_pos = np.array([m.time_boot_ms * 1000 for m in pos])
    assert np.max(np.abs(p - truth.position_at(t_pos))) < 1e-2
