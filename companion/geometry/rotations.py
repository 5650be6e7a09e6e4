"""Rotations between the local NED frame and the body FRD frame.

Conventions (DESIGN §2): NED x north, y east, z down; body x forward, y right, z down.
Attitude is the 3-2-1 Euler sequence (yaw psi about z, then pitch theta about the new
y, then roll phi about the new x) that takes NED onto body, as MAVLink ATTITUDE reports
it. ``R_ned_from_body`` is the paper's L_IB: ``v_ned = R_ned_from_body @ v_body``;
its transpose is L_BI.

Every function takes one sample (``(3,)``) or many (``(N, 3)``, time first) and
returns the matching shape (``(3, 3)`` or ``(N, 3, 3)``).
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap_pi(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle (or array of angles) into [-pi, pi)."""
    return (angle_rad + math.pi) % TWO_PI - math.pi


def R_ned_from_body(euler_rad: np.ndarray) -> np.ndarray:
    """L_IB from 3-2-1 Euler angles (roll, pitch, yaw) in rad: R = Rz(yaw) Ry(pitch) Rx(roll).

    ``euler_rad`` is ``(3,)`` or ``(N, 3)``; the result is ``(3, 3)`` or ``(N, 3, 3)``.
    """
    e = np.asarray(euler_rad, dtype=np.float64)
    if e.shape[-1] != 3:
        raise ValueError(f"euler_rad: expected shape (3,) or (N, 3), got {e.shape}")
    sr, cr = np.sin(e[..., 0]), np.cos(e[..., 0])
    sp, cp = np.sin(e[..., 1]), np.cos(e[..., 1])
    sy, cy = np.sin(e[..., 2]), np.cos(e[..., 2])
    R = np.empty((*e.shape[:-1], 3, 3))
    R[..., 0, 0] = cp * cy
    R[..., 0, 1] = sr * sp * cy - cr * sy
    R[..., 0, 2] = cr * sp * cy + sr * sy
    R[..., 1, 0] = cp * sy
    R[..., 1, 1] = sr * sp * sy + cr * cy
    R[..., 1, 2] = cr * sp * sy - sr * cy
    R[..., 2, 0] = -sp
    R[..., 2, 1] = sr * cp
    R[..., 2, 2] = cr * cp
    return R


def R_ned_from_body_floats(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """L_IB of one attitude as 9 floats, row major: the per-sample form of ``R_ned_from_body``."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    sy, cy = math.sin(yaw), math.cos(yaw)
    return (cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy,
            cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy,
            -sp, sr * cp, cr * cp)


def R_ned_from_body_quat(q_wxyz: np.ndarray) -> np.ndarray:
    """L_IB from the attitude quaternion (w, x, y, z), MAVLink ATTITUDE_QUATERNION order.

    The quaternion rotates body vectors into NED (1, 0, 0, 0 is the null rotation).
    It is normalised first, so a slightly non-unit quaternion still gives a rotation.
    ``q_wxyz`` is ``(4,)`` or ``(N, 4)``.
    """
    q = np.asarray(q_wxyz, dtype=np.float64)
    if q.shape[-1] != 4:
        raise ValueError(f"q_wxyz: expected shape (4,) or (N, 4), got {q.shape}")
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[..., 0, 1] = 2.0 * (x * y - w * z)
    R[..., 0, 2] = 2.0 * (x * z + w * y)
    R[..., 1, 0] = 2.0 * (x * y + w * z)
    R[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[..., 1, 2] = 2.0 * (y * z - w * x)
    R[..., 2, 0] = 2.0 * (x * z - w * y)
    R[..., 2, 1] = 2.0 * (y * z + w * x)
    R[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


def euler_from_R_ned_from_body(R: np.ndarray) -> np.ndarray:
    """3-2-1 Euler angles (roll, pitch, yaw) in rad of L_IB; yaw and roll in [-pi, pi].

    At pitch = ±90 deg roll and yaw are not separable; the split is then arbitrary.
    """
    R = np.asarray(R, dtype=np.float64)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def quat_from_euler(euler_rad: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of 3-2-1 Euler angles, the inverse of ``R_ned_from_body_quat``."""
    e = np.asarray(euler_rad, dtype=np.float64)
    hr, hp, hy = 0.5 * e[..., 0], 0.5 * e[..., 1], 0.5 * e[..., 2]
    cr, sr = np.cos(hr), np.sin(hr)
    cp, sp = np.cos(hp), np.sin(hp)
    cy, sy = np.cos(hy), np.sin(hy)
    return np.stack([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy], axis=-1)


def euler_rates_from_body_rates(euler_rad: np.ndarray, omega_body_radps: np.ndarray
                                ) -> np.ndarray:
    """3-2-1 Euler angle rates (roll, pitch, yaw rates) from body rates (p, q, r), rad/s.

    phi' = p + (q sin phi + r cos phi) tan theta; theta' = q cos phi - r sin phi;
    psi' = (q sin phi + r cos phi) / cos theta. Singular at pitch = ±90 deg.
    """
    e = np.asarray(euler_rad, dtype=np.float64)
    w = np.asarray(omega_body_radps, dtype=np.float64)
    sr, cr = np.sin(e[..., 0]), np.cos(e[..., 0])
    cp, tp = np.cos(e[..., 1]), np.tan(e[..., 1])
    p, q, r = w[..., 0], w[..., 1], w[..., 2]
    qr = q * sr + r * cr
    return np.stack([p + qr * tp, q * cr - r * sr, qr / cp], axis=-1)


def turn_rate_radps(roll: float, pitch: float, q_radps: float, r_radps: float) -> float:
    """Heading (yaw) rate psi' = (q sin phi + r cos phi) / cos theta of one sample, rad/s.

    The turn rate of circular flight-path continuation (tunnel-in-the-sky predictors).
    Returns 0 when |cos theta| < 1e-6 (vertical attitude, heading undefined).
    """
    cp = math.cos(pitch)
    if abs(cp) < 1e-6:
        return 0.0
    return (q_radps * math.sin(roll) + r_radps * math.cos(roll)) / cp


def pitch_rate_radps(roll: float, q_radps: float, r_radps: float) -> float:
    """Euler pitch rate theta' = q cos phi - r sin phi of one sample, rad/s: the nose's
    climb rate; 0 in a coordinated level turn and in a roll about the body x axis."""
    return q_radps * math.cos(roll) - r_radps * math.sin(roll)


def quat_from_euler_floats(roll: float, pitch: float, yaw: float
                           ) -> tuple[float, float, float, float]:
    """``quat_from_euler`` of one attitude: the unit quaternion (w, x, y, z) as 4 floats."""
    hr, hp, hy = 0.5 * roll, 0.5 * pitch, 0.5 * yaw
    cr, sr = math.cos(hr), math.sin(hr)
    cp, sp = math.cos(hp), math.sin(hp)
    cy, sy = math.cos(hy), math.sin(hy)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def euler_from_quat_floats(w: float, x: float, y: float, z: float
                           ) -> tuple[float, float, float]:
    """3-2-1 Euler angles (roll, pitch, yaw) of a unit quaternion (w, x, y, z); roll and
    yaw in [-pi, pi], pitch in [-pi/2, pi/2].

    From the quaternion's half-angle form: (w + y) + i (x - z) = (c + s) e^(i (roll -
    yaw) / 2) and (w - y) + i (x + z) = (c - s) e^(i (roll + yaw) / 2), with c, s the
    cosine and sine of pitch / 2. Well conditioned at every attitude: the matrix form
    (asin(-R20) for pitch, atan2 of R21, R22 for roll) loses 1e-8 rad of pitch and 1e-7
    of the attitude next to the vertical. There only roll - yaw (nose up) or roll + yaw
    (nose down) is defined; the other comes out as whatever the rounding makes it, and
    the triple is still the attitude.
    """
    ur, ui = w + y, x - z
    vr, vi = w - y, x + z
    half_diff = math.atan2(ui, ur)
    half_sum = math.atan2(vi, vr)
    pitch = 0.5 * math.pi - 2.0 * math.atan2(math.hypot(vr, vi), math.hypot(ur, ui))
    roll = half_sum + half_diff
    yaw = half_sum - half_diff
    return ((roll + math.pi) % TWO_PI - math.pi, pitch, (yaw + math.pi) % TWO_PI - math.pi)


def R_ned_from_body_quat_floats(w: float, x: float, y: float, z: float) -> tuple[float, ...]:
    """``R_ned_from_body_quat`` of one unit quaternion as 9 floats, row major."""
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


def slerp_floats(a: tuple[float, float, float, float], b: tuple[float, float, float, float],
                 frac: float) -> tuple[float, float, float, float]:
    """The attitude a fraction ``frac`` of the way from unit quaternion ``a`` to ``b``
    along the shorter rotation between them, at a constant rate (slerp); ``frac`` > 1
    goes on at that rate (extrapolation).

    A body that turns at a constant body rate between two samples follows exactly this
    path, whatever the attitude: interpolating Euler angles does not (near the vertical,
    0.4 degree off between 50 Hz samples at 1 rad/s). The rotation a^-1 b is taken as
    half-angle atan2(|v|, w), well conditioned for small steps.
    """
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    dw = aw * bw + ax * bx + ay * by + az * bz  # d = conj(a) b, in a's body axes
    dx = aw * bx - ax * bw - ay * bz + az * by
    dy = aw * by + ax * bz - ay * bw - az * bx
    dz = aw * bz - ax * by + ay * bx - az * bw
    if dw < 0.0:  # q and -q are the same attitude: the shorter way
        dw, dx, dy, dz = -dw, -dx, -dy, -dz
    sin_half = math.sqrt(dx * dx + dy * dy + dz * dz)
    if sin_half > 0.0:
        half = frac * math.atan2(sin_half, dw)
        cw, k = math.cos(half), math.sin(half) / sin_half
    else:
        cw, k = 1.0, 0.0
    ex, ey, ez = k * dx, k * dy, k * dz
    return (aw * cw - ax * ex - ay * ey - az * ez, aw * ex + ax * cw + ay * ez - az * ey,
            aw * ey - ax * ez + ay * cw + az * ex, aw * ez + ax * ey - ay * ex + az * cw)


def interpolate_euler_floats(r0: float, p0: float, y0: float, r1: float, p1: float, y1: float,
                            frac: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw a fraction ``frac`` of the way from attitude 0 to attitude 1, by
    ``slerp_floats`` of their quaternions: across the ±pi wraps the short way, and
    through the vertical (where the Euler triple jumps, roll and yaw by about pi) on the
    attitude path. ``frac`` > 1 extrapolates.
    """
    return euler_from_quat_floats(*slerp_floats(quat_from_euler_floats(r0, p0, y0),
                                                quat_from_euler_floats(r1, p1, y1), frac))


def interpolate_euler(e0: np.ndarray, e1: np.ndarray, frac: float) -> np.ndarray:
    """``interpolate_euler_floats`` of two (3,) attitudes, as an array."""
    a = np.asarray(e0, dtype=np.float64)
    b = np.asarray(e1, dtype=np.float64)
    if a.shape != (3,) or b.shape != (3,):
        raise ValueError(f"e0, e1: expected shape (3,), got {a.shape} and {b.shape}")
    return np.array(interpolate_euler_floats(*a.tolist(), *b.tolist(), float(frac)))
