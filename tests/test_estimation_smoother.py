"""The signal smoother and derivative estimator (paper Sec. II) against analytic truth."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from companion.estimation import FixedLagSmoother, SensorSmoother, chain_model
from companion.estimation.chain_model import (
    _scaled_riccati_doubling,
    process_noise_unit,
    solve_scaled_prediction_covariance,
    transition_matrix,
)
from companion.params import SmootherParams

DT = 0.005
ACC_SIGMA = 0.0981
GYRO_SIGMA = math.radians(0.1)
# Models in the range the tuner gives for the F-16 (tests of the tuner check that).
MODELS = [(1, 300.0, 0.1), (2, 1.5e5, ACC_SIGMA), (3, 1.25e5, GYRO_SIGMA)]


def _stream(s, Y: np.ndarray) -> np.ndarray:
    out = [s.step(y) for y in Y]
    assert all(o is None for o in out[: s.lag])
    return np.array(out[s.lag :])


def _polynomial(coef: np.ndarray, t: np.ndarray, order_m: int) -> np.ndarray:
    """(N, m+1): the polynomial sum coef[i] t^i and its derivatives 1..m."""
    out = np.zeros((t.size, order_m + 1))
    for d in range(order_m + 1):
        poly = np.polynomial.polynomial.polyder(coef, d) if d else coef
        out[:, d] = np.polynomial.polynomial.polyval(t, poly)
    return out


def test_phi_and_qbar_are_the_integrator_chain_of_eq_14() -> None:
    # Phi = exp(A T) and Qbar = int_0^T exp(A s) B B^T exp(A s)^T ds, by quadrature.
    m = 3
    A = np.diag(np.ones(m), 1)
    Phi = transition_matrix(m, DT)
    assert np.max(np.abs(Phi - _expm(A * DT))) < 1e-15
    s = (np.arange(4000) + 0.5) * DT / 4000
    B = np.eye(m + 1)[:, -1]
    terms = np.array([_expm(A * si) @ B for si in s])
    Qbar_quad = terms.T @ terms * (DT / 4000)
    rel = np.abs(process_noise_unit(m, DT) - Qbar_quad) / np.abs(Qbar_quad)
    assert np.max(rel) < 1e-6


def _expm(M: np.ndarray) -> np.ndarray:
    out = np.eye(M.shape[0])
    term = np.eye(M.shape[0])
    for i in range(1, 12):
        term = term @ M / i
        out = out + term
    return out


@pytest.mark.parametrize("order_m", [0, 1, 2, 3, 5])
@pytest.mark.parametrize("rho", [1e-12, 1e-6, 1e-2])
def test_riccati_solvers_agree_and_solve_the_equation(order_m: int, rho: float) -> None:
    Phi = transition_matrix(order_m, 1.0)
    Q = rho * process_noise_unit(order_m, 1.0)
    dare = solve_scaled_prediction_covariance(order_m, rho, "dare")
    for P in (dare, _scaled_riccati_doubling(Phi, Q)):
        Pc = P[:, 0:1]
        rhs = Phi @ (P - Pc @ Pc.T / (P[0, 0] + 1.0)) @ Phi.T + Q
        assert np.max(np.abs(rhs - P)) < 1e-10 * np.max(np.abs(P))
        assert np.max(np.abs(P - dare)) < 1e-8 * np.max(np.abs(dare))
        assert np.all(np.linalg.eigvalsh(P) > 0)


@pytest.mark.parametrize(("order_m", "q", "sigma_v"), MODELS)
def test_polynomials_up_to_degree_m_give_exact_signal_and_derivatives(
    order_m: int, q: float, sigma_v: float
) -> None:
    rng = np.random.default_rng(10 + order_m)
    s = FixedLagSmoother(order_m, DT, q, sigma_v, n_channels=order_m + 1)
    N = 3000
    t = np.arange(N) * DT
    truths = []
    for degree in range(order_m + 1):  # one channel per degree 0..m
        coef = rng.uniform(-2.0, 2.0, degree + 1)
        truths.append(_polynomial(coef, t, order_m))
    truth = np.stack(truths, axis=1)  # (N, n, m+1)
    est = _stream(s, truth[:, :, 0])
    settle = 1000  # lambda_max^1000 < 1e-30: the start-up has gone
    err = np.abs(est[settle:] - truth[settle : N - s.lag])
    x_max = np.max(np.abs(truth[:, :, 0]))
    for d in range(order_m + 1):
        # Rounding only: the d-th derivative is a difference of signal values over T^d.
        tol = 100 * np.finfo(float).eps * x_max / DT**d
        assert np.max(err[:, :, d]) < tol, (d, np.max(err[:, :, d]), tol)


@pytest.mark.parametrize(("order_m", "q", "sigma_v"), MODELS)
def test_polynomial_of_degree_m_plus_1_is_not_exact(order_m: int, q: float, sigma_v: float) -> None:
    # The control for the test above: the model cannot follow one degree more.
    s = FixedLagSmoother(order_m, DT, q, sigma_v)
    t = np.arange(3000) * DT
    coef = np.zeros(order_m + 2)
    coef[-1] = 1.0
    truth = _polynomial(coef, t, order_m)
    est = _stream(s, truth[:, :1])
    assert np.max(np.abs(est[1000:, 0, 0] - truth[1000 : 3000 - s.lag, 0])) > 1e-9


@pytest.mark.parametrize(("order_m", "q", "sigma_v"), MODELS)
def test_noise_is_smoothed_well_below_sigma_v(order_m: int, q: float, sigma_v: float) -> None:
    rng = np.random.default_rng(20 + order_m)
    N = 8000
    t = np.arange(N) * DT
    w = 2 * math.pi / 4.0
    x = 30 * sigma_v * np.sin(w * t)  # slow next to the filter's bandwidth
    s = FixedLagSmoother(order_m, DT, q, sigma_v, n_channels=2)
    Y = np.stack([x, -x], axis=1) + rng.normal(0.0, sigma_v, (N, 2))
    est = s.smooth(Y)
    start = 3 * s.lag
    err_s = est[start:, :, 0] - np.stack([x, -x], axis=1)[start : N - s.lag]
    xf, _ = s.filter(Y)
    err_f = xf[start:, :, 0] - np.stack([x, -x], axis=1)[start:]
    rms_s = np.sqrt(np.mean(err_s**2))
    rms_f = np.sqrt(np.mean(err_f**2))
    assert rms_s < sigma_v / 3
    assert rms_s < rms_f  # the lag buys accuracy over the filter alone
    # ... and agrees with the steady-state smoothed covariance of the model.
    theory = math.sqrt(s.model.smoothed_covariance(s.lag)[0, 0])
    assert 0.7 * theory < rms_s < 1.3 * theory


@pytest.mark.parametrize(("order_m", "q", "sigma_v"), MODELS)
def test_streaming_equals_batch(order_m: int, q: float, sigma_v: float) -> None:
    rng = np.random.default_rng(30 + order_m)
    N = 3001  # not a multiple of the batch block
    t = np.arange(N) * DT
    base = np.stack([np.sin(3 * t), 2 * t**2 - 9.81, 100 * sigma_v * np.cos(t)], axis=1)
    Y = base + rng.normal(0.0, sigma_v, base.shape)
    s = FixedLagSmoother(order_m, DT, q, sigma_v, n_channels=3)
    stream = _stream(s, Y)
    batch = s.smooth(Y)
    assert batch.shape == stream.shape == (N - s.lag, 3, order_m + 1)
    rel = np.max(np.abs(stream - batch), axis=(0, 1)) / np.max(np.abs(batch), axis=(0, 1))
    # Both are within rounding of an extended-precision run (checked when written):
    # ~1e-16 on the signal, up to ~1e-10 on the highest derivative of a 9.81 offset.
    assert rel[0] < 1e-13
    assert np.max(rel) < 1e-9


def test_sensor_smoother_streaming_equals_batch_and_the_single_smoothers() -> None:
    p = SmootherParams(accel_q=1.5e5, gyro_q=1.25e5)
    rng = np.random.default_rng(40)
    N = 2000
    t = np.arange(N)[:, None] * DT
    acc = np.array([0.5, 0.2, -9.81]) + 3.0 * np.sin(2.0 * t + np.array([0, 1, 2]))
    gyr = 0.3 * np.sin(3.0 * t + np.array([0.5, 1.5, 2.5]))
    acc += rng.normal(0, p.accel_noise_mps2, acc.shape)
    gyr += rng.normal(0, p.gyro_noise_radps, gyr.shape)
    ss = SensorSmoother(p)
    out = [ss.step(a, g) for a, g in zip(acc, gyr, strict=True)]
    assert all(o is None for o in out[: ss.lag])
    acc_s = np.array([o[0] for o in out[ss.lag :]])
    gyr_s = np.array([o[1] for o in out[ss.lag :]])
    assert acc_s.shape == (N - ss.lag, 3, 3) and gyr_s.shape == (N - ss.lag, 3, 4)
    acc_b, gyr_b = ss.smooth(acc, gyr)
    for s_, b_ in ((acc_s, acc_b), (gyr_s, gyr_b)):
        rel = np.max(np.abs(s_ - b_), axis=(0, 1)) / np.max(np.abs(b_), axis=(0, 1))
        assert np.max(rel) < 1e-9
    # The bank equals two separate smoothers with the common lag.
    fa = FixedLagSmoother(2, DT, p.accel_q, p.accel_noise_mps2, 3, lag=ss.lag)
    fg = FixedLagSmoother(3, DT, p.gyro_q, p.gyro_noise_radps, 3, lag=ss.lag)
    assert np.max(np.abs(fa.smooth(acc) - acc_b)) <= 1e-12 * np.max(np.abs(acc_b))
    assert np.max(np.abs(fg.smooth(gyr) - gyr_b)) <= 1e-12 * np.max(np.abs(gyr_b))


@pytest.mark.parametrize("lag", [None, 0])
def test_estimate_rows_are_the_estimate_as_floats(lag: int | None) -> None:
    """The lists the pipeline reads are the arrays ``estimate`` returns, to the bit, the
    shorter (accelerometer) order zero-padded; None before the lag."""
    ss = SensorSmoother(SmootherParams(accel_q=1.5e5, gyro_q=1.25e5, lag_samples=lag))
    rng = np.random.default_rng(41)
    for k in range(3 * max(ss.lag, 1) + 5):
        ss.update(tuple(rng.normal(0.0, 1.0, 3).tolist()), tuple(rng.normal(0.0, 0.1, 3).tolist()))
        rows, est = ss.estimate_rows(), ss.estimate()
        if est is None:
            assert rows is None and k < ss.lag
            continue
        acc, gyr = est
        assert np.array_equal(np.array(rows)[:3, :acc.shape[1]], acc)
        assert np.array_equal(np.array(rows)[3:, :gyr.shape[1]], gyr)
        assert all(len(r) == max(acc.shape[1], gyr.shape[1]) for r in rows)


@pytest.mark.parametrize(("order_m", "q", "sigma_v"), [*MODELS, (3, 5e4, GYRO_SIGMA)])
def test_lag_is_the_papers_rule_on_the_dominant_eigenvalue(
    order_m: int, q: float, sigma_v: float
) -> None:
    s = FixedLagSmoother(order_m, DT, q, sigma_v)
    M = s.model
    D = M.Phi - np.outer(M.K, (M.C @ M.Phi).ravel())
    lam = np.max(np.abs(np.linalg.eigvals(D)))
    assert abs(lam - s.lambda_max) < 1e-9
    assert s.lag == int(1.0 / abs(math.log(lam)))
    assert s.delay_s == pytest.approx(s.lag * DT, abs=1e-15)


def test_sensor_smoother_lag_is_the_gyro_rule_or_the_configured_value() -> None:
    p = SmootherParams(accel_q=1.5e5, gyro_q=1.25e5)
    ss = SensorSmoother(p)
    gyro = chain_model(3, DT, p.gyro_q, p.gyro_noise_radps)
    assert ss.lag == gyro.lag_rule
    assert ss.delay_s == pytest.approx(gyro.lag_rule * DT)
    fixed = SensorSmoother(SmootherParams(accel_q=1.5e5, gyro_q=1.25e5, lag_samples=5))
    assert fixed.lag == 5 and fixed.delay_s == pytest.approx(0.025)


@pytest.mark.parametrize(("order_m", "q", "sigma_v"), MODELS)
def test_gains_match_a_brute_force_augmented_kalman_filter(
    order_m: int, q: float, sigma_v: float
) -> None:
    # The paper's augmented state (Phi*, Q*, C*), run to steady state in filterpy.
    s = FixedLagSmoother(order_m, DT, q, sigma_v)
    M, L, n = s.model, s.lag, order_m + 1
    na = n * (L + 1)
    F = np.zeros((na, na))
    F[:n, :n] = M.Phi
    for j in range(L):
        F[n * (j + 1) : n * (j + 2), n * j : n * (j + 1)] = np.eye(n)
    Q = np.zeros((na, na))
    Q[:n, :n] = q * process_noise_unit(order_m, DT)
    H = np.zeros((1, na))
    H[0, 0] = 1.0
    kf = KalmanFilter(dim_x=na, dim_z=1)
    kf.F, kf.Q, kf.H, kf.R, kf.P = F, Q, H, np.array([[sigma_v**2]]), np.eye(na)
    previous = None
    for _ in range(5000):
        kf.predict()
        kf.update(np.zeros(1))
        if previous is not None and np.max(np.abs(kf.K - previous)) <= 1e-15 * np.max(
            np.abs(kf.K)
        ):
            break
        previous = kf.K.copy()
    K_aug = kf.K[:, 0].reshape(L + 1, n)
    rel = np.abs(K_aug - s.gain) / np.max(np.abs(s.gain), axis=0)
    assert np.max(rel) < 1e-10
    assert np.max(np.abs(s.gain[0] - M.K) / np.abs(M.K)) < 1e-14


def test_memory_is_bounded_over_100k_steps() -> None:
    ss = SensorSmoother(SmootherParams(accel_q=1.5e5, gyro_q=1.25e5))
    bank = ss._bank
    rng = np.random.default_rng(50)
    acc = rng.normal(0, 0.1, (1000, 3)) + np.array([0, 0, -9.81])
    gyr = rng.normal(0, 0.002, (1000, 3))

    def buffers() -> dict[str, tuple[int, tuple[int, ...]]]:
        return {k: (id(v), v.shape) for k, v in vars(bank).items() if isinstance(v, np.ndarray)}

    for i in range(1000):  # warm up, past the lag
        ss.step(acc[i], gyr[i])
    before = buffers()
    n_attrs = len(vars(bank))
    tracemalloc.start()
    base, _ = tracemalloc.get_traced_memory()
    for k in range(100_000):
        ss.step(acc[k % 1000], gyr[k % 1000])
    current, _ = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert buffers() == before
    assert len(vars(bank)) == n_attrs
    assert current - base < 20_000  # bytes: nothing accumulates


def test_step_returns_an_array_the_next_step_does_not_change() -> None:
    s = FixedLagSmoother(2, DT, 1.5e5, ACC_SIGMA, n_channels=2, lag=3)
    outs = [s.step(np.array([float(k), 2.0 * k])) for k in range(10)]
    kept = [o.copy() for o in outs[3:]]
    for o, c in zip(outs[3:], kept, strict=True):
        assert np.array_equal(o, c)
    assert outs[3] is not outs[4]


def test_settled_after_3_lag_samples_and_reset_restarts() -> None:
    s = FixedLagSmoother(3, DT, 1.25e5, GYRO_SIGMA)
    rng = np.random.default_rng(60)
    Y = rng.normal(0.0, GYRO_SIGMA, (200, 1)) + 0.2
    flags = []
    first = []
    for y in Y:
        first.append(s.step(y))
        flags.append(s.settled)
    assert flags.index(True) == 3 * s.lag - 1  # True once 3 L samples went in
    s.reset()
    assert not s.settled
    again = [s.step(y) for y in Y]
    assert all(a is None for a in again[: s.lag])
    assert np.array_equal(np.array(again[s.lag :]), np.array(first[s.lag :]))


def test_zero_lag_is_the_filter_alone() -> None:
    s = FixedLagSmoother(2, DT, 1.5e5, ACC_SIGMA, n_channels=1, lag=0)
    rng = np.random.default_rng(70)
    Y = rng.normal(0.0, ACC_SIGMA, (500, 1)) + 1.0
    stream = _stream(s, Y)
    xf, r = s.filter(Y)
    assert stream.shape == (500, 1, 3)
    assert np.max(np.abs(stream - xf)) < 1e-12
    assert np.array_equal(s.smooth(Y), xf)
    assert stream[0, 0, 0] == Y[0, 0] and r[0, 0] == 0.0


def test_smooth_of_fewer_samples_than_the_lag_is_empty() -> None:
    s = FixedLagSmoother(3, DT, 1.25e5, GYRO_SIGMA, n_channels=2)
    assert s.smooth(np.zeros((s.lag, 2))).shape == (0, 2, 4)
    with pytest.raises(ValueError, match="Y must have shape"):
        s.smooth(np.zeros((100, 3)))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"order_m": -1}, "order_m"),
        ({"order_m": 2.0}, "order_m"),
        ({"order_m": True}, "order_m"),
        ({"dt_s": 0.0}, "dt_s"),
        ({"dt_s": math.nan}, "dt_s"),
        ({"q": -1.0}, "q"),
        ({"q": math.inf}, "q"),
        ({"sigma_v": 0.0}, "sigma_v"),
        ({"sigma_v": "0.1"}, "sigma_v"),
        ({"n_channels": 0}, "n_channels"),
        ({"n_channels": 2.5}, "n_channels"),
        ({"lag": -1}, "lag"),
        ({"lag": 3.0}, "lag"),
    ],
)
def test_constructor_errors_name_the_argument(kwargs: dict, name: str) -> None:
    args = {"order_m": 2, "dt_s": DT, "q": 1.5e5, "sigma_v": ACC_SIGMA, "n_channels": 3}
    args.update(kwargs)
    with pytest.raises(ValueError, match=rf"^{name} "):
        FixedLagSmoother(**args)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("accel_q", 0.0),
        ("gyro_q", -5.0),
        ("accel_noise_mps2", math.nan),
        ("gyro_noise_radps", 0.0),
        ("imu_rate_hz", 0.0),
        ("lag_samples", -2),
        ("accel_order", 1.5),
        ("gyro_order", -1),
    ],
)
def test_sensor_smoother_errors_name_the_params_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=rf"^{field} "):
        SensorSmoother(SmootherParams(**{field: value}))


@pytest.mark.parametrize(("accel_order", "gyro_order"), [(3, 2), (1, 1), (2, 4)])
def test_sensor_smoother_any_orders_equal_the_single_smoothers(
    accel_order: int, gyro_order: int
) -> None:
    p = SmootherParams(accel_q=1.5e5, gyro_q=1.25e5, accel_order=accel_order,
                       gyro_order=gyro_order, lag_samples=6)
    rng = np.random.default_rng(80)
    acc = rng.normal(0.0, 0.1, (400, 3)) + np.array([0.0, 0.0, -9.81])
    gyr = rng.normal(0.0, 0.002, (400, 3))
    ss = SensorSmoother(p)
    out = [ss.step(a, g) for a, g in zip(acc, gyr, strict=True)][6:]
    fa = FixedLagSmoother(accel_order, DT, p.accel_q, p.accel_noise_mps2, 3, lag=6)
    fg = FixedLagSmoother(gyro_order, DT, p.gyro_q, p.gyro_noise_radps, 3, lag=6)
    ref_a = _stream(fa, acc)
    ref_g = _stream(fg, gyr)
    assert out[0][0].shape == (3, accel_order + 1) and out[0][1].shape == (3, gyro_order + 1)
    assert np.max(np.abs(np.array([o[0] for o in out]) - ref_a)) <= 1e-12 * np.max(np.abs(ref_a))
    assert np.max(np.abs(np.array([o[1] for o in out]) - ref_g)) <= 1e-12 * np.max(np.abs(ref_g))
