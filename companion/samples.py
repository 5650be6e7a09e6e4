"""The values that cross the boundary between the shell and the numeric core.

Every time is an integer number of microseconds on the autopilot's IMU time base
(HIGHRES_IMU ``time_usec``); the link layer converts the other messages'
``time_boot_ms`` onto it before they reach the core. Every vector is a float64
numpy array, frames and units in the field name:

- NED: the LOCAL_POSITION_NED frame (x north, y east, z down), flat non-rotating Earth.
- body: FRD (x forward, y right, z down), as MAVLink reports it.

Samples are immutable (named tuples: made once per message on the hot path, so made
cheaply) and the core never changes what it is given.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np


class ImuSample(NamedTuple):
    """One HIGHRES_IMU reading.

    ``accel_body_mps2`` is specific force at the IMU (Eq. 8: a_acc = a_A - L_BI g),
    about (0, 0, -9.81) in level unaccelerated flight; ``gyro_body_radps`` is the
    body angular velocity (p, q, r). Either may be a (3,) array or a tuple of 3 floats
    (what the link decodes: no array per sample on the hot path).
    """

    time_us: int
    accel_body_mps2: np.ndarray | tuple[float, float, float]  # (3,)
    gyro_body_radps: np.ndarray | tuple[float, float, float]  # (3,)


class AttitudeSample(NamedTuple):
    """Attitude as 3-2-1 Euler angles (roll, pitch, yaw) in rad, NED to body (a (3,)
    array or a float triple, as for ImuSample)."""

    time_us: int
    euler_rad: np.ndarray | tuple[float, float, float]  # (3,) roll, pitch, yaw


class PositionSample(NamedTuple):
    """c.g. position and velocity in the local NED frame (LOCAL_POSITION_NED; arrays or
    float triples)."""

    time_us: int
    pos_ned_m: np.ndarray | tuple[float, float, float]  # (3,)
    vel_ned_mps: np.ndarray | tuple[float, float, float]  # (3,)


class Status(enum.Enum):
    """Why a prediction is, or is not, usable. Only ``OK`` carries predicted positions."""

    OK = "ok"
    SETTLING = "settling"  # the smoother has not yet seen 3 L samples since the last reset
    NO_STATE = "no_state"  # no attitude or position bracketing t0 yet, or they are stale
    LOW_SPEED = "low_speed"  # |V| too low for a Frenet frame (hover, taxi): predict nothing
    BAD_INPUT = "bad_input"  # a non-finite or out-of-range value reached the core


class Alert(enum.Enum):
    """Ground-proximity alert level, in increasing severity."""

    NONE = "none"
    CAUTION = "caution"
    WARNING = "warning"


@dataclass(frozen=True, slots=True)
class Prediction:
    """One output of the pipeline: the state at t0 and where the c.g. will be.

    ``t0_us`` is the time of the smoothed state (the newest IMU time minus the
    smoother lag); ``t_us`` is the newest IMU time that went in. Arrays are
    time-first: ``pred_ned_m[i]`` is the predicted c.g. position at
    ``t0 + horizons_s[i]``. When ``status`` is not ``OK`` the arrays are filled
    with NaN and must not be used; the log writes them as null.
    """

    status: Status
    t0_us: int
    t_us: int
    horizons_s: np.ndarray  # (H,)
    pos_ned_m: np.ndarray  # (3,) c.g. position at t0
    vel_ned_mps: np.ndarray  # (3,)
    pred_ned_m: np.ndarray  # (H, 3) the blend (the service's answer)
    pred_vel_ned_mps: np.ndarray  # (H, 3) velocity along the blended path
    helix_pred_ned_m: np.ndarray  # (H, 3) Eq. 5 alone
    series_pred_ned_m: np.ndarray  # (H, 3) Eq. 6 alone
    pred_body_m: np.ndarray  # (H, 3) the blend relative to the c.g. in body axes (cockpit view)
    k1_per_m: float
    k2_per_m: float
    dk1_ds_per_m2: float
    kw: float
    jerk_mps3: float  # |d(a_G)/dt|, the blend's switch
    straight: bool  # |a_n| near zero: straight-line prediction, frame from the vertical
    cones_ned_m: np.ndarray  # (C, E, H, 3) edge paths of the cones of feasible positions
    baselines_ned_m: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (H, 3)
    alert: Alert = Alert.NONE
    gpws: dict[str, float | int | bool | str | None] = field(default_factory=dict)
