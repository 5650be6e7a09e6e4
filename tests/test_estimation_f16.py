"""The tuned smoother on JSBSim's F-16 (maneuver A) at the paper's noise levels.

The paper (Sec. III): filtered accelerometer rms error 0.003 g for 0.01 g noise, the
gyro's below sigma_v / 3 for 0.1 deg/s, with a delay of L T = 60 ms. The truth comes
from ``sitl-replay simulate`` (noise-free specific force at the IMU and body rates);
the noise is added here with a seeded generator, the q values come from the tuner.
"""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from companion.estimation import SensorSmoother, tune_process_noise
from companion.estimation.tuning import (
    ACCEL_T_CAR_S,
    ACCEL_Y_MAX_MPS2,
    GYRO_T_CAR_S,
    GYRO_Y_MAX_RADPS,
)
from companion.params import SmootherParams

G0 = 9.80665
ACC_SIGMA = 0.01 * G0
GYRO_SIGMA = math.radians(0.1)
DT = 0.005


@pytest.fixture(scope="module")
def truth(tmp_path_factory: pytest.TempPathFactory):
    from sitl_replay.truth import read_truth
    out = tmp_path_factory.mktemp("f16")
    subprocess.run(["sitl-replay", "simulate", "--maneuver", "A", "--out", str(out),
                    "--seed", "1"], check=True, capture_output=True, timeout=300)
    return read_truth(Path(out) / "A.truth.csv")


@pytest.mark.slow
def test_tuned_smoother_meets_the_papers_accuracy_on_maneuver_a(truth) -> None:
    acc_q = tune_process_noise(ACC_SIGMA, ACCEL_Y_MAX_MPS2, ACCEL_T_CAR_S, 2, DT,
                               np.random.default_rng(0)).q
    gyro_q = tune_process_noise(GYRO_SIGMA, GYRO_Y_MAX_RADPS, GYRO_T_CAR_S, 3, DT,
                                np.random.default_rng(0)).q
    params = SmootherParams(accel_noise_mps2=ACC_SIGMA, gyro_noise_radps=GYRO_SIGMA,
                            accel_q=acc_q, gyro_q=gyro_q)
    rng = np.random.default_rng(11)
    f_true = truth.f_imu_body_mps2
    w_true = truth.omega_body_radps
    acc = f_true + rng.normal(0.0, ACC_SIGMA, f_true.shape)
    gyr = w_true + rng.normal(0.0, GYRO_SIGMA, w_true.shape)
    ss = SensorSmoother(params)
    assert ss.delay_s <= 0.060 + 1e-12
    acc_s, gyr_s = ss.smooth(acc, gyr)
    n = acc_s.shape[0]
    start = 3 * ss.lag
    acc_rms = np.sqrt(np.mean((acc_s[start:, :, 0] - f_true[start:n]) ** 2))
    gyr_rms = np.sqrt(np.mean((gyr_s[start:, :, 0] - w_true[start:n]) ** 2))
    assert acc_rms <= 0.003 * G0
    assert gyr_rms < GYRO_SIGMA / 3
    # The angular acceleration the c.g. reconstruction needs: well inside its range.
    wdot = truth.omega_dot_body_radps2
    wdot_rms = np.sqrt(np.mean((gyr_s[start:, :, 1] - wdot[start:n]) ** 2))
    assert wdot_rms < 0.05 * np.max(np.abs(wdot))
    # Live and replay agree on the real stream too.
    ss.reset()
    live = [ss.step(a, g) for a, g in zip(acc[:1500], gyr[:1500], strict=True)]
    live_g = np.array([o[1] for o in live[ss.lag :]])
    scale = np.max(np.abs(gyr_s[: 1500 - ss.lag]), axis=(0, 1))
    assert np.max(np.abs(live_g - gyr_s[: 1500 - ss.lag]) / scale) < 1e-9
