"""One step of the numeric core: samples in, predictions out (DESIGN §1).

``Pipeline`` owns the IMU smoother (``companion.estimation.SensorSmoother``) and ring
buffers of attitude and position samples. Each IMU sample goes through the smoother;
the smoothed state refers to t0 = (time of the IMU sample L samples back), and each
time the IMU clock crosses an output tick (every 1/output_rate_hz of IMU time) the
state at t0 is turned into a ``Prediction``:

  attitude and position at t0 (interpolated: the attitude by slerp of its quaternion,
  the path of a constant body rate, through the vertical and across ±pi the short way)
  -> a_G, d(a_G)/dt, A_G (Eqs. 9-11) -> NED -> Frenet frame, k1, k2, dk1/ds (Eqs. 1-2)
  -> helix (Eq. 5), series (Eq. 6 along the arc length flown, to third order in time),
  blend K_W -> Eq. 7 -> NED and cockpit view,
  plus the baselines (straight, constant acceleration, circular continuation) and the
  cones of feasible positions (Eq. 17).

Intrinsic variables, ``PredictionParams.intrinsics``:
- "paper": Eq. 2 literally: k1 = |V x a_G|/V^3, k2 = det(V, a_G, A_G)/|V x a_G|^2,
  dk1/ds from V, a_G, A_G.
- "gyro" (the default): what the gyros measure without differentiation, and what
  steady flight lets one average.
  * k1 from a_G as above (no second derivative); k2 = (w . V)/V^2: a body that keeps
    its attitude relative to the Frenet frame rotates with the frame's angular velocity
    V (k2 t + k1 b), so the gyros give the torsion exactly in steady flight, free of
    the agility vector, whose d(a_acc)/dt and d2w x R_A terms carry the smoother's
    worst noise.
  * Steady averaging (``companion.prediction.intrinsics``, which holds the gyro mode's
    constants): in steady flight a_G and w are constant in body axes, so the
    helix takes them smoothed over the steady flight so far (Brown's double
    exponential smoothing, memory up to ~1/STEADY_ALPHA_MIN outputs, no lag on a
    linear drift), restarted whenever a component jumps by more than
    TRANSIENT_SIGMAS of the smoother's own noise (the steady-state smoothed
    covariance).
  * The blend switch |d(a_G)/dt| drops the d2w x R_A term (the noisiest; zero for a
    roll acceleration about the body x axis the IMU sits on) and is averaged with
    a_G and w (zero mean in steady flight, restarted with them at a transient), so
    K_W stays 1 in steady flight; ``jerk_mps3`` reports this switch value.
  * Far out (the helix part of the blend): the settling turn of
    ``companion.prediction.intrinsics`` (a turn about the vertical, Eq. 3, whose heading
    and flight-path angle rates go from the path's rates to the body's with the path
    lag: a pull-up the attitude has stopped fades, a push-over it keeps flying is
    kept), from the averages with weight K_W times exp(-(tilt/AXIS_TILT_RAD)^2)
    of the averaged Frenet helix axis' tilt from the vertical. Steady flight about a
    tilted axis (a loop, a banked loop) is the averaged Frenet helix itself (Eq. 5),
    once the steady average is established (``GyroIntrinsics.far_weights``). The rest,
    the transients: the settling turn from the instantaneous values plus the
    heading-rate trend. Within 30 degrees of a vertical path or attitude the settling
    turns give way to the averaged Frenet helix, which has no vertical axis to lose
    (``intrinsics.settling_weight``). Near (transients): the series,
    its weight (1 - K_W) fading as 1/(1 + (h/SERIES_HORIZON_S)^4) with the horizon: a
    third-order expansion is a short-range predictor.
  ``helix_pred_ned_m`` is the Frenet helix (Eq. 5) of the averaged intrinsics;
  k1_per_m and k2_per_m report those averaged values; dk1/ds (series only) still comes
  from A_G.

Status (``companion.samples.Status``): SETTLING until the smoother has seen 3 L
samples since the last reset; NO_STATE without attitude and position samples around
t0, or when either stream is older than ``stale_after_s`` against the newest IMU time;
LOW_SPEED below ``min_speed_mps``; BAD_INPUT for the first output after a non-finite
IMU sample (the smoother restarts). Only OK carries predicted positions; the other
predictions have NaN arrays.

Straight flight (``Prediction.straight``, the frame from the vertical, no helix): the
normal acceleration |a_n| at most ``straight_accel_mps2``, and once straight, until it
exceeds ``STRAIGHT_EXIT_FACTOR`` times that or ``STRAIGHT_EXIT_SIGMAS`` of the noise of
a_n, whichever is larger: the smoother's steady-state noise of the accelerometers and,
through the IMU lever arm, of the gyro derivative (0.027 and 0.05 m/s^2 per axis with
the F-16's noise and 3 m). That noise alone passed 0.05 m/s^2 in a fifth of the
outputs of a straight flight and more, which then fitted a helix to it (up to 3 % of s
at 5 s in paper mode); the exit, about once in a thousand.

Ground proximity (``companion.terrain``): with a terrain model (``Pipeline(params,
terrain)``) and a geodetic origin (``push_origin``, from GPS_GLOBAL_ORIGIN or the
config), each OK prediction is also evaluated, by the same blend, on the dense grid
``GroundProximity.path_time_grid()`` (0 .. path_horizon_s every path_dt_s; in both modes
the series' weight fades there with the horizon, as in gyro mode) and that path
goes to ``GroundProximity.assess``, its look-aheads following K_W (gyro mode: the far
path's share that is a steady model, the settling turn from the averages or the
averaged helix: the transient settling turn holds the nose's pitch rate, which at the
end of a level-off is the angle of attack unloading, not a push-over to extrapolate
for 20 s); a prediction that is not OK gets
``assess_reactive`` (present clearance and the mode 1/2 envelopes) from the newest
position sample when one is fresh. ``Prediction.alert`` is the latched level,
``Prediction.gpws`` its ``log_fields()``: without an origin it says ``health:
"no_origin"``, ``terrain_ok: false`` (never a clearance of zero); without a terrain
model GPWS is off and ``gpws`` is empty.

Time base: integer µs of the IMU clock. An IMU time that goes backwards resets the
whole pipeline (reboot, log jump); a gap of up to ``MAX_FILLED_SAMPLES`` missing
samples is bridged on the straight line from the last sample to the new one, a longer
one restarts the smoother.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from companion.estimation import SensorSmoother
from companion.geometry.cg_kinematics import G_MPS2, cg_kinematics_floats
from companion.geometry.frenet import FrenetStatus, frenet_state, torsion_from_rotation
from companion.geometry.rotations import (
    R_ned_from_body_quat_floats,
    euler_from_quat_floats,
    quat_from_euler_floats,
    slerp_floats,
    turn_rate_radps,
)
from companion.params import PipelineParams
from companion.prediction.baselines import circular_continuation
from companion.prediction.blend import blend_weight
from companion.prediction.cones import cone_edges
from companion.prediction.helix import helix_frenet, helix_frenet_tangent
from companion.prediction.intrinsics import (
    GyroIntrinsics,
    SplitTurns,
    helix_axis_tilt_rad,
    settling_weight,
)
from companion.prediction.series import (
    arc_length_coefficients,
    arc_length_m,
    arc_speed_mps,
    series_frenet,
    series_frenet_tangent,
    series_ned_floats,
    series_ned_on_grid,
)
from companion.samples import (
    Alert,
    AttitudeSample,
    ImuSample,
    PositionSample,
    Prediction,
    Status,
)
from companion.terrain.gpws import GroundProximity
from companion.terrain.ned import NedTerrain

INTRINSICS_MODES = ("paper", "gyro")
RING_CAPACITY = 128  # attitude / position samples kept (2.5 s at 50 Hz)
MAX_FILLED_SAMPLES = 3  # missing IMU samples bridged without restarting the smoother
EDGES_PER_CONE = 4
SERIES_HORIZON_S = 1.6  # gyro mode: the series' weight halves at this horizon
STRAIGHT_EXIT_FACTOR = 2.0  # straight flight ends above this times straight_accel_mps2,
STRAIGHT_EXIT_SIGMAS = 3.7  # or this many sigmas of a_n's noise (Rayleigh: 1e-3 beyond)


def _finite6(a, b) -> bool:
    """All components of two 3-vectors finite, by one check of their sum (NaN and inf
    propagate; a sum beyond the float range, from absurd values, counts as not finite)."""
    return math.isfinite(a[0] + a[1] + a[2] + b[0] + b[1] + b[2])


class _Ring:
    """Fixed-size ring of time-stamped rows of floats (the attitude quaternion, or position
    + velocity), in plain lists of ints and float tuples: read a few values per output, where numpy
    scalar indexing would cost more than the arithmetic."""

    def __init__(self, width: int, epoch_jump_us: int, capacity: int = RING_CAPACITY) -> None:
        self.epoch_jump_us = epoch_jump_us
        self.times = [0] * capacity
        self.values: list[tuple[float, ...]] = [(0.0,) * width] * capacity
        self.capacity = capacity
        self.count = 0
        self.head = -1  # index of the newest sample
        self.newest_us = 0

    def clear(self) -> None:
        self.count = 0
        self.head = -1

    def push(self, time_us: int, row: tuple[float, ...]) -> bool:
        """Append a sample newer than the newest; an older one is dropped, an equal one
        replaces it, and one older by more than ``epoch_jump_us`` (a reboot, a new
        log) starts the ring afresh. ``row``: the sample's floats."""
        if self.count and time_us < self.newest_us - self.epoch_jump_us:
            self.clear()
        if self.count and time_us <= self.newest_us:
            if time_us == self.newest_us:
                i = self.head
            else:
                return False
        else:
            i = (self.head + 1) % self.capacity
            self.head = i
            self.count = min(self.count + 1, self.capacity)
        self.times[i] = time_us
        self.values[i] = row
        self.newest_us = time_us
        return True

    def oldest_us(self) -> int:
        """Time of the oldest sample held (count >= 1)."""
        return self.times[(self.head - self.count + 1) % self.capacity]

    def shift(self, delta_us: int) -> None:
        """Move every sample's time by ``delta_us`` (their clock's map moved)."""
        if self.count:
            self.times = [t + delta_us for t in self.times]
            self.newest_us += delta_us

    def bracket(self, t_us: int) -> tuple[int, int, float]:
        """Indices (i0, i1) and fraction f with value(t) = v[i0] + f (v[i1] - v[i0]).

        f > 1 extrapolates past the newest sample (at most one sample interval);
        before the oldest sample the oldest is held (f = 0). Requires count >= 1.
        """
        head, cap, times = self.head, self.capacity, self.times
        if self.count == 1:
            return head, head, 0.0
        i1 = head
        for _ in range(self.count - 1):
            i0 = (i1 - 1) % cap
            t0 = times[i0]
            if t0 <= t_us:
                f = (t_us - t0) / (times[i1] - t0)
                return i0, i1, min(f, 2.0)
            i1 = i0
        return i1, i1, 0.0


def _hermite_state(ring: _Ring, i0: int, i1: int, f: float) -> list[float]:
    """Position and velocity (6 floats) a fraction ``f`` of the way between the adjacent
    position samples ``i0`` and ``i1``, each by a cubic Hermite: the position's on the
    velocity samples, the velocity's on their differences across the neighbouring samples
    (Catmull-Rom; one-sided at the ends of the ring, linear with neither neighbour).

    Not the position Hermite's derivative: that has (p1 - p0) / dt in it, which turns
    the millisecond stamps' error e into 1.5 V e / dt (7 % of V at 50 Hz for 1 ms).
    Differences of velocities carry e only in proportion to the acceleration."""
    times, values, cap = ring.times, ring.values, ring.capacity
    t0, t1 = times[i0], times[i1]
    dt_us = t1 - t0
    dt_s = dt_us * 1e-6
    a, b = values[i0], values[i1]
    prev = (i0 - 1) % cap
    has_prev = (ring.head - i0) % cap + 1 < ring.count
    nxt = (i1 + 1) % cap
    has_next = i1 != ring.head
    # the velocity tangents dt * dv/dt at both ends
    ra = dt_us / (t1 - times[prev]) if has_prev else 1.0
    rb = dt_us / (times[nxt] - t0) if has_next else 1.0
    pa = values[prev] if has_prev else a
    nb = values[nxt] if has_next else b
    f2, f3 = f * f, f * f * f
    h00, h10, h01, h11 = 2 * f3 - 3 * f2 + 1, f3 - 2 * f2 + f, 3 * f2 - 2 * f3, f3 - f2
    return [h00 * a[j] + h01 * b[j] + dt_s * (h10 * a[j + 3] + h11 * b[j + 3])
            for j in (0, 1, 2)] + [h00 * a[j] + h01 * b[j] + h10 * ra * (b[j] - pa[j])
                                   + h11 * rb * (nb[j] - a[j]) for j in (3, 4, 5)]


class Pipeline:
    """The core from IMU, attitude and position samples to ``Prediction`` values.

    ``push_attitude`` and ``push_position`` only buffer; ``push_imu`` steps the smoother
    and returns a ``Prediction`` at each output tick of the IMU clock, else None.
    Replay and live make the same calls in the same order and get the same outputs.
    """

    def __init__(self, params: PipelineParams, terrain: NedTerrain | None = None) -> None:
        if not isinstance(params, PipelineParams):
            raise ValueError(f"params: expected PipelineParams, got {type(params).__name__}")
        if terrain is not None and not isinstance(terrain, NedTerrain):
            raise ValueError(f"terrain: expected NedTerrain or None, got {type(terrain).__name__}")
        pp, cp = params.prediction, params.cones
        ra = tuple(float(x) for x in params.imu_offset_body_m)
        if len(ra) != 3 or not all(math.isfinite(x) for x in ra):
            raise ValueError(f"imu_offset_body_m: expected 3 finite numbers, got "
                             f"{params.imu_offset_body_m!r}")
        if not (math.isfinite(params.stale_after_s) and params.stale_after_s > 0):
            raise ValueError(f"stale_after_s: must be > 0, got {params.stale_after_s!r}")
        if pp.intrinsics not in INTRINSICS_MODES:
            raise ValueError(f"prediction.intrinsics: must be one of {INTRINSICS_MODES}, "
                             f"got {pp.intrinsics!r}")
        h = np.asarray(pp.horizons_s, dtype=np.float64)
        if h.ndim != 1 or h.size == 0 or not np.all(np.isfinite(h)) or np.any(h <= 0):
            raise ValueError(f"prediction.horizons_s: expected a non-empty list of finite "
                             f"positive times, got {pp.horizons_s!r}")
        if not (math.isfinite(pp.output_rate_hz) and pp.output_rate_hz > 0):
            raise ValueError(f"prediction.output_rate_hz: must be > 0, got {pp.output_rate_hz!r}")
        if not (0 <= pp.jerk_helix_mps3 < pp.jerk_series_mps3):
            raise ValueError(f"prediction.jerk_helix_mps3, jerk_series_mps3: need 0 <= helix < "
                             f"series, got {pp.jerk_helix_mps3!r}, {pp.jerk_series_mps3!r}")
        if not pp.min_speed_mps >= 0:
            raise ValueError(f"prediction.min_speed_mps: must be >= 0, got {pp.min_speed_mps!r}")
        if not pp.straight_accel_mps2 >= 0:
            raise ValueError(f"prediction.straight_accel_mps2: must be >= 0, "
                             f"got {pp.straight_accel_mps2!r}")
        steps = np.asarray(cp.load_factor_steps, dtype=np.float64)
        if steps.ndim != 1 or not np.all(np.isfinite(steps)) or np.any(steps < 0):
            raise ValueError(f"cones.load_factor_steps: expected finite steps >= 0, "
                             f"got {cp.load_factor_steps!r}")
        if not (math.isfinite(cp.n_max) and cp.n_max >= 1):
            raise ValueError(f"cones.n_max: must be >= 1, got {cp.n_max!r}")
        self._params = params
        self._smoother = SensorSmoother(params.smoother)
        self._lag = int(self._smoother.lag)
        self._imu_period_us = 1e6 / params.smoother.imu_rate_hz
        self._horizons = h
        self._horizons.setflags(write=False)
        # ground proximity: the blend is evaluated on the output horizons followed by the
        # GPWS path grid in one pass (everything per horizon below is sized for both)
        self._terrain = terrain
        self._gp = GroundProximity(params.gpws) if terrain is not None else None
        if self._gp is not None:
            self._path_t = self._gp.path_time_grid()
            self._path_t.setflags(write=False)
            hx = np.concatenate([h, self._path_t])
        else:
            self._path_t = None
            hx = h.copy()
        self._hx = hx
        nh = h.size
        self._nh = nh
        self._nan_h3 = np.full((h.size, 3), np.nan)
        self._nan_3 = np.full(3, np.nan)
        self._nan_cones = np.full((steps.size, EDGES_PER_CONE, h.size, 3), np.nan)
        self._steps = steps
        self._cones = bool(cp.enabled)
        self._no_cones = np.empty((0, EDGES_PER_CONE, h.size, 3))
        self._no_cones.setflags(write=False)
        self._n_max = float(cp.n_max)
        self._ra = ra
        self._gyro_mode = pp.intrinsics == "gyro"
        # gyro mode: its estimator, scaled by the noise of the smoothed signals (the
        # steady-state smoother covariance at the lag)
        sig_a = math.sqrt(self._smoother.accel_model.smoothed_covariance(self._lag)[0, 0])
        sig_g = self._smoother.gyro_model.smoothed_covariance(self._lag)
        lever = math.sqrt(ra[0] * ra[0] + ra[1] * ra[1] + ra[2] * ra[2])
        sig_an = math.hypot(sig_a, math.sqrt(sig_g[1, 1]) * lever)
        self._straight_exit = max(STRAIGHT_EXIT_FACTOR * float(pp.straight_accel_mps2),
                                  STRAIGHT_EXIT_SIGMAS * sig_an)
        self._gyro = GyroIntrinsics(hx, sig_a, math.sqrt(sig_g[0, 0]), math.sqrt(sig_g[1, 1]),
                                    lever) if self._gyro_mode else None
        # gyro mode: the far path in two parts, the output horizons first, then (with GPWS)
        # the rest of the grid (send_first sends in between)
        self._turns = SplitTurns(self._gyro.grid, nh) if self._gyro is not None else None
        # gyro mode: the series' weight per horizon, 1/(1 + (h/SERIES_HORIZON_S)^4)
        self._series_fade = (1.0 / (1.0 + (hx / SERIES_HORIZON_S) ** 4))[:, None]
        self._fade_near = self._series_fade[:nh, 0].tolist()
        if self._path_t is not None:  # the GPWS grid's fade and powers h, h^2, h^3
            self._far_fade = self._series_fade[nh:, 0].copy()
            self._path_t_powers = self._path_t ** np.arange(1, 4)[:, None]
        self._h_list = h.tolist()
        self._h_col = h[:, None]
        self._half_h2 = 0.5 * self._h_col * self._h_col
        self._min_speed = float(pp.min_speed_mps)
        self._straight_accel = float(pp.straight_accel_mps2)
        self._jerk_lo = float(pp.jerk_helix_mps3)
        self._jerk_hi = float(pp.jerk_series_mps3)
        self._stale_us = round(params.stale_after_s * 1e6)
        self._period_us = max(1, round(1e6 / pp.output_rate_hz))
        self._times = np.zeros(self._lag + 1, dtype=np.int64)  # IMU times, slot k % (L + 1)
        self._att = _Ring(4, self._stale_us)  # the attitude as a unit quaternion (w, x, y, z)
        self._pos = _Ring(6, self._stale_us)
        # scratch for the per-output numbers (the returned arrays are new each time)
        self._zero3 = np.zeros(3)
        self._hel = np.empty((hx.size, 3))
        self._ser = np.empty((hx.size, 3))
        self._hel_t = np.empty((hx.size, 3))
        self._ser_t = np.empty((hx.size, 3))
        self.dropped_attitude = 0
        self.dropped_position = 0
        # live: an OK prediction comes back with the trajectory only; finish() adds the
        # rest after it is sent (the same final numbers)
        self.send_first = False
        self._rest: _Rest | None = None
        ro = np.full((h.size, 3), np.nan)
        ro.setflags(write=False)
        cones_ro = self._nan_cones.copy()
        cones_ro.setflags(write=False)
        self._placeholders = {"helix_pred_ned_m": ro, "series_pred_ned_m": ro,
                              "pred_body_m": ro, "cones_ned_m": cones_ro,
                              "baselines_ned_m": {}, "gpws": {}}
        self.reset()

    # -- public state -------------------------------------------------------------------
    @property
    def lag_samples(self) -> int:
        """Smoother lag L in IMU samples."""
        return self._lag

    @property
    def delay_s(self) -> float:
        """Smoother delay L T in seconds: t0 trails the newest IMU sample by this much."""
        return self._lag * self._imu_period_us * 1e-6

    @property
    def horizons_s(self) -> np.ndarray:
        return self._horizons

    @property
    def params(self) -> PipelineParams:
        return self._params

    @property
    def terrain(self) -> NedTerrain | None:
        """The terrain model and the NED origin in use (None: GPWS off)."""
        return self._terrain

    @property
    def path_time_s(self) -> np.ndarray | None:
        """The GPWS path grid (s after t0), None when GPWS is off."""
        return self._path_t

    @property
    def next_output_us(self) -> int | None:
        """IMU time of the next output tick (None before the first IMU sample)."""
        return self._next_tick_us

    @property
    def output_period_us(self) -> int:
        """The output ticks' spacing on the IMU clock, µs."""
        return self._period_us

    @property
    def unfinished(self) -> bool:
        """True when the last Prediction waits for ``finish`` (``send_first``)."""
        return self._rest is not None

    def finish(self, pred: Prediction) -> Prediction:
        """``pred`` (the last one push_imu returned) with the fields ``send_first``
        postponed (logged helix, series, cockpit view, baselines, cones, ground
        proximity): the Prediction push_imu gives without ``send_first``, to the bit.
        The scratch is shared: only the latest prediction can be finished."""
        rest, self._rest = self._rest, None
        if rest is None:
            return pred
        return dataclasses.replace(pred, **self._rest_fields(rest))

    def push_origin(self, lat_deg: float, lon_deg: float, alt_msl_m: float) -> bool:
        """Set the geodetic origin of the NED frame (GPS_GLOBAL_ORIGIN or the config).

        Returns False (origin unchanged) for a non-finite or out-of-range origin or when
        GPWS is off; the same origin again is a no-op. Never raises.
        """
        t = self._terrain
        if t is None:
            return False
        o = (float(lat_deg), float(lon_deg), float(alt_msl_m))
        if t.origin == o:
            return True
        try:
            self._terrain = t.with_origin(*o)
        except ValueError:
            return False
        return True

    def shift_state_times(self, delta_us: int) -> None:
        """Move the buffered attitude and position samples by ``delta_us`` on the IMU
        clock: the map from their clock (``time_boot_ms``) to the IMU's moved, and the
        samples mapped before must stay consistent with those mapped after (a 1 ms step
        between two position samples 20 ms apart reads as a 5 % change of speed)."""
        self._att.shift(delta_us)
        self._pos.shift(delta_us)

    def reset(self) -> None:
        """Forget everything (time jump, reboot, long gap): smoother, buffers, ticks."""
        self._smoother.reset()
        self._att.clear()
        self._pos.clear()
        self._k = 0
        self._last_imu_us: int | None = None
        self._next_tick_us: int | None = None
        self._bad_input = False
        self._was_straight = False  # the last OK-or-straight output was straight
        self._rest = None
        if self._gyro is not None:
            self._gyro.reset()
        if self._gp is not None:
            self._gp.reset()

    # -- inputs ---------------------------------------------------------------------------
    def push_attitude(self, sample: AttitudeSample) -> None:
        """Buffer an attitude sample (older than the newest buffered one: dropped)."""
        e = sample.euler_rad
        if not (math.isfinite(e[0]) and math.isfinite(e[1]) and math.isfinite(e[2])):
            self.dropped_attitude += 1
            return
        if not self._att.push(int(sample.time_us), quat_from_euler_floats(e[0], e[1], e[2])):
            self.dropped_attitude += 1

    def push_position(self, sample: PositionSample) -> None:
        """Buffer a position + velocity sample (older than the newest buffered one: dropped)."""
        p, v = sample.pos_ned_m, sample.vel_ned_mps
        if not _finite6(p, v):
            self.dropped_position += 1
            return
        if not self._pos.push(int(sample.time_us), (float(p[0]), float(p[1]), float(p[2]),
                                                    float(v[0]), float(v[1]), float(v[2]))):
            self.dropped_position += 1

    def push_imu(self, sample: ImuSample) -> Prediction | None:
        """Step the smoother with one IMU sample; a ``Prediction`` at each output tick."""
        t_us = int(sample.time_us)
        last = self._last_imu_us
        if last is not None:
            dt = t_us - last
            if dt <= 0:
                if dt == 0:
                    return None
                self.reset()
            elif dt > self._stale_us:
                self._restart_smoother()
        acc, gyr = sample.accel_body_mps2, sample.gyro_body_radps
        if not _finite6(acc, gyr):
            self._bad_input = True
            self._restart_smoother()
            self._last_imu_us = t_us
            return self._tick(t_us, False)
        last = self._last_imu_us
        if last is not None and self._k > 0:
            missing = round((t_us - last) / self._imu_period_us) - 1
            if missing > MAX_FILLED_SAMPLES:
                self._restart_smoother()
            elif missing > 0:
                self._fill(last, t_us, missing, acc, gyr)
        self._times[self._k % (self._lag + 1)] = t_us
        self._k += 1
        self._smoother.update(acc, gyr)  # the estimate only at an output tick (_tick)
        self._last_imu_us = t_us
        return self._tick(t_us, True)

    # -- internals ------------------------------------------------------------------------
    def _fill(self, last_us: int, t_us: int, missing: int, acc, gyr) -> None:
        """Bridge ``missing`` samples between the last one and this one, on the straight
        line between them: repeating either puts a step of the signal's change over the
        gap into the smoother, which its derivatives amplify (18-25 sigma of the gyro
        rate and its derivatives for 3 samples missing in a 5 rad/s^2 roll
        acceleration; paper mode's predictions 7.7 m off)."""
        y0 = self._smoother.last_input.tolist()
        dy = [b - a for a, b in zip(y0, (*acc, *gyr), strict=True)]
        n = missing + 1
        for i in range(1, n):
            self._times[self._k % (self._lag + 1)] = last_us + i * (t_us - last_us) // n
            self._k += 1
            f = i / n
            y = tuple(a + f * d for a, d in zip(y0, dy, strict=True))
            self._smoother.update(y[:3], y[3:])

    def _restart_smoother(self) -> None:
        self._smoother.reset()
        self._k = 0
        self._was_straight = False
        if self._gyro is not None:
            self._gyro.reset()

    def _tick(self, t_us: int, stepped: bool) -> Prediction | None:
        """The output at an output tick; ``stepped``: this sample went into the smoother."""
        nxt = self._next_tick_us
        if nxt is None:
            nxt = -(-t_us // self._period_us) * self._period_us
        if t_us < nxt:
            self._next_tick_us = nxt
            return None
        self._next_tick_us = (t_us // self._period_us + 1) * self._period_us
        t0_us = t_us - round(self._lag * self._imu_period_us)
        if self._bad_input:
            self._bad_input = False
            return self._empty(Status.BAD_INPUT, t0_us, t_us)
        est = self._smoother.estimate_rows() if stepped and self._smoother.settled else None
        if est is None:
            return self._empty(Status.SETTLING, t0_us, t_us)
        t0_us = int(self._times[(self._k - 1 - self._lag) % (self._lag + 1)])
        return self._predict(t0_us, t_us, est)

    def _reactive_gpws(self, t0_us: int, t_us: int) -> tuple[Alert, dict]:
        """For a prediction that is not OK: the reactive GPWS check (``assess_reactive``)
        from the newest position sample when it is fresh; without one ``gpws`` says so."""
        gp = self._gp
        if gp is None:
            return Alert.NONE, {}
        pos = self._pos
        if pos.count == 0 or t_us - pos.newest_us > self._stale_us:
            return Alert.NONE, {"alert": Alert.NONE.value, "reason": "no_state",
                                "terrain_ok": False}
        pv = pos.values[pos.head]
        r = gp.assess_reactive(t0_us, np.array(pv[:3]), np.array(pv[3:]), self._terrain)
        return r.alert, r.log_fields()

    def _empty(self, status: Status, t0_us: int, t_us: int) -> Prediction:
        nan = math.nan
        h3 = self._nan_h3
        alert, gpws = self._reactive_gpws(t0_us, t_us)
        return Prediction(
            status=status, t0_us=t0_us, t_us=t_us, horizons_s=self._horizons,
            pos_ned_m=self._nan_3.copy(), vel_ned_mps=self._nan_3.copy(),
            pred_ned_m=h3.copy(), pred_vel_ned_mps=h3.copy(), helix_pred_ned_m=h3.copy(),
            series_pred_ned_m=h3.copy(), pred_body_m=h3.copy(), k1_per_m=nan, k2_per_m=nan,
            dk1_ds_per_m2=nan, kw=nan, jerk_mps3=nan, straight=False,
            cones_ned_m=self._nan_cones.copy(),
            baselines_ned_m={"straight": h3.copy(), "const_accel": h3.copy(),
                             "circular": h3.copy()},
            alert=alert, gpws=gpws,
        )

    def _state_at(self, t0_us: int, t_us: int
                  ) -> tuple[tuple[float, ...], tuple[float, ...], list[float]] | None:
        """Attitude at t0 as (roll, pitch, yaw) and as L_IB (9 floats, row major), and
        position + velocity (6 floats) at t0, or None (NO_STATE)."""
        att, pos = self._att, self._pos
        if att.count == 0 or pos.count == 0:
            return None
        stale = self._stale_us
        if t_us - att.newest_us > stale or t_us - pos.newest_us > stale:
            return None
        if t0_us < att.oldest_us() or t0_us < pos.oldest_us():
            return None  # a stream that (re)started after t0: nothing to interpolate from
        i0, i1, f = att.bracket(t0_us)
        q = att.values[i0]
        if i0 != i1:
            q = slerp_floats(q, att.values[i1], f)
        rpy = euler_from_quat_floats(*q)
        if t0_us >= pos.newest_us or pos.count == 1:
            # at or after the newest sample (or only one): dead-reckon with its velocity
            pv = list(pos.values[pos.head])
            dt_s = (t0_us - pos.newest_us) * 1e-6
            if dt_s > 0.0:
                pv[0] += dt_s * pv[3]
                pv[1] += dt_s * pv[4]
                pv[2] += dt_s * pv[5]
        else:
            i0, i1, f = pos.bracket(t0_us)
            pv = _hermite_state(pos, i0, i1, f)
        return rpy, R_ned_from_body_quat_floats(*q), pv

    def _predict(self, t0_us: int, t_us: int, est: list[list[float]]) -> Prediction:
        state = self._state_at(t0_us, t_us)
        if state is None:
            return self._empty(Status.NO_STATE, t0_us, t_us)
        (roll, pitch, yaw), R, pv = state
        v = pv[3:]
        ax, ay, az, gx, gy, gz = est  # per channel: the signal, its derivatives
        af, afd = (ax[0], ay[0], az[0]), (ax[1], ay[1], az[1])
        w, dw, d2w = (gx[0], gy[0], gz[0]), (gx[1], gy[1], gz[1]), (gx[2], gy[2], gz[2])
        gb = (G_MPS2 * R[6], G_MPS2 * R[7], G_MPS2 * R[8])
        a_b, j_b, A_b = cg_kinematics_floats(af, afd, w, dw, d2w, gb, self._ra)
        a_n = _rot(R, a_b)
        A_n = _rot(R, A_b)
        fs = frenet_state(v, a_n, A_n, self._min_speed,
                          self._straight_exit if self._was_straight else self._straight_accel)
        self._was_straight = fs.status is FrenetStatus.STRAIGHT
        if fs.status is FrenetStatus.LOW_SPEED:
            return self._empty(Status.LOW_SPEED, t0_us, t_us)
        if self._gyro_mode:
            # the switch without d2w x R_A (the noisiest term of Eq. 11, zero for a roll
            # acceleration about the x axis the IMU sits on), averaged with a_G and w
            xa, ya, za = self._ra
            ddp, ddq, ddr = d2w
            j_sw = (j_b[0] + ddq * za - ddr * ya, j_b[1] + ddr * xa - ddp * za,
                    j_b[2] + ddp * ya - ddq * xa)
            a_avg, w_avg, (j0, j1, j2) = self._gyro.average.update(a_b, w, j_sw)
        else:
            j0, j1, j2 = j_b
        jerk = math.sqrt(j0 * j0 + j1 * j1 + j2 * j2)
        kw = blend_weight(jerk, self._jerk_lo, self._jerk_hi)
        straight = fs.status is FrenetStatus.STRAIGHT
        k1 = fs.k1_per_m
        if straight:
            k2 = 0.0
            dk1 = 0.0
            fh = fs
            k1h = k2h = 0.0
        elif self._gyro_mode:
            w_n = _rot(R, w)
            w_avg_n = _rot(R, w_avg)
            k2 = torsion_from_rotation(v, w_n)
            dk1 = fs.dk1_ds_per_m2
            a_avg_n = _rot(R, a_avg)
            fh = frenet_state(v, a_avg_n, A_n, self._min_speed, self._straight_accel)
            k1h = fh.k1_per_m
            k2h = torsion_from_rotation(v, w_avg_n) if fh.status is FrenetStatus.OK else 0.0
        else:
            k2 = fs.k2_per_m
            dk1 = fs.dk1_ds_per_m2
            fh = fs
            k1h, k2h = k1, k2
        speed = fs.speed_mps
        nh = self._nh
        psi_dot = turn_rate_radps(roll, pitch, w[1], w[2])
        if self._gyro_mode and not straight:
            # far out: the settling turn, from the steady averages while the averaged
            # helix is a steady turn's (K_W = 1, axis vertical, Eq. 3), else from the
            # instantaneous values and the heading-rate trend; near: the series in
            # transients. Here the output horizons, on plain floats but for the settling
            # turn's integral (the live output step); the GPWS grid in _rest_fields.
            s_near = [speed * x for x in self._h_list]
            arc = self._arc_length(speed, fs.t, a_n, A_n, k1)
            hl = self._h_list
            ser_d, ser_t = series_ned_floats(k1, k2, dk1, [arc_length_m(arc, h) for h in hl],
                                             fs.t, fs.n, fs.b)
            ds = [arc_speed_mps(arc, h) for h in hl]
            tilt = 0.0
            if fh.status is FrenetStatus.OK:
                tilt = helix_axis_tilt_rad(fh.t, fh.b, k1h, k2h)
            wf, w_settle = self._gyro.far_weights(kw, tilt)
            turns, weights = self._gyro.far_turns(v, speed, roll, pitch, yaw, a_avg_n,
                                                  w_avg_n, a_n, w, dw, psi_dot, wf)
            far_d, far_t = self._turns.near(v, turns, weights).tolist()
            flat = fh.status is FrenetStatus.STRAIGHT
            sw = settling_weight(v, speed, pitch) * w_settle
            if sw < 1.0:  # near the vertical: toward the averaged Frenet helix
                far_d, far_t = (x.tolist() for x in _toward_helix(
                    sw, far_d, far_t, k1h, k2h, flat, fh, np.array(s_near), speed))
            # the blend, the series weighing ws = (1 - K_W) fade(h); the state at t0 first,
            # then the positions, then the velocities (one array below)
            x0, y0, z0 = pv[0], pv[1], pv[2]
            d_ned: list[float] = []
            out = pv[:]
            vels: list[float] = []
            c = 1.0 - kw
            for j, fade in enumerate(self._fade_near):
                ws = c * fade
                wn = 1.0 - ws
                i = 3 * j
                (dx, dy, dz), (tx, ty, tz) = far_d[j], far_t[j]
                dx = dx * speed * wn + ws * ser_d[i]
                dy = dy * speed * wn + ws * ser_d[i + 1]
                dz = dz * speed * wn + ws * ser_d[i + 2]
                d_ned += (dx, dy, dz)
                out += (dx + x0, dy + y0, dz + z0)
                sn, ss = speed * wn, ws * ds[j]
                vels += (tx * sn + ss * ser_t[i], ty * sn + ss * ser_t[i + 1],
                         tz * sn + ss * ser_t[i + 2])
            rows = np.array(out + vels).reshape(2 + 2 * nh, 3)
            pos0, vel, pred_ned, pred_vel = rows[0], rows[1], rows[2:2 + nh], rows[2 + nh:]
            d_ser = ser_d
            helix_ned_m = path_ned_m = None
            avg_helix = (k1h, k2h, flat, s_near, fh)
            # how far the far path is a steady model's, which the GPWS look-aheads follow
            steady = wf * w_settle + 1.0 - w_settle
            far_series = (k1, k2, dk1, arc, speed, fs, sw, steady)
        else:
            pos0, vel = np.array(pv[:3]), np.array(pv[3:])
            F = np.array((fs.t, fs.n, fs.b))  # rows t, n, b: dR_F @ F = L_IF dR_F
            s = speed * self._hx
            Fh = F if fh is fs else np.array((fh.t, fh.n, fh.b))
            ser, ser_t = self._ser, self._ser_t
            hel, hel_t = self._hel, self._hel_t
            if straight:
                hel[:] = 0.0
                hel[:, 0] = s
                ser[:] = hel
                hel_t[:] = 0.0
                hel_t[:, 0] = 1.0
                ser_t[:] = hel_t
                ds = speed
            else:
                if fh.status is FrenetStatus.STRAIGHT:
                    hel[:] = 0.0
                    hel[:, 0] = s
                    hel_t[:] = 0.0
                    hel_t[:, 0] = 1.0
                else:
                    helix_frenet(k1h, k2h, s, out=hel)
                    helix_frenet_tangent(k1h, k2h, s[:nh], out=hel_t[:nh])
                arc = self._arc_length(speed, fs.t, a_n, A_n, k1)
                h = self._horizons
                series_frenet(k1, k2, dk1, arc_length_m(arc, self._hx), out=ser)
                series_frenet_tangent(k1, k2, dk1, arc_length_m(arc, h), out=ser_t[:nh])
                ds = arc_speed_mps(arc, h)[:, None]
            d_hel = hel @ Fh
            d_ser = ser @ F
            d_ned = kw * d_hel[:nh] + (1.0 - kw) * d_ser[:nh]  # Eq. 7
            # the GPWS grid (to path_horizon_s): the series faded with the horizon as in
            # gyro mode, the helix beyond; Eq. 6 is a short-range expansion, and its cubic
            # term carried over kilometres puts the path where the aircraft cannot reach
            path_ned_m = d_hel[nh:] + (1.0 - kw) * self._series_fade[nh:] * (d_ser[nh:]
                                                                               - d_hel[nh:])
            d_ser = d_ser[:nh]
            pred_ned = d_ned + pos0
            pred_vel = (kw * speed) * (hel_t[:nh] @ Fh) + (1.0 - kw) * ds * (ser_t[:nh] @ F)
            helix_ned_m = d_hel[:nh]
            avg_helix = far_series = None
        head = dict(
            status=Status.OK, t0_us=t0_us, t_us=t_us, horizons_s=self._horizons,
            pos_ned_m=pos0, vel_ned_mps=vel, pred_ned_m=pred_ned,
            pred_vel_ned_mps=pred_vel, k1_per_m=k1h, k2_per_m=k2h, dk1_ds_per_m2=dk1, kw=kw,
            jerk_mps3=jerk, straight=straight)
        rest = _Rest(t0_us, pos0, vel, a_n, (roll, pitch, yaw), R, kw, psi_dot, d_ned, d_ser,
                     helix_ned_m, avg_helix, path_ned_m, far_series)
        if self.send_first:
            self._rest = rest
            return Prediction(**head, **self._placeholders,
                              alert=Alert.NONE if self._gp is None else self._gp.alert)
        return Prediction(**head, **self._rest_fields(rest))

    @staticmethod
    def _arc_length(speed_mps: float, t, acc_ned_mps2, agility_ned_mps3, k1_per_m: float
                    ) -> tuple[float, float, float]:
        """``arc_length_coefficients`` of the state: the tangential components of the
        c.g. acceleration and agility (NED) along the unit tangent ``t`` (NED)."""
        t0, t1, t2 = t
        a, A = acc_ned_mps2, agility_ned_mps3
        return arc_length_coefficients(speed_mps, a[0] * t0 + a[1] * t1 + a[2] * t2,
                                       A[0] * t0 + A[1] * t1 + A[2] * t2, k1_per_m)

    def _rest_fields(self, rest: _Rest) -> dict:
        """The Prediction fields the trajectory message does not carry: the logged helix,
        series, cockpit view, baselines and cones, and the ground-proximity check on the
        rest of the path (gyro mode: the settling path's GPWS columns, ``SplitTurns.far``)."""
        t0_us, pos0, vel, a_n, euler, R, kw, psi_dot, d_ned, d_ser = rest[:10]
        h, nh = self._horizons, self._nh
        d_ned, d_ser = np.asarray(d_ned).reshape(nh, 3), np.asarray(d_ser).reshape(nh, 3)
        helix = rest.helix_ned_m
        if rest.avg_helix is not None:  # gyro mode: the averaged Frenet helix
            k1h, k2h, flat, s_near, fh = rest.avg_helix
            hel = self._hel[:nh]
            if flat:
                hel[:] = 0.0
                hel[:, 0] = s_near
            else:
                helix_frenet(k1h, k2h, np.array(s_near), out=hel)
            helix = hel @ np.array((fh.t, fh.n, fh.b))
        a_arr = np.array(a_n)
        straight_bl = pos0 + self._h_col * vel
        fields = {
            "helix_pred_ned_m": helix + pos0,
            "series_pred_ned_m": d_ser + pos0,
            "pred_body_m": d_ned @ np.array(R).reshape(3, 3),
            "cones_ned_m": cone_edges(pos0, vel, a_arr, h, self._steps, self._n_max,
                                      lift_axis_ned=(-R[2], -R[5], -R[8]))
            if self._cones else self._no_cones,
            "baselines_ned_m": {
                "straight": straight_bl,
                "const_accel": straight_bl + self._half_h2 * a_arr,
                "circular": circular_continuation(self._zero3, vel, psi_dot, h) + pos0},
        }
        if self._gp is not None:
            if rest.far_series is not None:
                # the blend on the GPWS grid: the settling turn's rest, and the series
                # weighted (1 - K_W) fade(h)
                k1, k2, dk1, arc, speed, fs, sw, steady = rest.far_series
                path = self._turns.far(tangents=False)[0]
                if sw < 1.0:
                    k1h, k2h, flat, _, fh = rest.avg_helix
                    path = _toward_helix(sw, path, None, k1h, k2h, flat, fh,
                                         speed * self._path_t, speed)[0]
                w_ser = self._far_fade * (1.0 - kw)
                scale = np.multiply(w_ser, -speed)
                scale += speed
                path *= scale[:, None]
                path += series_ned_on_grid(k1, k2, dk1, arc, (fs.t, fs.n, fs.b),
                                           self._path_t_powers, w_ser)
            else:
                path = rest.path_ned_m.copy()
                steady = kw
            path += pos0
            r = self._gp.assess(t0_us, pos0.copy(), vel.copy(), a_arr, np.array(euler),
                                self._path_t, path, steady, self._terrain)
            fields["alert"], fields["gpws"] = r.alert, r.log_fields()
        return fields


class _Rest(NamedTuple):
    """What ``_rest_fields`` needs of a prediction after its trajectory: the state, the
    near displacements and series (NED, from the position at t0; (H, 3) arrays or, from
    the gyro mode's float path, flat lists), and either the helix and the GPWS path
    already evaluated (paper mode, straight flight) or what the gyro mode evaluates then
    (the averaged helix's k1, k2, straight flag, arc lengths and Frenet state; the
    series' k1, k2, dk1/ds, arc length coefficients, speed and Frenet state for
    the GPWS grid, and the far path's steady share the look-aheads follow)."""

    t0_us: int
    pos0_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    acc_ned_mps2: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    R_ned_from_body: tuple[float, ...]
    kw: float
    turn_rate_radps: float
    d_ned_m: np.ndarray | list[float]
    d_series_ned_m: np.ndarray | list[float]
    helix_ned_m: np.ndarray | None
    avg_helix: tuple | None
    path_ned_m: np.ndarray | None
    far_series: tuple | None


def _toward_helix(weight: float, disp, tan, k1: float, k2: float, flat: bool, frame,
                  s_m: np.ndarray, speed: float) -> tuple[np.ndarray, np.ndarray | None]:
    """The far path near the vertical: ``weight`` times the settling turn's displacements
    per unit speed ``disp`` (and unit tangents ``tan``, if not None) plus the rest times
    the Frenet helix (Eq. 5) of k1, k2 (a straight line when ``flat``) in ``frame`` at
    arc lengths ``s_m``, as new (H, 3) arrays (``settling_weight``)."""
    F = np.array((frame.t, frame.n, frame.b))
    if flat:
        k1 = k2 = 0.0
    c = 1.0 - weight
    d = np.multiply(disp, weight)
    d += (c / speed) * (helix_frenet(k1, k2, s_m) @ F)
    if tan is None:
        return d, None
    t = np.multiply(tan, weight)
    t += c * (helix_frenet_tangent(k1, k2, s_m) @ F)
    return d, t


def _rot(R: tuple[float, ...], x: tuple[float, float, float] | list[float]
         ) -> tuple[float, float, float]:
    """R @ x for a row-major 3x3 of floats and a float triple."""
    x0, x1, x2 = x
    return (R[0] * x0 + R[1] * x1 + R[2] * x2,
            R[3] * x0 + R[4] * x1 + R[5] * x2,
            R[6] * x0 + R[7] * x1 + R[8] * x2)
