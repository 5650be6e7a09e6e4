"""c.g. acceleration and agility from an accelerometer away from the c.g. (Eqs. 8-11).

The accelerometer at R_A (body FRD, metres from the c.g.) measures the specific
force a_acc = a_A - L_BI g (Eq. 8). With the body rates w, dw/dt, d2w/dt2 (all in
body axes, derivatives taken in the body frame):

- a_G = a_acc + L_BI g - dw x R_A - w x (w x R_A)                                 (Eq. 9)
- d(a_G)/dt = d(a_acc)/dt - w x (L_BI g) - d2w x R_A - dw x (w x R_A) - w x (dw x R_A)
                                                                                  (Eq. 11)
- A_G = d(a_G)/dt + w x a_G, the inertial derivative of a_G in body axes          (Eq. 10)

d(a_G)/dt is the body-frame derivative (the blend's jerk switch); A_G is the agility
vector of Eq. 2. ``L_BI g`` is gravity in body axes, g * (third row of L_IB).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

G_MPS2 = 9.80665


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis, written out (for ``(N, 3)`` arrays; broadcasts)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def gravity_body_mps2(R_ned_from_body: np.ndarray, g_mps2: float = G_MPS2) -> np.ndarray:
    """L_BI g: gravity (0, 0, g) NED in body axes (``(3, 3)`` -> ``(3,)``, or over N)."""
    return g_mps2 * np.asarray(R_ned_from_body)[..., 2, :]


@dataclass(frozen=True, slots=True)
class CgKinematics:
    """c.g. acceleration, its body-frame derivative and the agility vector, body axes."""

    acc_cg_body_mps2: np.ndarray  # a_G
    acc_cg_dot_body_mps3: np.ndarray  # d(a_G)/dt (body frame)
    agility_body_mps3: np.ndarray  # A_G = d(a_G)/dt + w x a_G (inertial)


def cg_kinematics(accel_body_mps2: np.ndarray, accel_dot_body_mps3: np.ndarray,
                  omega_body_radps: np.ndarray, omega_dot_body_radps2: np.ndarray,
                  omega_ddot_body_radps3: np.ndarray, R_ned_from_body: np.ndarray,
                  imu_offset_body_m: np.ndarray, g_mps2: float = G_MPS2) -> CgKinematics:
    """Eqs. 9-11 for one sample (``(3,)`` inputs, ``(3, 3)`` rotation) or many (``(N, 3)``,
    ``(N, 3, 3)``). The smoothed accelerometer x, x' and gyro w, w', w'' go in."""
    f = np.asarray(accel_body_mps2, dtype=np.float64)
    fd = np.asarray(accel_dot_body_mps3, dtype=np.float64)
    w = np.asarray(omega_body_radps, dtype=np.float64)
    dw = np.asarray(omega_dot_body_radps2, dtype=np.float64)
    d2w = np.asarray(omega_ddot_body_radps3, dtype=np.float64)
    ra = np.broadcast_to(np.asarray(imu_offset_body_m, dtype=np.float64), w.shape)
    gb = gravity_body_mps2(R_ned_from_body, g_mps2)
    w_x_ra = cross(w, ra)
    dw_x_ra = cross(dw, ra)
    a_g = f + gb - dw_x_ra - cross(w, w_x_ra)
    a_g_dot = fd - cross(w, gb) - cross(d2w, ra) - cross(dw, w_x_ra) - cross(w, dw_x_ra)
    agility = a_g_dot + cross(w, a_g)
    return CgKinematics(a_g, a_g_dot, agility)


def cg_kinematics_floats(f: tuple[float, float, float], fd: tuple[float, float, float],
                         w: tuple[float, float, float], dw: tuple[float, float, float],
                         d2w: tuple[float, float, float], gb: tuple[float, float, float],
                         ra: tuple[float, float, float]
                         ) -> tuple[tuple[float, float, float], tuple[float, float, float],
                                    tuple[float, float, float]]:
    """Eqs. 9-11 of one sample on plain floats (the pipeline's per-output form).

    ``f, fd`` accelerometer and its derivative, ``w, dw, d2w`` gyro and derivatives,
    ``gb`` = L_BI g, ``ra`` = R_A, all body axes. Returns (a_G, d(a_G)/dt, A_G).
    """
    f0, f1, f2 = f
    p, q, r = w
    dp, dq, dr = dw
    xa, ya, za = ra
    g0, g1, g2 = gb
    # w x R_A, dw x R_A
    wr0, wr1, wr2 = q * za - r * ya, r * xa - p * za, p * ya - q * xa
    dr0, dr1, dr2 = dq * za - dr * ya, dr * xa - dp * za, dp * ya - dq * xa
    # a_G (Eq. 9)
    a0 = f0 + g0 - dr0 - (q * wr2 - r * wr1)
    a1 = f1 + g1 - dr1 - (r * wr0 - p * wr2)
    a2 = f2 + g2 - dr2 - (p * wr1 - q * wr0)
    # d(a_G)/dt (Eq. 11)
    ddp, ddq, ddr = d2w
    j0 = (fd[0] - (q * g2 - r * g1) - (ddq * za - ddr * ya)
          - (dq * wr2 - dr * wr1) - (q * dr2 - r * dr1))
    j1 = (fd[1] - (r * g0 - p * g2) - (ddr * xa - ddp * za)
          - (dr * wr0 - dp * wr2) - (r * dr0 - p * dr2))
    j2 = (fd[2] - (p * g1 - q * g0) - (ddp * ya - ddq * xa)
          - (dp * wr1 - dq * wr0) - (p * dr1 - q * dr0))
    # A_G (Eq. 10)
    A0 = j0 + q * a2 - r * a1
    A1 = j1 + r * a0 - p * a2
    A2 = j2 + p * a1 - q * a0
    return (a0, a1, a2), (j0, j1, j2), (A0, A1, A2)
