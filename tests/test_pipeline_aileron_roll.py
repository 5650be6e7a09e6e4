"""A steady aileron roll about the velocity, on a straight level path, through the Pipeline.

The body rolls at a constant rate about its velocity vector, which it holds at a constant
angle of attack: the body rates are constant, (P cos alpha, 0, P sin alpha), and the nose
heading swings by P sin alpha while the path stays straight. Everything is analytic.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from test_pipeline_flight import feed

from companion.geometry.rotations import R_ned_from_body, euler_from_R_ned_from_body
from companion.pipeline import Pipeline
from companion.samples import AttitudeSample, ImuSample, PositionSample, Status
from companion.service.config import load_config

ROOT = Path(__file__).resolve().parents[1]
G_NED = np.array([0.0, 0.0, 9.80665])


def _about(axis: int, angle_rad: float) -> np.ndarray:
    """The rotation by ``angle_rad`` about x (0), y (1) or z (2): R_ned_from_body of the
    Euler triple with that one angle."""
    e = np.zeros(3)
    e[axis] = angle_rad
    return R_ned_from_body(e)


def roll_stream(duration_s: float, imu_offset_body_m, *, speed_mps: float = 121.92,
                alpha_rad: float = math.radians(5.0), roll_rate_radps: float = 2 * math.pi,
                track_rad: float = 0.7, accel_noise_mps2: float = 0.0,
                gyro_noise_radps: float = 0.0,
                seed: int = 0):
    """(samples in time order as test_pipeline_flight.samples gives them, true position at
    t (s) as a function). L_IB(t) = Rz(track) Rx(P t) Ry(alpha): body x alpha above the
    velocity, rolled about it."""
    rng = np.random.default_rng(seed)
    path = _about(2, track_rad)
    vel = speed_mps * path[:, 0]
    pos0 = np.array([0.0, 0.0, -1000.0])
    w_body = roll_rate_radps * np.array([math.cos(alpha_rad), 0.0, math.sin(alpha_rad)])
    lever = np.cross(w_body, np.cross(w_body, np.asarray(imu_offset_body_m, dtype=float)))
    t0_us = 60_000_000
    out = []
    for i in range(round(duration_s * 200)):
        t_us = t0_us + 5000 * i
        t = (t_us - t0_us) * 1e-6
        R = path @ _about(0, roll_rate_radps * t) @ _about(1, alpha_rad)
        if i % 4 == 0:
            out.append(("att", AttitudeSample(t_us, euler_from_R_ned_from_body(R))))
            out.append(("pos", PositionSample(t_us, pos0 + vel * t, vel.copy())))
        accel = R.T @ -G_NED + lever + accel_noise_mps2 * rng.standard_normal(3)
        gyro = w_body + gyro_noise_radps * rng.standard_normal(3)
        out.append(("imu", ImuSample(t_us, accel, gyro)))
    return out, lambda t_s: pos0 + vel * t_s, t0_us


def test_gyro_mode_predicts_a_steady_aileron_roll_as_the_straight_path_it_is() -> None:
    """With the paper's sensor noise. The steady model once took the nose's heading rate
    psi' for the rate the path settles to, and predicted a turn (median 4 s error ~100 m
    over a 488 m arc)."""
    params = load_config(ROOT / "config" / "f16.yaml").pipeline_params()
    stream, truth, t_start_us = roll_stream(7.0, params.imu_offset_body_m,
                                            accel_noise_mps2=params.smoother.accel_noise_mps2,
                                            gyro_noise_radps=params.smoother.gyro_noise_radps,
                                            seed=4)
    preds = [p for p in feed(Pipeline(params), stream) if p.status is Status.OK]
    assert len(preds) > 80
    j = list(params.prediction.horizons_s).index(4.0)
    err_m = np.array([np.linalg.norm(p.pred_ned_m[j] - truth((p.t0_us - t_start_us) * 1e-6 + 4.0))
                      for p in preds])
    assert np.median(err_m) < 5.0, np.percentile(err_m, [50, 90, 100])
