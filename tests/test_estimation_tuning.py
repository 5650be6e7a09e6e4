"""The tuning of the process noise by variance matching (paper Sec. II, Eq. 16)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.estimation import FixedLagSmoother, chain_model, tune_process_noise
from companion.estimation.tuning import (
    ACCEL_T_CAR_S,
    ACCEL_Y_MAX_MPS2,
    GYRO_T_CAR_S,
    GYRO_Y_MAX_RADPS,
    match_process_noise,
    sample_signal,
)

DT = 0.005
ACC_SIGMA = 0.0981
GYRO_SIGMA = math.radians(0.1)


def _integrator_chain(order_m: int, q: float, sigma_v: float, n: int, seed: int) -> np.ndarray:
    """Measurements of a true integrator chain (Eq. 14) driven with Q = q Qbar."""
    M = chain_model(order_m, DT, q, sigma_v)
    rng = np.random.default_rng(seed)
    w, V = np.linalg.eigh(M.Q)
    W = (rng.normal(size=(n, order_m + 1)) * np.sqrt(np.clip(w, 0.0, None))) @ V.T
    x = np.zeros(order_m + 1)
    out = np.empty(n)
    for k in range(n):
        x = M.Phi @ x + W[k]
        out[k] = x[0]
    return out + rng.normal(0.0, sigma_v, n)


@pytest.mark.parametrize(("order_m", "q_true", "sigma_v"),
                         [(1, 50.0, 0.1), (2, 1e5, ACC_SIGMA), (3, 1e5, GYRO_SIGMA)])
def test_variance_matching_recovers_q_of_a_true_integrator_chain(
    order_m: int, q_true: float, sigma_v: float
) -> None:
    y = _integrator_chain(order_m, q_true, sigma_v, 20_000, seed=3)
    q, cost, inside = match_process_noise(y, order_m, DT, sigma_v, skip=200)
    assert inside and cost < 1e-8
    assert 0.75 < q / q_true < 1.33


def test_tuned_q_matches_innovation_variance_and_gives_the_papers_lag() -> None:
    r = tune_process_noise(GYRO_SIGMA, GYRO_Y_MAX_RADPS, GYRO_T_CAR_S, 3, DT,
                           np.random.default_rng(0))
    assert r.inside_bounds
    assert abs(r.innovation_variance / r.innovation_variance_theory - 1.0) < 1e-6
    assert 1e4 < r.q < 1e6  # (rad/s)^2 / s^7
    assert 10 <= r.lag <= 14  # the paper: 12 at 200 Hz
    assert r.delay_s == pytest.approx(r.lag * DT)
    assert r.lag == int(1.0 / abs(math.log(r.lambda_max)))
    # The paper's figure: the gyro's rms error below sigma_v / 3; and smoothing helps.
    assert r.signal_rms_error < GYRO_SIGMA / 3
    assert r.signal_rms_error < r.filtered_rms_error


def test_tuned_accelerometer_lag_is_at_most_the_gyros() -> None:
    acc = tune_process_noise(ACC_SIGMA, ACCEL_Y_MAX_MPS2, ACCEL_T_CAR_S, 2, DT,
                             np.random.default_rng(0))
    gyro = tune_process_noise(GYRO_SIGMA, GYRO_Y_MAX_RADPS, GYRO_T_CAR_S, 3, DT,
                              np.random.default_rng(0))
    assert 1e4 < acc.q < 1e7  # (m/s^2)^2 / s^5
    assert acc.lag <= gyro.lag  # the paper takes the gyro's lag for both
    assert acc.signal_rms_error < 0.3 * ACC_SIGMA  # the paper: 0.003 g for 0.01 g noise


def test_tuner_is_deterministic_for_a_seed_and_stable_across_seeds() -> None:
    args = (GYRO_SIGMA, GYRO_Y_MAX_RADPS, GYRO_T_CAR_S, 3, DT)
    a = tune_process_noise(*args, np.random.default_rng(7), n_periods=10)
    b = tune_process_noise(*args, np.random.default_rng(7), n_periods=10)
    assert a == b
    qs = [tune_process_noise(*args, np.random.default_rng(s)).q for s in range(3)]
    assert max(qs) / min(qs) < 1.5
    assert len(set(qs)) == 3  # the noise does enter


def test_more_signal_demands_more_process_noise_and_a_shorter_lag() -> None:
    slow = tune_process_noise(GYRO_SIGMA, GYRO_Y_MAX_RADPS, 2.0, 3, DT, np.random.default_rng(1),
                              n_periods=10)
    fast = tune_process_noise(GYRO_SIGMA, GYRO_Y_MAX_RADPS, 0.7, 3, DT, np.random.default_rng(1),
                              n_periods=10)
    assert fast.q > 10 * slow.q
    assert fast.lag < slow.lag


def test_matching_more_autocorrelation_lags_stays_close() -> None:
    args = (ACC_SIGMA, ACCEL_Y_MAX_MPS2, ACCEL_T_CAR_S, 2, DT)
    a = tune_process_noise(*args, np.random.default_rng(2), n_periods=10)
    b = tune_process_noise(*args, np.random.default_rng(2), n_periods=10, n_lags=5)
    assert 0.7 < b.q / a.q < 1.4
    assert b.cost > a.cost  # a coloured innovation cannot match zeros at every lag


def test_sample_signal_derivatives_are_consistent() -> None:
    n, T = 4001, 2.0
    s = sample_signal(3.0, T, DT, n, 3)
    t = np.arange(n) * DT
    assert np.max(np.abs(s[:, 0] - 0.25 * 3.0 * (1 - np.cos(2 * np.pi * t / T)) ** 2)) < 1e-12
    for d in range(1, 4):  # central differences of the previous derivative
        fd = (s[2:, d - 1] - s[:-2, d - 1]) / (2 * DT)
        assert np.max(np.abs(fd - s[1:-1, d])) < 1e-3 * np.max(np.abs(s[:, d]))


def test_tuned_smoother_reconstructs_the_sample_signal_derivatives() -> None:
    r = tune_process_noise(GYRO_SIGMA, GYRO_Y_MAX_RADPS, GYRO_T_CAR_S, 3, DT,
                           np.random.default_rng(0))
    n = 2000
    truth = sample_signal(GYRO_Y_MAX_RADPS, GYRO_T_CAR_S, DT, n, 3)
    s = FixedLagSmoother(3, DT, r.q, GYRO_SIGMA, lag=r.lag)
    est = s.smooth(truth[:, :1] + np.random.default_rng(5).normal(0, GYRO_SIGMA, (n, 1)))
    err = est[200:, 0, 1] - truth[200 : n - r.lag, 1]
    assert np.sqrt(np.mean(err**2)) < 0.1 * np.max(np.abs(truth[:, 1]))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"sigma_v": 0.0}, "sigma_v"), ({"y_max": -1.0}, "y_max"), ({"t_car_s": 0.01}, "t_car_s"),
     ({"dt_s": math.inf}, "dt_s"), ({"order_m": -1}, "order_m"), ({"rng": 3}, "rng"),
     ({"n_periods": 1}, "n_periods"), ({"n_lags": -1}, "n_lags"),
     ({"rho_bounds": (1.0, 0.1)}, "rho_bounds")],
)
def test_tuner_errors_name_the_argument(kwargs: dict, name: str) -> None:
    args = {"sigma_v": ACC_SIGMA, "y_max": 10.0, "t_car_s": 1.0, "order_m": 2, "dt_s": DT,
            "rng": np.random.default_rng(0)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=rf"^{name} "):
        tune_process_noise(**args)
