"""Tuning of the process noise q from the sensor noise (paper Sec. II, Eq. 16).

The filter is run offline on the sample signal of Eq. 16,

    y(t) = 0.25 Y_max (1 - cos(2 pi t / T_car))^2 + v(t),

v white Gaussian of the sensor's sigma_v, and q is chosen by variance matching of
the innovation r(k) = y(k) - C Phi X(k-1|k-1).

What "theoretical vs actual autocorrelation" means here. For the steady-state
filter built with the true model, the innovation sequence is white: its
theoretical autocorrelation is c(0) = S(q) = C P(q) C^T + sigma_v^2 and c(tau) = 0
for tau >= 1. The actual one is the sample autocorrelation
c_hat(tau) = (1/N) sum_k r(k) r(k+tau) of the innovations the same filter produces
on the sample signal. The sample signal is not an integrator chain driven by white
noise, so no q makes the two equal at every lag; the paper (after Fioretti and
Jetto) picks the q whose gap is smallest. At lag 0 the gap has a root: for small q
the filter lags the signal and c_hat(0) >> S(q) ~ sigma_v^2; for large q the model
claims process noise the signal does not have and c_hat(0) < S(q). The tuner
minimises

    J(q) = sum_{tau=0..n_lags} ((c_hat(tau) - c(tau)) / S(q))^2

over log q in a bounded interval (a coarse grid, then a bounded Brent search around
the best point). With ``n_lags = 0`` (the default) this is pure variance matching,
c_hat(0) = S(q); more lags also penalise the colour of the innovations.

Only the ratio q / sigma_v^2 shapes the gains, so the result is reported both as q
(in the signal's unit^2 / s^(2m+1)) and as that ratio.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.estimation.chain_model import ChainModel, chain_model
from companion.estimation.fixed_lag import FixedLagSmoother, _ChainBank

G0_MPS2 = 9.80665

# Defaults of the sample signal for the F-16 (paper Sec. III): the accelerometers see
# a swing of a few g within a couple of seconds (turn entries, reversals at up to
# 4 g), the gyros tens of deg/s within about 2 s (the paper's reversals roll at up to
# 83 deg/s in maneuver A, 30-35 deg/s in B and C).
ACCEL_Y_MAX_MPS2 = 3.0 * G0_MPS2
ACCEL_T_CAR_S = 1.5
GYRO_Y_MAX_RADPS = math.radians(40.0)
GYRO_T_CAR_S = 1.0


@dataclass(frozen=True, slots=True)
class TuneResult:
    """Outcome of ``tune_process_noise``.

    ``q`` is the process-noise spectral density of the (m+1)-th derivative;
    ``lag`` the paper's rule L = int(1/|ln lambda_max|) for that q (or the lag the
    caller fixed), ``delay_s`` = L T. The errors are rms over the sample signal
    after the start-up (3 L samples and one period are skipped), against the
    noise-free signal: ``signal_rms_error`` of the smoothed estimate X(k-L|k),
    ``filtered_rms_error`` of the filter alone, ``derivative_rms_error`` per
    derivative order 1..m of the smoothed estimate. ``innovation_variance`` is
    c_hat(0), ``innovation_variance_theory`` S(q); ``innovation_autocorrelation``
    holds c_hat(tau) / c_hat(0) for tau = 0..10 (1 then ~0 for a white sequence).
    ``cost`` is J(q); ``inside_bounds`` False means the search hit a bound.
    """

    q: float
    q_over_sigma_v2: float
    lag: int
    delay_s: float
    lambda_max: float
    signal_rms_error: float
    filtered_rms_error: float
    derivative_rms_error: tuple[float, ...]
    innovation_variance: float
    innovation_variance_theory: float
    innovation_autocorrelation: tuple[float, ...]
    cost: float
    inside_bounds: bool
    sigma_v: float
    y_max: float
    t_car_s: float
    order_m: int
    dt_s: float


def sample_signal(
    y_max: float, t_car_s: float, dt_s: float, n_samples: int, order_m: int
) -> np.ndarray:
    """Noise-free Eq. 16 signal and its derivatives 1..m, shape (n_samples, m+1).

    x(t) = 0.25 Y_max (1 - cos w t)^2 = Y_max (3/8 - cos(w t)/2 + cos(2 w t)/8),
    w = 2 pi / T_car, differentiated term by term.
    """
    t = np.arange(n_samples) * dt_s
    w = 2.0 * math.pi / t_car_s
    out = np.empty((n_samples, order_m + 1))
    for i in range(order_m + 1):
        # d^i/dt^i cos(a t) = a^i cos(a t + i pi / 2)
        c1 = w**i * np.cos(w * t + i * math.pi / 2)
        c2 = (2 * w) ** i * np.cos(2 * w * t + i * math.pi / 2)
        out[:, i] = y_max * ((0.375 if i == 0 else 0.0) - 0.5 * c1 + 0.125 * c2)
    return out


def innovations(model: ChainModel, y: np.ndarray) -> np.ndarray:
    """Innovations r(k) = y(k) - C Phi X(k-1|k-1) of the steady-state filter on y (N,),
    started like the smoother (X(0|0) = (y(0), 0, ..), r(0) = 0)."""
    return _ChainBank([model], 0).filter(y[:, None])[1][:, 0]


def _autocorrelation(r: np.ndarray, n_lags: int) -> np.ndarray:
    N = r.size
    return np.array([np.dot(r[: N - tau], r[tau:]) / N for tau in range(n_lags + 1)])


def _check_search(n_lags: int, rho_bounds: tuple[float, float]) -> None:
    if isinstance(n_lags, bool) or not isinstance(n_lags, int) or not 0 <= n_lags <= 100:
        raise ValueError(f"n_lags must be an integer within [0, 100], got {n_lags!r}")
    lo, hi = rho_bounds
    if not (0 < lo < hi and math.isfinite(hi)):
        raise ValueError(f"rho_bounds must satisfy 0 < low < high, got {rho_bounds!r}")


def match_process_noise(
    y: np.ndarray,
    order_m: int,
    dt_s: float,
    sigma_v: float,
    *,
    skip: int = 0,
    n_lags: int = 0,
    rho_bounds: tuple[float, float] = (1e-16, 1e-1),
) -> tuple[float, float, bool]:
    """Variance matching on any recorded signal y (N,): the q minimising J(q).

    The innovations of the first ``skip`` samples (the start-up) are left out.
    Returns (q, J(q), inside), ``inside`` False when the minimum sits on a bound of
    the search (no match within ``rho_bounds``).
    """
    _check_search(n_lags, rho_bounds)
    y = np.asarray(y, dtype=float)
    if y.ndim != 1 or y.size < skip + n_lags + 10:
        raise ValueError(f"y must be 1-D with more than skip + n_lags + 10 samples, "
                         f"got shape {y.shape}")
    scale = dt_s ** (2 * order_m + 1) / sigma_v**2

    def cost(log_rho: float) -> float:
        model = chain_model(order_m, dt_s, math.exp(log_rho) / scale, sigma_v,
                            riccati="doubling")
        c = _autocorrelation(innovations(model, y)[skip:], n_lags)
        gap = (c - np.r_[model.S, np.zeros(n_lags)]) / model.S
        return float(gap @ gap)

    lo, hi = math.log(rho_bounds[0]), math.log(rho_bounds[1])
    grid = np.linspace(lo, hi, 31)  # two points per decade of rho
    costs = [cost(g) for g in grid]
    i = int(np.argmin(costs))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    import scipy.optimize  # here: the service imports this module but never tunes

    best = scipy.optimize.minimize_scalar(cost, bounds=(a, b), method="bounded",
                                          options={"xatol": 1e-4})
    if best.fun <= costs[i]:
        log_rho, j = float(best.x), float(best.fun)
    else:
        log_rho, j = float(grid[i]), float(costs[i])
    inside = (hi - lo) * 1e-3 < log_rho - lo and (hi - lo) * 1e-3 < hi - log_rho
    return math.exp(log_rho) / scale, j, inside


def tune_process_noise(
    sigma_v: float,
    y_max: float,
    t_car_s: float,
    order_m: int,
    dt_s: float,
    rng: np.random.Generator,
    *,
    n_periods: int = 40,
    n_lags: int = 0,
    rho_bounds: tuple[float, float] = (1e-16, 1e-1),
    lag: int | None = None,
) -> TuneResult:
    """Choose q for a sensor of noise ``sigma_v`` from the Eq. 16 sample signal.

    ``y_max`` and ``sigma_v`` in the signal's unit, ``t_car_s`` and ``dt_s`` in s;
    ``rng`` draws the noise (seed it for a reproducible result). The signal lasts
    ``n_periods`` periods T_car; the first period (the start-up) is left out of the
    statistics. The match is a statistic of the noise: with 40 periods the tuned q
    varies by about +-20 % from seed to seed (the lag by at most one sample).
    q is searched over q T^(2m+1) / sigma_v^2 within ``rho_bounds``; the cost J(q)
    is described in the module docstring. ``lag`` None reports the
    paper's rule for the tuned q.
    """
    for name, value in (("sigma_v", sigma_v), ("y_max", y_max), ("t_car_s", t_car_s),
                        ("dt_s", dt_s)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if isinstance(n_periods, bool) or not isinstance(n_periods, int) or not 2 <= n_periods:
        raise ValueError(f"n_periods must be an integer >= 2, got {n_periods!r}")
    _check_search(n_lags, rho_bounds)
    if t_car_s < 20 * dt_s:
        raise ValueError(f"t_car_s must be at least 20 samples (20 dt_s), got {t_car_s!r}")
    chain_model(order_m, dt_s, 1.0, sigma_v)  # validates order_m
    n = round(n_periods * t_car_s / dt_s)
    truth = sample_signal(y_max, t_car_s, dt_s, n, order_m)
    y = truth[:, 0] + rng.normal(0.0, sigma_v, n)
    skip = round(t_car_s / dt_s)
    q, j, inside = match_process_noise(y, order_m, dt_s, sigma_v, skip=skip, n_lags=n_lags,
                                       rho_bounds=rho_bounds)
    model = chain_model(order_m, dt_s, q, sigma_v)
    L = model.lag_rule if lag is None else lag
    smoother = FixedLagSmoother(order_m, dt_s, q, sigma_v, 1, lag=L)
    est = smoother.smooth(y[:, None])[:, 0, :]  # row i = sample i
    start = max(skip, 3 * max(L, model.lag_rule))
    err = est[start:] - truth[start : n - L]
    xf, r = smoother.filter(y[:, None])
    c = _autocorrelation(r[skip:, 0], 10)
    fil_err = xf[start:, 0, 0] - truth[start:, 0]
    return TuneResult(
        q=q,
        q_over_sigma_v2=q / sigma_v**2,
        lag=L,
        delay_s=L * dt_s,
        lambda_max=model.lambda_max,
        signal_rms_error=float(np.sqrt(np.mean(err[:, 0] ** 2))),
        filtered_rms_error=float(np.sqrt(np.mean(fil_err**2))),
        derivative_rms_error=tuple(float(v) for v in np.sqrt(np.mean(err[:, 1:] ** 2, axis=0))),
        innovation_variance=float(c[0]),
        innovation_variance_theory=float(model.S),
        innovation_autocorrelation=tuple(float(v) for v in c / c[0]),
        cost=j,
        inside_bounds=inside,
        sigma_v=float(sigma_v),
        y_max=float(y_max),
        t_car_s=float(t_car_s),
        order_m=int(order_m),
        dt_s=float(dt_s),
    )
