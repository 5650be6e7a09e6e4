"""IMU model: rigid-body transfer of the c.g. kinematics to the accelerometer, noise, biases.

Specific force at the IMU, body FRD (paper Eqs. 8-9 solved for the sensor):

    f_A = L_BI (a_G - g) + dw/dt x R_A + w x (w x R_A),   g = (0, 0, 9.80665) m/s^2 NED

with a_G the c.g. inertial acceleration (NED), w and dw/dt the body rates and angular
accelerations, R_A the IMU position relative to the c.g. (body, m). Level unaccelerated
flight gives f_A ~ (0, 0, -9.81). Gyros read w. Noise is white, Gaussian, from the
seeded ``numpy.random.Generator`` passed in; biases are constant.
Timestamp jitter models autopilots that stamp HIGHRES_IMU at send time: the stamp is
late by U(0, jitter) µs, the sample values stay on the uniform grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

G_NED_MPS2 = np.array([0.0, 0.0, 9.80665])
G0 = 9.80665


@dataclass(frozen=True)
class ImuConfig:
    """IMU options. Defaults: the paper's sensors (0.01 g, 0.1 deg/s), 10 ft ahead of c.g."""

    offset_body_m: tuple[float, float, float] = (3.048, 0.0, 0.0)
    accel_noise_mps2: float = 0.01 * G0
    gyro_noise_radps: float = float(np.radians(0.1))
    accel_bias_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_bias_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    stamp_jitter_us: int = 0

    def __post_init__(self) -> None:
        if self.accel_noise_mps2 < 0.0 or self.gyro_noise_radps < 0.0:
            raise ValueError("noise levels must be >= 0")
        if self.stamp_jitter_us < 0:
            raise ValueError("stamp_jitter_us must be >= 0")


def R_body_from_ned(euler_rad: np.ndarray) -> np.ndarray:
    """L_BI for 3-2-1 Euler angles (N, 3) -> (N, 3, 3)."""
    phi, theta, psi = euler_rad[:, 0], euler_rad[:, 1], euler_rad[:, 2]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    R_ned_from_body = np.stack([
        np.stack([ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp], -1),
        np.stack([ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp], -1),
        np.stack([-st, sf * ct, cf * ct], -1)], -2)
    return np.swapaxes(R_ned_from_body, -1, -2)


def specific_force_at(acc_ned_mps2: np.ndarray, euler_rad: np.ndarray,
                      omega_body_radps: np.ndarray, omega_dot_body_radps2: np.ndarray,
                      r_body_m: np.ndarray) -> np.ndarray:
    """True specific force (N, 3) at body point ``r_body_m`` (3,), Eq. 8-9 (see module)."""
    L_BI = R_body_from_ned(euler_rad)
    f_cg = np.einsum("nij,nj->ni", L_BI, acc_ned_mps2 - G_NED_MPS2)
    r = np.broadcast_to(np.asarray(r_body_m, dtype=np.float64), omega_body_radps.shape)
    return (f_cg + np.cross(omega_dot_body_radps2, r)
            + np.cross(omega_body_radps, np.cross(omega_body_radps, r)))


@dataclass(frozen=True)
class ImuStream:
    """What the simulated autopilot sends: stamps (µs, jittered) and readings (N, 3)."""

    stamp_us: np.ndarray
    accel_body_mps2: np.ndarray
    gyro_body_radps: np.ndarray


def measure(time_us: np.ndarray, f_imu_body_mps2: np.ndarray, omega_body_radps: np.ndarray,
            cfg: ImuConfig, rng: np.random.Generator) -> ImuStream:
    """Noisy, biased IMU readings of the true specific force and rates.

    Draw order (fixed, for reproducibility): accel noise (N, 3), gyro noise (N, 3), jitter."""
    n = time_us.shape[0]
    acc = (f_imu_body_mps2 + np.asarray(cfg.accel_bias_mps2)
           + cfg.accel_noise_mps2 * rng.standard_normal((n, 3)))
    gyr = (omega_body_radps + np.asarray(cfg.gyro_bias_radps)
           + cfg.gyro_noise_radps * rng.standard_normal((n, 3)))
    stamp = np.asarray(time_us, dtype=np.int64).copy()
    if cfg.stamp_jitter_us > 0:
        stamp += rng.integers(0, cfg.stamp_jitter_us + 1, size=n)
        # stamps stay strictly increasing even if jitter exceeds the sample period
        i = np.arange(n, dtype=np.int64)
        stamp = np.maximum.accumulate(stamp - i) + i
    return ImuStream(stamp, acc, gyr)
