"""UNIX-time HIGHRES_IMU stamps: ATTITUDE and LOCAL_POSITION_NED (time_boot_ms) are put
on the IMU clock by the least transport delay of each stream, a map that moves as the
delays change. The samples already buffered move with it, so that no interval between
two samples reads longer or shorter than it was (a 2 ms step between position samples
20 ms apart reads as a 10 % change of speed, and of curvature thrice that)."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
from test_link_synth import SteadyTurn, write_turn_tlog

from companion.link.decode import MSG_HIGHRES_IMU
from companion.service.config import load_config
from companion.service.replay import replay_file
from sitl_replay.tlog import packet_msgid, read_tlog

ROOT = Path(__file__).resolve().parents[1]
K1_PER_M = SteadyTurn().turn_rate_radps / SteadyTurn().speed_mps


def _with_delays(src: Path, dst: Path, drop_at_s: float) -> None:
    """``src`` with receive stamps 3 ms after sending; from ``drop_at_s`` on, the
    attitude and position messages arrive 2 ms sooner (a faster route for them)."""
    recs = read_tlog(src)
    t_first = recs[0][0]
    out = bytearray()
    for stamp, pkt in recs:
        delay = 3000
        if packet_msgid(pkt) != MSG_HIGHRES_IMU and stamp - t_first >= drop_at_s * 1e6:
            delay = 1000
        out += struct.pack(">Q", stamp + delay) + pkt
    dst.write_bytes(bytes(out))


def test_when_the_attitude_streams_delay_falls_the_curvature_stays_the_turns(
        tmp_path: Path) -> None:
    write_turn_tlog(tmp_path / "turn.tlog", duration_s=5.0, seed=31, unix_imu=True,
                    accel_noise_mps2=0.0, gyro_noise_radps=0.0)
    _with_delays(tmp_path / "turn.tlog", tmp_path / "delays.tlog", drop_at_s=2.5)
    replay_file(tmp_path / "delays.tlog", load_config(ROOT / "config" / "f16.yaml"),
                tmp_path / "p.jsonl")
    rows = [json.loads(x) for x in (tmp_path / "p.jsonl").read_text().splitlines()]
    k1 = np.array([r["k1_per_m"] for r in rows if r["status"] == "ok"])
    assert len(k1) > 80
    assert np.all(np.abs(k1 / K1_PER_M - 1.0) < 0.02), np.round(k1 / K1_PER_M, 3)
    assert math.isclose(np.median(k1), K1_PER_M, rel_tol=0.005)
