"""The third-order series predictor (Eq. 6) and its second-order truncation.

    x_F = s - k1^2 s^3/6,  y_F = k1 s^2/2 + (dk1/ds) s^3/6,  z_F = k1 k2 s^3/6

accurate to O(s^4) for any smooth path from the intrinsics at the start point
(k1, k2, dk1/ds at t0); used for short-term prediction in transients. The
second-order form (x_F = s, y_F = k1 s^2/2, z_F = 0) is the osculating parabola the
cones of Eq. 17 are traced with. In time, Eq. 6 is taken along the arc length flown to
third order (``arc_length_coefficients``): V h, the steady flight's, is only first order.
"""

from __future__ import annotations

import numpy as np

from companion.prediction.helix import SMALL_N, _into


def arc_length_coefficients(speed_mps: float, accel_t_mps2: float, agility_t_mps3: float,
                            k1_per_m: float) -> tuple[float, float, float]:
    """(c1, c2, c3) of the arc length flown in the time h from t0 to third order,
    s(h) = c1 h + c2 h^2 + c3 h^3: s' = V, s'' = a_t = a . t and s''' = A_t + k1^2 V^3
    (A_t = A . t, A the agility vector: d(a . t)/dt = A . t + a . dt/dt, and
    a . dt/dt = |a_n|^2 / V = k1^2 V^3).

    Eq. 7 takes Eq. 6 at s(t - t0); s = V h, the steady flight's, drops a_t: Eq. 6 is then
    first-order in time along the path (1 m off at 0.5 s and 17 m at 2 s in a turn
    speeding up at 4.7 m/s^2, worse than the constant-acceleration baseline). At
    constant speed (a_t = 0, A_t = -k1^2 V^3) it is V h exactly."""
    V = float(speed_mps)
    k1 = float(k1_per_m)
    return V, 0.5 * float(accel_t_mps2), (float(agility_t_mps3) + k1 * k1 * V * V * V) / 6.0


def arc_length_m(coefficients: tuple[float, float, float], h_s):
    """s(h) = c1 h + c2 h^2 + c3 h^3 of ``arc_length_coefficients`` at the times ``h_s``
    from t0 (a float or an array)."""
    c1, c2, c3 = coefficients
    return h_s * (c1 + h_s * (c2 + h_s * c3))


def arc_speed_mps(coefficients: tuple[float, float, float], h_s):
    """ds/dh = c1 + 2 c2 h + 3 c3 h^2, the speed along the path at the times ``h_s``."""
    c1, c2, c3 = coefficients
    return c1 + h_s * (2.0 * c2 + 3.0 * h_s * c3)


def series_frenet(k1_per_m: float, k2_per_m: float, dk1_ds_per_m2: float, s_m: np.ndarray,
                  out: np.ndarray | None = None) -> np.ndarray:
    """Eq. 6 at arc lengths ``s_m`` ``(H,)`` -> ``(H, 3)`` (written into ``out`` when given)."""
    s = np.asarray(s_m, dtype=np.float64)
    if s.ndim == 1 and s.size <= SMALL_N:  # plain floats, the same operations
        k1, k2, dk1 = float(k1_per_m), float(k2_per_m), float(dk1_ds_per_m2)
        kk, k12, hk1 = k1 * k1, k1 * k2, 0.5 * k1
        vals: list[float] = []
        for si in s.tolist():
            s2 = si * si
            s3 = s2 * si / 6.0
            vals += (si - kk * s3, hk1 * s2 + dk1 * s3, k12 * s3)
        return _into(vals, s.size, out)
    s2 = s * s
    s3 = s2 * s / 6.0
    if out is None:
        out = np.empty((*s.shape, 3))
    out[..., 0] = s - k1_per_m * k1_per_m * s3
    out[..., 1] = 0.5 * k1_per_m * s2 + dk1_ds_per_m2 * s3
    out[..., 2] = k1_per_m * k2_per_m * s3
    return out


def series_ned_on_grid(k1_per_m: float, k2_per_m: float, dk1_ds_per_m2: float,
                       arc_coefficients: tuple[float, float, float], frame,
                       h_powers: np.ndarray, weight: np.ndarray | None = None) -> np.ndarray:
    """Eq. 6 along the arc length s(h) of ``arc_coefficients`` (``arc_length_m``), rotated
    from the Frenet axes into the frame of the triad ``frame`` (rows t, n, b): (M, 3) at
    the times whose powers h, h^2, h^3 are the rows of ``h_powers`` (3, M), each point
    times ``weight`` (M,) when given.

    ``series_frenet(k1, k2, dk1, arc_length_m(arc, h)) @ frame`` to rounding, as one
    product [s, s^2, s^3]^T (C @ frame), C the powers' coefficients in x_F, y_F, z_F: a long
    grid (the ground-proximity path) costs a few array operations, not one per term."""
    k1, k2, dk1 = float(k1_per_m), float(k2_per_m), float(dk1_ds_per_m2)
    (t0, t1, t2), (n0, n1, n2), (b0, b1, b2) = frame
    hk1, c3x, c3y, c3z = 0.5 * k1, -k1 * k1 / 6.0, dk1 / 6.0, k1 * k2 / 6.0
    # rows: s -> t; s^2 -> (k1/2) n; s^3 -> -(k1^2/6) t + (dk1/6) n + (k1 k2/6) b
    rot = np.array(((t0, t1, t2),
                    (hk1 * n0, hk1 * n1, hk1 * n2),
                    (c3x * t0 + c3y * n0 + c3z * b0, c3x * t1 + c3y * n1 + c3z * b1,
                     c3x * t2 + c3y * n2 + c3z * b2)))
    c1, c2, c3 = arc_coefficients
    powers = np.empty(h_powers.shape)  # s, s^2, s^3
    s = powers[0]
    np.matmul((float(c1), float(c2), float(c3)), h_powers, out=s)
    np.multiply(s, s, out=powers[1])
    np.multiply(powers[1], s, out=powers[2])
    if weight is not None:
        powers *= weight
    return np.matmul(powers.T, rot)


def series_frenet_tangent(k1_per_m: float, k2_per_m: float, dk1_ds_per_m2: float,
                          s_m: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """d/ds of Eq. 6: (1 - k1^2 s^2/2, k1 s + (dk1/ds) s^2/2, k1 k2 s^2/2)."""
    s = np.asarray(s_m, dtype=np.float64)
    if s.ndim == 1 and s.size <= SMALL_N:  # plain floats, the same operations
        k1, k2, dk1 = float(k1_per_m), float(k2_per_m), float(dk1_ds_per_m2)
        kk, k12 = k1 * k1, k1 * k2
        vals: list[float] = []
        for si in s.tolist():
            s2 = 0.5 * si * si
            vals += (1.0 - kk * s2, k1 * si + dk1 * s2, k12 * s2)
        return _into(vals, s.size, out)
    s2 = 0.5 * s * s
    if out is None:
        out = np.empty((*s.shape, 3))
    out[..., 0] = 1.0 - k1_per_m * k1_per_m * s2
    out[..., 1] = k1_per_m * s + dk1_ds_per_m2 * s2
    out[..., 2] = k1_per_m * k2_per_m * s2
    return out


def series_ned_floats(k1_per_m: float, k2_per_m: float, dk1_ds_per_m2: float,
                      s_m: list[float], t, n, b) -> tuple[list[float], list[float]]:
    """``series_frenet`` and ``series_frenet_tangent`` at a few arc lengths (a list of
    floats), rotated from the Frenet axes (x t + y n + z b, ``t, n, b`` float triples)
    into the frame of the triad: flat lists of 3 H floats, positions and unit tangents.
    Plain floats: the live output step makes no array for them."""
    k1, k2, dk1 = float(k1_per_m), float(k2_per_m), float(dk1_ds_per_m2)
    kk, k12, hk1 = k1 * k1, k1 * k2, 0.5 * k1
    t0, t1, t2 = t
    n0, n1, n2 = n
    b0, b1, b2 = b
    pos: list[float] = []
    tan: list[float] = []
    for si in s_m:
        s2 = si * si
        s3 = s2 * si / 6.0
        x, y, z = si - kk * s3, hk1 * s2 + dk1 * s3, k12 * s3
        pos += (x * t0 + y * n0 + z * b0, x * t1 + y * n1 + z * b1, x * t2 + y * n2 + z * b2)
        h2 = 0.5 * s2
        x, y, z = 1.0 - kk * h2, k1 * si + dk1 * h2, k12 * h2
        tan += (x * t0 + y * n0 + z * b0, x * t1 + y * n1 + z * b1, x * t2 + y * n2 + z * b2)
    return pos, tan


def second_order_frenet(k1_per_m: float, s_m: np.ndarray) -> np.ndarray:
    """Eq. 6 without its third-order terms: (s, k1 s^2/2, 0)."""
    s = np.asarray(s_m, dtype=np.float64)
    out = np.zeros((*s.shape, 3))
    out[..., 0] = s
    out[..., 1] = 0.5 * k1_per_m * s * s
    return out


def straight_frenet(s_m: np.ndarray) -> np.ndarray:
    """The straight-line prediction along t: (s, 0, 0)."""
    s = np.asarray(s_m, dtype=np.float64)
    out = np.zeros((*s.shape, 3))
    out[..., 0] = s
    return out
