"""Parameters of the numeric core, one frozen value per concern, SI units.

The service's config loader (``companion.service.config``) builds these from the
YAML file; tests and the replay build them directly. Field names follow the config
keys of ``config/companion.yaml`` (section ``smoother`` -> ``SmootherParams`` ...).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from companion.terrain.params import GpwsParams

FT_M = 0.3048  # 1 ft in metres: the paper's feet enter only through this


@dataclass(frozen=True, slots=True)
class SmootherParams:
    """Signal smoother and derivative estimator (paper Sec. II); q values from `companion tune`."""

    imu_rate_hz: float = 200.0
    accel_noise_mps2: float = 0.0981  # sigma_v, 0.01 g
    gyro_noise_radps: float = 0.001745  # sigma_v, 0.1 deg/s
    accel_q: float = 201200.0  # spectral density of the 3rd derivative, (m/s^2)^2/s^5
    gyro_q: float = 184500.0  # spectral density of the 4th derivative, (rad/s)^2/s^7
    lag_samples: int | None = None  # None: the paper's rule on the gyro filter
    accel_order: int = 2  # m for the accelerometers
    gyro_order: int = 3  # m for the gyros


@dataclass(frozen=True, slots=True)
class PredictionParams:
    """Predictors, blend and Frenet-frame thresholds (Eqs. 1-7)."""

    horizons_s: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0, 5.0)
    output_rate_hz: float = 20.0
    intrinsics: str = "gyro"  # "paper" (Eq. 2 from V, a, A) or "gyro" (body rotation)
    jerk_helix_mps3: float = 3.0 * FT_M  # K_W = 1 below
    jerk_series_mps3: float = 20.0 * FT_M  # K_W = 0 above
    min_speed_mps: float = 5.0
    straight_accel_mps2: float = 0.05


@dataclass(frozen=True, slots=True)
class ConeParams:
    """Cones of feasible positions (Eq. 17). ``enabled`` False: not traced (nothing
    consumes them: the service sends no cones, the log has them only with
    ``output.log_cones``); ``Prediction.cones_ned_m`` is then empty, (0, E, H, 3)."""

    load_factor_steps: tuple[float, ...] = (1.0, 2.0)
    n_max: float = 4.0
    enabled: bool = True


@dataclass(frozen=True, slots=True)
class PipelineParams:
    """Everything the core pipeline needs, from the IMU samples to the cones."""

    imu_offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # R_A, Eq. 9
    stale_after_s: float = 0.5
    smoother: SmootherParams = field(default_factory=SmootherParams)
    prediction: PredictionParams = field(default_factory=PredictionParams)
    cones: ConeParams = field(default_factory=ConeParams)
    gpws: GpwsParams = field(default_factory=GpwsParams)  # ground proximity (with a terrain)
