"""Maneuver and scenario definitions: what the autopilot is asked to fly.

A maneuver is a bank-angle profile and a flight-path-angle profile on the record's
time axis (t = 0 at the first recorded sample), a held airspeed, the altitude at the
record start, and optionally a terrain. The aircraft is flown ``settle_s`` seconds
before t = 0 with the commands frozen at their t = 0 values, so the record opens on an
established steady state (a steady turn is already turning at t = 0).

Bank profile: ``phi_ref(t) = bank_sign(t) * phi_0`` with ``phi_0 = atan(omega V / g)``
for the steady turn rate ``omega`` (a coordinated steady turn, climbing or not, has
psi_dot = g tan(phi) / V). ``bank_sign`` steps smoothly between values; each transition
follows the regularised incomplete beta function I_u(a, a) (C^(a-1) smooth, symmetric),
whose shape parameter ``a`` is solved from the peak roll rate asked for: the peak rate
of a transition of size D over T seconds is D / T * pdf_beta(1/2; a, a).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import betainc, betaln

G_MPS2 = 9.80665
FT_M = 0.3048
V400_MPS = 400.0 * FT_M


def beta_peak_ratio(a: float) -> float:
    """Peak slope of I_u(a, a) on [0, 1] (at u = 1/2): 0.25^(a-1) / B(a, a)."""
    return math.exp((a - 1.0) * math.log(0.25) - betaln(a, a))


def shape_for_peak_ratio(ratio: float) -> float:
    """The beta shape ``a`` >= 1 whose transition has peak slope ``ratio`` x the mean slope."""
    if ratio <= 1.0:
        return 1.0
    lo, hi = 1.0, 200.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if beta_peak_ratio(mid) < ratio:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class Transition:
    """A smooth change of a profile value to ``to`` over [t_start_s, t_start_s + duration_s]."""

    t_start_s: float
    duration_s: float
    to: float
    shape_a: float = 2.0


@dataclass(frozen=True)
class Profile:
    """A scalar command: ``initial`` then the transitions in time order."""

    initial: float
    transitions: tuple[Transition, ...] = ()

    def __post_init__(self) -> None:
        t_end = -math.inf
        for tr in self.transitions:
            if tr.duration_s <= 0.0:
                raise ValueError("transitions: duration_s must be > 0")
            if tr.t_start_s < t_end:
                raise ValueError("transitions: must not overlap and must be in time order")
            t_end = tr.t_start_s + tr.duration_s

    def eval(self, t_s: float) -> tuple[float, float]:
        """Value and time derivative at ``t_s``."""
        value = self.initial
        rate = 0.0
        for tr in self.transitions:
            if t_s <= tr.t_start_s:
                break
            u = (t_s - tr.t_start_s) / tr.duration_s
            if u >= 1.0:
                value = tr.to
                continue
            a = tr.shape_a
            d = tr.to - value
            value = value + d * float(betainc(a, a, u))
            rate = d / tr.duration_s * math.exp(
                (a - 1.0) * math.log(u * (1.0 - u)) - betaln(a, a)) if 0.0 < u < 1.0 else 0.0
            break
        return value, rate

    def eval_many(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out = np.array([self.eval(float(t)) for t in t_s])
        return out[:, 0], out[:, 1]


@dataclass(frozen=True)
class TerrainSpec:
    """Terrain in the track frame of the record start: ``along_m`` forward along the
    initial ground track, ``cross_m`` to its right, both from the c.g. position at t = 0;
    ``height_msl_m(along_m, cross_m)`` is vectorised. It is sampled on a regular lat/lon
    grid of about ``spacing_m`` covering +-``extent_m`` around the origin and written as
    ``NAME.terrain.npz``; the truth's ``terrain_msl_m`` is the bilinear look-up of that grid.

    Kinds (``params``, metres and degrees):
    - ``flat``: ``base_msl_m``;
    - ``ridge``: ``base_msl_m`` plus a cosine-bell ridge of crest ``height_m`` above the base
      and half-width ``half_width_m``; its crest line crosses the direction ``axis_deg``
      (0: straight ahead, 90: to the right) at ``dist_m`` from the start, perpendicular to it;
    - ``slope``: ground rising at ``slope_deg`` from ``dist_m`` ahead in the direction
      ``axis_deg``, up to ``top_m`` above the base.
    """

    kind: str
    params: tuple[tuple[str, float], ...]
    extent_m: float = 8000.0
    spacing_m: float = 30.0

    def param(self, key: str) -> float:
        return dict(self.params)[key]

    def height_msl_m(self, along_m: np.ndarray, cross_m: np.ndarray) -> np.ndarray:
        """Terrain height above MSL (m) at track-frame offsets from the record start."""
        along_m = np.asarray(along_m, dtype=np.float64)
        cross_m = np.asarray(cross_m, dtype=np.float64)
        base = self.param("base_msl_m")
        if self.kind == "flat":
            return np.full(np.broadcast(along_m, cross_m).shape, base)
        ax = math.radians(self.param("axis_deg"))
        d = along_m * math.cos(ax) + cross_m * math.sin(ax) - self.param("dist_m")
        if self.kind == "ridge":
            hw = self.param("half_width_m")
            bell = np.where(np.abs(d) < hw, 0.5 * (1.0 + np.cos(np.pi * d / hw)), 0.0)
            return base + self.param("height_m") * bell
        if self.kind == "slope":
            rise = np.clip(d * math.tan(math.radians(self.param("slope_deg"))), 0.0,
                           self.param("top_m"))
            return base + rise
        raise ValueError(f"kind: unknown terrain kind {self.kind!r}")


@dataclass(frozen=True)
class Maneuver:
    """What to fly. Angles in degrees at this boundary (they are specifications)."""

    name: str
    description: str
    aircraft: str = "f16"
    duration_s: float = 30.0
    speed_mps: float = V400_MPS
    alt_msl_m: float = 1000.0
    heading_deg: float = 0.0
    turn_rate_dps: float = 0.0
    bank_sign: Profile = field(default_factory=lambda: Profile(1.0))
    gamma_deg: Profile = field(default_factory=lambda: Profile(0.0))
    settle_s: float = 25.0
    terrain: TerrainSpec | None = None
    steady_windows_s: tuple[tuple[float, float], ...] = ()
    stop_at_impact: bool = True
    gpws_expect: str = ""   # GPWS scenarios: "impact" (must warn) or "safe" (must not alert)
    gear_down: bool = False  # F-16: gear and its drag down (descents that hold the speed)

    @property
    def phi0_rad(self) -> float:
        return math.atan(math.radians(self.turn_rate_dps) * self.speed_mps / G_MPS2)


def reversal(turn_rate_dps: float, start_s: float, duration_s: float, peak_roll_dps: float,
             speed_mps: float = V400_MPS) -> Profile:
    """Bank sign profile +1 -> -1 from ``start_s`` over ``duration_s`` whose commanded
    bank-rate peak is ``peak_roll_dps``. (The body roll rate p differs a little from the
    Euler bank rate and the aircraft lags its command; the values below are set so that
    the achieved peak of p is the paper's: A 83, B 35, C 30 deg/s.)"""
    phi0 = math.degrees(math.atan(math.radians(turn_rate_dps) * speed_mps / G_MPS2))
    mean = 2.0 * phi0 / duration_s
    a = shape_for_peak_ratio(peak_roll_dps / mean)
    return Profile(1.0, (Transition(start_s, duration_s, -1.0, a),))


BASE_MSL_M = 300.0  # ground level of the GPWS scenarios


def _flat(base: float = BASE_MSL_M) -> TerrainSpec:
    return TerrainSpec("flat", (("base_msl_m", base),))


def _ridge(dist_m: float, height_m: float, half_width_m: float, axis_deg: float = 0.0,
           base: float = BASE_MSL_M) -> TerrainSpec:
    return TerrainSpec("ridge", (("base_msl_m", base), ("dist_m", dist_m),
                                 ("height_m", height_m), ("half_width_m", half_width_m),
                                 ("axis_deg", axis_deg)))


def _dive(name: str, gamma_deg: float, speed_fps: float, t_impact_s: float,
          aircraft: str = "f16", settle_s: float = 25.0) -> Maneuver:
    """A straight descent into flat ground, the F-16 with gear down and the speed brake
    as needed. Steep ones (-20 deg) cannot hold the speed even so: they are entered
    ``settle_s`` before t = 0 and speed up."""
    v = speed_fps * FT_M
    agl = v * math.sin(math.radians(-gamma_deg)) * t_impact_s
    return Maneuver(
        name, f"GPWS: {gamma_deg:g} deg descent at {speed_fps:g} ft/s into flat "
              f"ground ({agl:.0f} m above it at t = 0, impact near {t_impact_s:g} s)",
        aircraft=aircraft, duration_s=t_impact_s + 10.0, speed_mps=v,
        alt_msl_m=BASE_MSL_M + agl, gamma_deg=Profile(gamma_deg), terrain=_flat(),
        steady_windows_s=((0.5, t_impact_s - 1.0),), gpws_expect="impact",
        settle_s=settle_s, gear_down=aircraft == "f16")


def _gpws_scenarios() -> list[Maneuver]:
    v = V400_MPS
    return [
        _dive("gpws_dive_5deg", -5.0, 400.0, 35.0),
        _dive("gpws_dive_10deg", -10.0, 400.0, 30.0),
        _dive("gpws_dive_20deg", -20.0, 400.0, 25.0, settle_s=5.0),
        _dive("gpws_dive_10deg_fast", -10.0, 600.0, 30.0),
        _dive("gpws_dive_3deg_slow", -3.0, 300.0, 40.0),
        Maneuver("gpws_descending_turn_ridge",
                 "GPWS: descending right turn 3 deg/s, -2 deg, 400 m above the plain, "
                 "into a 400 m ridge across the turn",
                 duration_s=40.0, speed_mps=v, alt_msl_m=BASE_MSL_M + 400.0,
                 turn_rate_dps=3.0, gamma_deg=Profile(-2.0),
                 terrain=_ridge(2800.0, 400.0, 1200.0, axis_deg=60.0),
                 steady_windows_s=((0.5, 15.0),), gpws_expect="impact"),
        Maneuver("gpws_reversal_ridge",
                 "GPWS: level left turn 8 deg/s at 250 m above the plain, reversal to the "
                 "right in 6 s at 8 s, into a 400 m ridge",
                 duration_s=40.0, speed_mps=v, alt_msl_m=BASE_MSL_M + 250.0,
                 turn_rate_dps=-8.0, bank_sign=reversal(8.0, 8.0, 6.0, 30.0),
                 terrain=_ridge(REVERSAL_RIDGE_DIST_M, 400.0, 900.0,
                                axis_deg=REVERSAL_RIDGE_AXIS_DEG),
                 steady_windows_s=((0.5, 7.5),), gpws_expect="impact"),
        Maneuver("gpws_low_pass", "GPWS safe: straight and level 150 m above flat ground",
                 speed_mps=v, alt_msl_m=BASE_MSL_M + 150.0, terrain=_flat(),
                 steady_windows_s=((0.5, 29.5),), gpws_expect="safe"),
        Maneuver("gpws_pullup",
                 "GPWS safe: -20 deg dive from 1800 m above the ground, pull-up to +10 deg "
                 "from 5 s to 10 s",
                 speed_mps=v, alt_msl_m=BASE_MSL_M + 1800.0,
                 gamma_deg=Profile(-20.0, (Transition(5.0, 5.0, 10.0, 2.0),)),
                 terrain=_flat(), steady_windows_s=((0.5, 4.5), (14.0, 29.5)),
                 gpws_expect="safe", settle_s=5.0, gear_down=True),
        Maneuver("gpws_leveloff",
                 "GPWS safe: -6 deg descent from 520 m, level-off from 12 s to 18 s "
                 "about 330 m above the ground",
                 speed_mps=v, alt_msl_m=BASE_MSL_M + 520.0,
                 gamma_deg=Profile(-6.0, (Transition(12.0, 6.0, 0.0, 2.0),)),
                 terrain=_flat(), steady_windows_s=((0.5, 11.5), (22.0, 29.5)),
                 gpws_expect="safe", gear_down=True),
        Maneuver("gpws_ridge_overflight",
                 "GPWS safe: level 500 m above the plain over a 250 m ridge 2 km ahead",
                 speed_mps=v, alt_msl_m=BASE_MSL_M + 500.0,
                 terrain=_ridge(2000.0, 250.0, 800.0), steady_windows_s=((0.5, 29.5),),
                 gpws_expect="safe"),
        Maneuver("gpws_climb_over_ridge",
                 "GPWS safe: +12 deg climb from 200 m above the plain over a 600 m ridge "
                 "2.5 km ahead (clears it by about 130 m)",
                 speed_mps=v, alt_msl_m=BASE_MSL_M + 200.0, gamma_deg=Profile(12.0),
                 terrain=_ridge(2500.0, 600.0, 900.0), steady_windows_s=((0.5, 29.5),),
                 gpws_expect="safe"),
    ]


UAV_MPS = 50.0  # the slower aircraft: JSBSim's c172x at about 97 kt


def _uav_scenarios() -> list[Maneuver]:
    return [
        _dive("uav_dive_5deg", -5.0, UAV_MPS / FT_M, 35.0, aircraft="c172x"),
        Maneuver("uav_ridge_descent",
                 "GPWS (c172x, 50 m/s): -3 deg descent from 120 m above the plain into a "
                 "150 m ridge 1.5 km ahead",
                 aircraft="c172x", duration_s=40.0, speed_mps=UAV_MPS,
                 alt_msl_m=BASE_MSL_M + 120.0, gamma_deg=Profile(-3.0),
                 terrain=_ridge(1500.0, 150.0, 600.0), steady_windows_s=((0.5, 15.0),),
                 gpws_expect="impact"),
        Maneuver("uav_low_pass",
                 "GPWS safe (c172x, 50 m/s): straight and level 60 m above flat ground",
                 aircraft="c172x", speed_mps=UAV_MPS, alt_msl_m=BASE_MSL_M + 60.0,
                 terrain=_flat(), steady_windows_s=((0.5, 29.5),), gpws_expect="safe"),
        Maneuver("uav_turn",
                 "c172x, 50 m/s: steady level turn 5 deg/s (no terrain)",
                 aircraft="c172x", speed_mps=UAV_MPS, alt_msl_m=BASE_MSL_M + 300.0,
                 turn_rate_dps=5.0, steady_windows_s=((0.5, 29.5),)),
    ]


# The reversal scenario's ridge: flown over flat ground, the path is 1.8 km along the
# initial track at 22 s and 2.2 km at 26 s, heading back across it; a crest at 2.4 km
# (half-width 900 m, 400 m high) is hit near 24 s, 10 s after the reversal. Without the
# reversal the 8 deg/s left turn never gets more than 0.9 km ahead.
REVERSAL_RIDGE_DIST_M = 2400.0
REVERSAL_RIDGE_AXIS_DEG = 0.0


def _f16_maneuvers() -> list[Maneuver]:
    return [
        Maneuver("A", "steady level turn 14.5 deg/s at 400 ft/s, reversal in 4.5 s at 10 s",
                 turn_rate_dps=14.5, bank_sign=reversal(14.5, 10.0, 4.5, 88.0),
                 steady_windows_s=((0.5, 9.5), (20.0, 29.5))),
        Maneuver("B", "steady level turn 14.5 deg/s at 400 ft/s, reversal in 9 s at 10 s",
                 turn_rate_dps=14.5, bank_sign=reversal(14.5, 10.0, 9.0, 32.0),
                 steady_windows_s=((0.5, 9.5), (23.0, 29.5))),
        Maneuver("C", "steady level turn 8 deg/s at 400 ft/s, reversal in 10 s at 10 s",
                 turn_rate_dps=8.0, bank_sign=reversal(8.0, 10.0, 10.0, 28.3),
                 steady_windows_s=((0.5, 9.5), (23.0, 29.5))),
        Maneuver("climbing_turn", "steady climbing turn 8 deg/s, +12 deg flight path, 400 ft/s",
                 turn_rate_dps=8.0, gamma_deg=Profile(12.0), alt_msl_m=1000.0,
                 steady_windows_s=((0.5, 29.5),)),
        Maneuver("descending_turn",
                 "steady descending turn 8 deg/s, -12 deg flight path, 400 ft/s",
                 turn_rate_dps=8.0, gamma_deg=Profile(-12.0), alt_msl_m=3000.0,
                 steady_windows_s=((0.5, 29.5),)),
        Maneuver("straight", "straight and level at 400 ft/s",
                 steady_windows_s=((0.5, 29.5),)),
    ]


MANEUVERS: dict[str, Maneuver] = {
    m.name: m for m in _f16_maneuvers() + _gpws_scenarios() + _uav_scenarios()}


def get_maneuver(name: str) -> Maneuver:
    """The maneuver called ``name``; KeyError lists the known names."""
    if name not in MANEUVERS:
        raise KeyError(f"unknown maneuver {name!r}; known: {', '.join(MANEUVERS)}")
    return MANEUVERS[name]


def register(m: Maneuver) -> None:
    """Add a maneuver (the GPWS scenarios register themselves)."""
    MANEUVERS[m.name] = m


def gpws_scenario_names(aircraft: str | None = None) -> list[str]:
    """Names of the GPWS scenarios (those with a ``gpws_expect``), optionally of one aircraft."""
    return [m.name for m in MANEUVERS.values()
            if m.gpws_expect and (aircraft is None or m.aircraft == aircraft)]
