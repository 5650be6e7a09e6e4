"""Predictors the Frenet method has to beat, all from the state at t0, NED.

- straight: constant velocity, R + V h;
- const_accel: constant acceleration, R + V h + a h^2/2;
- circular: circular flight-path continuation as in tunnel-in-the-sky displays: a
  horizontal circle at the heading rate psi' = (q sin phi + r cos phi)/cos theta
  (gyros and attitude), at the current ground speed and track, plus the current
  climb rate.
"""

from __future__ import annotations

import numpy as np

from companion.prediction.helix import SMALL_N, helix_functions, helix_functions_float


def straight_line(pos0_ned_m: np.ndarray, vel_ned_mps: np.ndarray, horizons_s: np.ndarray
                  ) -> np.ndarray:
    """R + V h, ``(H, 3)``."""
    h = np.asarray(horizons_s, dtype=np.float64)
    return pos0_ned_m + h[:, None] * vel_ned_mps


def constant_acceleration(pos0_ned_m: np.ndarray, vel_ned_mps: np.ndarray,
                          acc_ned_mps2: np.ndarray, horizons_s: np.ndarray) -> np.ndarray:
    """R + V h + a h^2/2, ``(H, 3)``."""
    h = np.asarray(horizons_s, dtype=np.float64)[:, None]
    return pos0_ned_m + h * vel_ned_mps + (0.5 * h * h) * acc_ned_mps2


def circular_continuation(pos0_ned_m: np.ndarray, vel_ned_mps: np.ndarray,
                          turn_rate_radps: float, horizons_s: np.ndarray) -> np.ndarray:
    """Horizontal circle at heading rate ``turn_rate_radps`` (positive: turning right, N to E)
    with the current horizontal velocity, plus the current vertical speed, ``(H, 3)``.

    Exact to rounding for any turn rate, including 0 (a straight line).
    """
    h = np.asarray(horizons_s, dtype=np.float64)
    if h.ndim == 1 and h.size <= SMALL_N:  # plain floats, the same operations
        p0, p1, p2 = float(pos0_ned_m[0]), float(pos0_ned_m[1]), float(pos0_ned_m[2])
        vn, ve, vd = float(vel_ned_mps[0]), float(vel_ned_mps[1]), float(vel_ned_mps[2])
        rate = float(turn_rate_radps)
        vals: list[float] = []
        for hi in h.tolist():
            u = rate * hi
            f2, _, sinc = helix_functions_float(u)
            S = hi * sinc
            Cc = hi * u * f2
            vals += (p0 + vn * S - ve * Cc, p1 + ve * S + vn * Cc, p2 + vd * hi)
        return np.array(vals).reshape(h.size, 3)
    u = turn_rate_radps * h
    f2, _, sinc = helix_functions(u)
    S = h * sinc  # sin(w h)/w
    Cc = h * u * f2  # (1 - cos(w h))/w
    vn, ve, vd = float(vel_ned_mps[0]), float(vel_ned_mps[1]), float(vel_ned_mps[2])
    out = np.empty((h.size, 3))
    out[:, 0] = pos0_ned_m[0] + vn * S - ve * Cc
    out[:, 1] = pos0_ned_m[1] + ve * S + vn * Cc
    out[:, 2] = pos0_ned_m[2] + vd * h
    return out
