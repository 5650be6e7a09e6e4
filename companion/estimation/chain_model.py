"""Integrator-chain signal model and its steady-state Kalman filter (paper Sec. II).

A signal x(t) and its first m derivatives form the state X = (x, x', ..., x^(m));
the (m+1)-th derivative is white noise of spectral density q (the paper's sigma_w),
the measurement is y = x + v with v white of variance sigma_v^2 (Eqs. 12-15):

- Phi = exp(A T), Phi[i][j] = T^(j-i) / (j-i)! for j >= i (Eq. 14);
- Q = q Qbar, Qbar[i][j] = T^(2m+3-i-j) / ((m+1-i)! (m+1-j)! (2m+3-i-j)), i, j = 1..m+1
  (Fioretti and Jetto);
- C = (1, 0, ..., 0), R = sigma_v^2.

The gains are constant: the steady-state solution of the filter Riccati equation
(scipy's solve_discrete_are, structured doubling as the fallback),
fixed before flight as the paper does. They depend on q and sigma_v only through
the ratio rho = q T^(2m+1) / sigma_v^2: the Riccati equation is solved in the scaled
state x_i T^i (all components in signal units), where it is well conditioned even
at rho ~ 1e-6, and the result is scaled back.

The fixed-lag smoother of the paper augments the state with the previous L states
(Phi*, Q*, C*). Its steady-state gain has the block form (K_0; K_1; ...; K_L):
K_0 = K is the filter gain and, with P the steady-state prediction covariance,
A = Phi (I - K C) and S = C P C^T + R the innovation variance,

    K_j = P (A^T)^j C^T / S,

the gain of the innovation r(k) on the estimate of X(k - j). The smoothed estimate
is then X(k-L | k) = X(k-L | k-L) + sum_{j=1..L} K_j r(k-L+j), which needs only the
last L innovations and the filtered state of L steps ago.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

MAX_ORDER = 8  # beyond this the scaled Riccati problem stops being well conditioned


def transition_matrix(order_m: int, dt_s: float) -> np.ndarray:
    """Phi = exp(A T) of the integrator chain of order m (Eq. 14), (m+1, m+1)."""
    n = order_m + 1
    Phi = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            Phi[i, j] = dt_s ** (j - i) / math.factorial(j - i)
    return Phi


def process_noise_unit(order_m: int, dt_s: float) -> np.ndarray:
    """Qbar of Fioretti and Jetto, Q = q Qbar, (m+1, m+1) (paper below Eq. 14).

    Qbar[i][j] = T^(2m+3-i-j) / ((m+1-i)! (m+1-j)! (2m+3-i-j)) with 1-based i, j:
    the covariance over one sample of the state driven by white noise of unit
    spectral density on the (m+1)-th derivative.
    """
    n = order_m + 1
    Qbar = np.empty((n, n))
    for i in range(1, n + 1):
        for j in range(1, n + 1):
            p = 2 * order_m + 3 - i - j
            Qbar[i - 1, j - 1] = dt_s**p / (
                math.factorial(order_m + 1 - i) * math.factorial(order_m + 1 - j) * p
            )
    return Qbar


def observation_matrix(order_m: int) -> np.ndarray:
    """C = (1, 0, ..., 0) of Eq. 15, shape (1, m+1)."""
    C = np.zeros((1, order_m + 1))
    C[0, 0] = 1.0
    return C


def lag_rule(lambda_max: float) -> int:
    """The paper's smoother lag L = int(1 / |ln lambda_max|) (Sec. II, 'Online
    Implementation'); 0 when the filter has no memory (lambda_max ~ 0)."""
    if not 0.0 < lambda_max < 1.0:
        return 0
    return int(1.0 / abs(math.log(lambda_max)))


def _scaled_riccati_doubling(Phi_s: np.ndarray, Q_s: np.ndarray) -> np.ndarray:
    """Structured doubling (Chu, Fan and Lin 2005) for P = Phi P (I + G P)^-1 Phi^T + Q,
    G = C^T C (R = 1): quadratic convergence, a dozen 4x4 solves, no LAPACK Schur
    or QZ step (those are slow for tiny matrices on a busy multi-threaded BLAS)."""
    n = Phi_s.shape[0]
    A = Phi_s.T.copy()
    G = np.zeros((n, n))
    G[0, 0] = 1.0
    H = Q_s.copy()
    eye = np.eye(n)
    for _ in range(200):
        W = eye + G @ H
        WA = np.linalg.solve(W, A)
        WG = np.linalg.solve(W, G)
        H_new = H + A.T @ H @ WA
        G = G + A @ WG @ A.T
        A = A @ WA
        done = np.max(np.abs(H_new - H)) <= 1e-15 * np.max(np.abs(H_new))
        H = H_new
        if done:
            break
    return 0.5 * (H + H.T)


def _riccati_residual(P: np.ndarray, Phi_s: np.ndarray, Q_s: np.ndarray) -> float:
    Pc = P[:, 0:1]
    rhs = Phi_s @ (P - (Pc @ Pc.T) / (P[0, 0] + 1.0)) @ Phi_s.T + Q_s
    return float(np.max(np.abs(rhs - P)) / max(np.max(np.abs(P)), 1e-300))


def _usable(P: np.ndarray | None, Phi_s: np.ndarray, Q_s: np.ndarray) -> bool:
    return (P is not None and bool(np.all(np.isfinite(P)))
            and _riccati_residual(P, Phi_s, Q_s) <= 1e-9)


def solve_scaled_prediction_covariance(
    order_m: int, rho: float, method: str = "dare"
) -> np.ndarray:
    """Steady-state prediction covariance P / sigma_v^2 in the scaled state x_i T^i.

    Scaled model: Phi_s[i][j] = 1/(j-i)!, Q_s = rho Qbar(T = 1), R = 1.
    ``method`` "dare": ``scipy.linalg.solve_discrete_are``; "doubling": the structured
    doubling iteration (what the tuner's inner loop uses: the same numbers to
    ~1e-13, many times faster for these tiny matrices). When scipy's solver fails
    or leaves a Riccati residual above 1e-9, the doubling iteration is the fallback.
    """
    if method not in ("dare", "doubling"):
        raise ValueError(f"method must be 'dare' or 'doubling', got {method!r}")
    Phi_s = transition_matrix(order_m, 1.0)
    Q_s = rho * process_noise_unit(order_m, 1.0)
    P = None
    if method == "dare":
        C = observation_matrix(order_m)
        try:
            P = scipy.linalg.solve_discrete_are(Phi_s.T, C.T, Q_s, np.ones((1, 1)))
            P = 0.5 * (P + P.T)
        except (np.linalg.LinAlgError, ValueError):
            P = None
    if not _usable(P, Phi_s, Q_s):
        P = _scaled_riccati_doubling(Phi_s, Q_s)
    return P


@dataclass(frozen=True, slots=True)
class ChainModel:
    """The integrator-chain model of order m with its steady-state Kalman filter.

    ``P`` is the steady-state prediction covariance P(k|k-1), ``P_post`` the filtered
    one P(k|k), ``K`` the filter gain (x(k|k) = Phi x(k-1|k-1) + K r(k)), ``S`` the
    innovation variance C P C^T + R, ``D = Phi - K C Phi`` the filter dynamic matrix.
    """

    order_m: int
    dt_s: float
    q: float
    sigma_v: float
    Phi: np.ndarray  # (m+1, m+1)
    Qbar: np.ndarray  # (m+1, m+1)
    Q: np.ndarray  # (m+1, m+1), q Qbar
    C: np.ndarray  # (1, m+1)
    R: float  # sigma_v^2
    P: np.ndarray  # (m+1, m+1)
    P_post: np.ndarray  # (m+1, m+1)
    K: np.ndarray  # (m+1,)
    S: float
    D: np.ndarray  # (m+1, m+1)
    lambda_max: float
    lag_rule: int

    @property
    def rho(self) -> float:
        """q T^(2m+1) / sigma_v^2: the one number the gains depend on."""
        return self.q * self.dt_s ** (2 * self.order_m + 1) / self.sigma_v**2

    def fixed_lag_gains(self, lag: int) -> np.ndarray:
        """Gains K_0..K_L of the steady-state fixed-lag smoother, shape (L+1, m+1).

        Row j weighs the innovation r(k) into the estimate of X(k-j); row 0 is K.
        Identical to the steady-state gain of the Kalman filter on the paper's
        augmented state (Phi*, Q*, C*), read block by block.
        """
        scale = self.dt_s ** np.arange(self.order_m + 1)
        P_s = self.P * np.outer(scale, scale) / self.R
        K_s = self.K * scale
        Phi_s = transition_matrix(self.order_m, 1.0)
        A_s = Phi_s.copy()
        A_s[:, 0] -= Phi_s @ K_s  # Phi_s (I - K_s C)
        S_s = P_s[0, 0] + 1.0
        gains = np.empty((lag + 1, self.order_m + 1))
        g = np.eye(1, self.order_m + 1).ravel()  # (A^T)^j C^T, built recursively
        for j in range(lag + 1):
            gains[j] = (P_s @ g) / S_s / scale
            g = A_s.T @ g
        return gains

    def smoothed_covariance(self, lag: int) -> np.ndarray:
        """Steady-state error covariance of X(k-L | k), (m+1, m+1): each later
        innovation removes K_j S K_j^T from P_post."""
        gains = self.fixed_lag_gains(lag)
        return self.P_post - self.S * (gains[1:].T @ gains[1:])


def chain_model(
    order_m: int, dt_s: float, q: float, sigma_v: float, *, riccati: str = "dare"
) -> ChainModel:
    """Build the model and its steady-state filter; arguments are validated.
    ``riccati`` picks the solver (see ``solve_scaled_prediction_covariance``)."""
    if isinstance(order_m, bool) or not isinstance(order_m, int | np.integer):
        raise ValueError(f"order_m must be an integer, got {order_m!r}")
    if not 0 <= order_m <= MAX_ORDER:
        raise ValueError(f"order_m must be within [0, {MAX_ORDER}], got {order_m}")
    for name, value in (("dt_s", dt_s), ("q", q), ("sigma_v", sigma_v)):
        if not isinstance(value, int | float | np.floating | np.integer) or isinstance(
            value, bool
        ):
            raise ValueError(f"{name} must be a number, got {value!r}")
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    if riccati not in ("dare", "doubling"):
        raise ValueError(f"riccati must be 'dare' or 'doubling', got {riccati!r}")
    order_m = int(order_m)
    dt_s, q, sigma_v = float(dt_s), float(q), float(sigma_v)
    n = order_m + 1
    R = sigma_v**2
    rho = q * dt_s ** (2 * order_m + 1) / R
    if not (math.isfinite(rho) and rho > 0.0):
        raise ValueError(f"q * dt_s^(2m+1) / sigma_v^2 must be finite and > 0, got {rho!r}")
    P_s = solve_scaled_prediction_covariance(order_m, rho, riccati)
    scale = dt_s ** np.arange(n)
    inv = 1.0 / scale
    P = P_s * np.outer(inv, inv) * R
    S = R * (P_s[0, 0] + 1.0)
    K = (P_s[:, 0] / (P_s[0, 0] + 1.0)) * inv
    P_post = P - S * np.outer(K, K)
    Phi = transition_matrix(order_m, dt_s)
    C = observation_matrix(order_m)
    D = Phi - np.outer(K, C @ Phi)
    # Eigenvalues from the scaled D (similar to D, far better conditioned).
    Phi_s = transition_matrix(order_m, 1.0)
    K_s = K * scale
    D_s = Phi_s - np.outer(K_s, Phi_s[0])
    lambda_max = float(np.max(np.abs(np.linalg.eigvals(D_s))))
    Qbar = process_noise_unit(order_m, dt_s)
    return ChainModel(
        order_m=order_m,
        dt_s=dt_s,
        q=q,
        sigma_v=sigma_v,
        Phi=Phi,
        Qbar=Qbar,
        Q=q * Qbar,
        C=C,
        R=R,
        P=P,
        P_post=P_post,
        K=K,
        S=S,
        D=D,
        lambda_max=lambda_max,
        lag_rule=lag_rule(lambda_max),
    )
