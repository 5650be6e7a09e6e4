"""Frenet frame and intrinsic variables of the c.g. trajectory (Eqs. 1, 2).

From the inertial velocity V, the inertial acceleration a and the agility A = da/dt
(all in one frame: NED or body, the formulas are rotation invariant):

- t = V/|V|;  b = (V x a)/|V x a|;  n = b x t  (= a_n/|a_n|, Eq. 1)
- k1 = |V x a| / |V|^3;  k2 = det(V, a, A) / |V x a|^2                      (Eq. 2)
- dk1/dt = (V x a).(V x A) / (|V x a| |V|^3) - 3 |V x a| (V.a) / |V|^5,
  dk1/ds = (dk1/dt) / |V|   (ds = |V| dt; the paper's "V dk1/dt" is a typo)

Torsion without differentiation (the "gyro" intrinsics): a body that keeps its
attitude relative to the Frenet frame (steady flight: constant alpha and beta)
rotates with the frame's angular velocity V (k2 t + k1 b) (the Darboux vector), so
the body rate gives k2 = (w . V)/|V|^2 without the agility vector.

Degenerate cases give a status, never a NaN (STYLE):
- LOW_SPEED: |V| < min_speed (and always below 1e-6 m/s); the frame is the identity
  and the intrinsics zero.
- STRAIGHT: |a_n| <= straight_accel; n, b and k2 are undefined. The frame is
  (t, ñ, b̃): ñ the unit normal to t in the vertical plane pointing down, b̃ = t x ñ;
  k2 and dk1/ds are 0, k1 = |a_n|/|V|^2 is still reported.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from companion.geometry.cg_kinematics import cross


class FrenetStatus(enum.IntEnum):
    """Validity of a Frenet frame."""

    OK = 0
    STRAIGHT = 1  # |a_n| near zero: frame from the vertical, k2 = 0
    LOW_SPEED = 2  # |V| below min_speed: no frame (identity returned), predict nothing


class FrenetState(NamedTuple):
    """One Frenet frame with its intrinsic variables; vectors as float triples (a named
    tuple: made twice per output on the hot path)."""

    status: FrenetStatus
    speed_mps: float
    t: tuple[float, float, float]
    n: tuple[float, float, float]
    b: tuple[float, float, float]
    a_n_mps2: float  # |a_n|, the normal acceleration
    k1_per_m: float
    k2_per_m: float
    dk1_ds_per_m2: float


_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
_TINY = 1e-200
SPEED_FLOOR_MPS = 1e-6  # below this no frame whatever min_speed says (no underflow)


def straight_normal(t: tuple[float, float, float],
                    down: tuple[float, float, float] = (0.0, 0.0, 1.0)
                    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """ñ (normal to t in the vertical plane, pointing down) and b̃ = t x ñ.

    ``down`` is the unit down vector in the frame of ``t`` ((0, 0, 1) in NED, the
    third row of L_IB in body). For vertical flight the vertical plane is undefined
    and the first frame axis not along t takes the place of ``down``.
    """
    t0, t1, t2 = t
    d0, d1, d2 = down
    # b̃ = (t x d)/|t x d| and ñ = b̃ x t: no cancellation when t is nearly vertical
    b0, b1, b2 = t1 * d2 - t2 * d1, t2 * d0 - t0 * d2, t0 * d1 - t1 * d0
    bn = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    if bn < 1e-12:
        e = (1.0, 0.0, 0.0) if abs(t0) < 0.9 else (0.0, 1.0, 0.0)
        b0, b1, b2 = t1 * e[2] - t2 * e[1], t2 * e[0] - t0 * e[2], t0 * e[1] - t1 * e[0]
        bn = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    b0, b1, b2 = b0 / bn, b1 / bn, b2 / bn
    return (b1 * t2 - b2 * t1, b2 * t0 - b0 * t2, b0 * t1 - b1 * t0), (b0, b1, b2)


def frenet_state(vel: tuple[float, float, float], acc: tuple[float, float, float],
                 agility: tuple[float, float, float], min_speed_mps: float,
                 straight_accel_mps2: float,
                 down: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> FrenetState:
    """Eqs. 1-2 for one sample on plain floats: frame, k1, k2 (from det(V, a, A)), dk1/ds."""
    v0, v1, v2 = vel
    a0, a1, a2 = acc
    vv = v0 * v0 + v1 * v1 + v2 * v2
    speed = math.sqrt(vv)
    if not speed >= max(min_speed_mps, SPEED_FLOOR_MPS):
        return FrenetState(FrenetStatus.LOW_SPEED, speed, *_IDENTITY, 0.0, 0.0, 0.0, 0.0)
    t = (v0 / speed, v1 / speed, v2 / speed)
    c0, c1, c2 = v1 * a2 - v2 * a1, v2 * a0 - v0 * a2, v0 * a1 - v1 * a0
    cc = c0 * c0 + c1 * c1 + c2 * c2
    cn = math.sqrt(cc)
    a_n = cn / speed
    k1 = cn / (vv * speed)
    if a_n <= straight_accel_mps2 or cc < _TINY:
        n, b = straight_normal(t, down)
        return FrenetState(FrenetStatus.STRAIGHT, speed, t, n, b, a_n, k1, 0.0, 0.0)
    # b = c/|c|, made exactly normal to t (c loses that when a is nearly along V)
    bt = (c0 * t[0] + c1 * t[1] + c2 * t[2])
    c0, c1, c2 = c0 - bt * t[0], c1 - bt * t[1], c2 - bt * t[2]
    bn = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    b = (c0 / bn, c1 / bn, c2 / bn)
    c0, c1, c2 = b[0] * cn, b[1] * cn, b[2] * cn
    n = (b[1] * t[2] - b[2] * t[1], b[2] * t[0] - b[0] * t[2], b[0] * t[1] - b[1] * t[0])
    A0, A1, A2 = agility
    k2 = (c0 * A0 + c1 * A1 + c2 * A2) / cc
    # V x A
    e0, e1, e2 = v1 * A2 - v2 * A1, v2 * A0 - v0 * A2, v0 * A1 - v1 * A0
    va = v0 * a0 + v1 * a1 + v2 * a2
    dk1_dt = (c0 * e0 + c1 * e1 + c2 * e2) / (cn * vv * speed) - 3.0 * cn * va / (vv * vv * speed)
    return FrenetState(FrenetStatus.OK, speed, t, n, b, a_n, k1, k2, dk1_dt / speed)


def torsion_from_rotation(vel: tuple[float, float, float],
                          omega: tuple[float, float, float]) -> float:
    """k2 = (w . V)/|V|^2: the torsion of a body rotating with its Frenet frame.

    ``omega`` is the body angular velocity in the frame of ``vel``. Exact in steady
    flight (constant attitude relative to the Frenet frame); 0 when V = 0.
    """
    vv = vel[0] * vel[0] + vel[1] * vel[1] + vel[2] * vel[2]
    if vv == 0.0:
        return 0.0
    return (omega[0] * vel[0] + omega[1] * vel[1] + omega[2] * vel[2]) / vv


@dataclass(frozen=True, slots=True)
class FrenetFrames:
    """Frenet frames of N samples (time first). Rows with status != OK follow the
    module docstring (STRAIGHT: vertical-plane frame; LOW_SPEED: identity, zeros)."""

    status: np.ndarray  # (N,) int8, FrenetStatus values
    speed_mps: np.ndarray  # (N,)
    t: np.ndarray  # (N, 3)
    n: np.ndarray  # (N, 3)
    b: np.ndarray  # (N, 3)
    a_n_mps2: np.ndarray  # (N,)
    k1_per_m: np.ndarray  # (N,)
    k2_per_m: np.ndarray  # (N,)
    dk1_ds_per_m2: np.ndarray  # (N,)


def frenet_frames(vel: np.ndarray, acc: np.ndarray, agility: np.ndarray,
                  min_speed_mps: float, straight_accel_mps2: float,
                  down: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 1.0)
                  ) -> FrenetFrames:
    """Eqs. 1-2 vectorised over N samples: ``vel, acc, agility`` are ``(N, 3)``;
    ``down`` is ``(3,)`` or ``(N, 3)`` (unit down vector in the frame of ``vel``)."""
    V = np.atleast_2d(np.asarray(vel, dtype=np.float64))
    a = np.atleast_2d(np.asarray(acc, dtype=np.float64))
    A = np.atleast_2d(np.asarray(agility, dtype=np.float64))
    N = V.shape[0]
    d = np.broadcast_to(np.asarray(down, dtype=np.float64), V.shape)
    vv = np.einsum("ij,ij->i", V, V)
    speed = np.sqrt(vv)
    low = ~(speed >= max(min_speed_mps, SPEED_FLOOR_MPS))
    safe_speed = np.where(low, 1.0, speed)
    t = V / safe_speed[:, None]
    c = cross(V, a)
    cc = np.einsum("ij,ij->i", c, c)
    cn = np.sqrt(cc)
    a_n = cn / safe_speed
    k1 = cn / (safe_speed ** 3)
    straight = ~low & ((a_n <= straight_accel_mps2) | (cc < _TINY))
    ok = ~low & ~straight
    safe_cn = np.where(ok, cn, 1.0)
    cb = c - np.einsum("ij,ij->i", c, t)[:, None] * t
    cbn = np.linalg.norm(cb, axis=1)
    b = cb / np.where(ok & (cbn > 0), cbn, 1.0)[:, None]
    c = b * cn[:, None]
    n = cross(b, t)
    k2 = np.where(ok, np.einsum("ij,ij->i", c, A) / (safe_cn * safe_cn), 0.0)
    e = cross(V, A)
    va = np.einsum("ij,ij->i", V, a)
    dk1_dt = (np.einsum("ij,ij->i", c, e) / (safe_cn * safe_speed ** 3)
              - 3.0 * cn * va / safe_speed ** 5)
    dk1_ds = np.where(ok, dk1_dt / safe_speed, 0.0)
    if np.any(straight):
        # b̃ = (t x d)/|t x d|, ñ = b̃ x t; for vertical t, the first axis not t instead of d
        bt = cross(t, d)
        bn = np.linalg.norm(bt, axis=1)
        vertical = bn < 1e-12
        if np.any(vertical):
            ex = np.where((np.abs(t[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
            bt = np.where(vertical[:, None], cross(t, ex), bt)
            bn = np.linalg.norm(bt, axis=1)
        bt = bt / np.where(bn > 0.0, bn, 1.0)[:, None]
        n = np.where(straight[:, None], cross(bt, t), n)
        b = np.where(straight[:, None], bt, b)
    eye = np.eye(3)
    t = np.where(low[:, None], eye[0], t)
    n = np.where(low[:, None], eye[1], n)
    b = np.where(low[:, None], eye[2], b)
    status = np.zeros(N, dtype=np.int8)
    status[straight] = FrenetStatus.STRAIGHT
    status[low] = FrenetStatus.LOW_SPEED
    zero = np.where(low, 0.0, 1.0)
    return FrenetFrames(status, speed, t, n, b, a_n * zero, k1 * zero,
                        k2, dk1_ds)
