"""Reactive GPWS envelopes: mode 1 (excessive descent rate) and mode 2 (excessive
terrain closure rate) against height above terrain.

Source: Honeywell MK VIII EGPWS product specification 965-1176-601 Rev D,
sections 6.2.1 (Mode 1, turbofan curves) and 6.2.2.1 (Mode 2A), whose static
envelopes are straight lines in (altitude rate ft/min, radio altitude ft):

Mode 1, with D the descent rate (ft/min, positive down), h the height above terrain:
  - outer curve, "SINKRATE" (caution):      h = -572 ft + 0.6035 min * D
  - inner curve, "PULL UP" (warning):       h = min(-1620 ft + 1.1133 min * D,
                                                     -400 ft + 0.4 min * D)
    (the two lines cross at 1710 ft/min, 284 ft; the upper one reaches 2450 ft at
    7125 ft/min)
  - active for 10 ft <= h <= 2450 ft; inside means h below the curve.
Mode 2A, with C the terrain closure rate (ft/min, positive when h decreases):
  - inside when 50 ft <= h <= min(-1579 ft + 0.7895 min * C, 522 ft + 0.1968 min * C,
    H_top), H_top = 1650 ft at <= 220 kt rising linearly to 2450 ft at >= 310 kt
    (the lines cross at 3545 ft/min, 1220 ft; 1650 ft is reached at 5733 ft/min).
  - on entry "TERRAIN TERRAIN" (caution); "PULL UP" (warning) when the penetration
    lasts (the specification: about a second beyond two "terrain" messages; here the
    caller's ``mode2_pull_up_after_s``).

In SI the slopes are times (1 ft / (1 ft/min) = 60 s): 0.6035 min = 36.21 s and so on.
``scale`` scales every height and speed of the envelope and keeps the slopes: the same
times to impact, for a vehicle ``scale`` times the size and speed of the airliner the
envelopes were drawn for (scale 1: the published curves; a small UAV may use 0.2).
"""

from __future__ import annotations

import math

import numpy as np

FT_M = 0.3048
KT_MPS = 1852.0 / 3600.0
MIN_S = 60.0

# Mode 1 (965-1176-601 Rev D, 6.2.1, turbofan)
M1_OUTER_H0_M = -572.0 * FT_M
M1_OUTER_SLOPE_S = 0.6035 * MIN_S
M1_INNER_LOW_H0_M = -1620.0 * FT_M
M1_INNER_LOW_SLOPE_S = 1.1133 * MIN_S
M1_INNER_UP_H0_M = -400.0 * FT_M
M1_INNER_UP_SLOPE_S = 0.4 * MIN_S
M1_MIN_H_M = 10.0 * FT_M
M1_MAX_H_M = 2450.0 * FT_M

# Mode 2A (965-1176-601 Rev D, 6.2.2.1)
M2_LOW_H0_M = -1579.0 * FT_M
M2_LOW_SLOPE_S = 0.7895 * MIN_S
M2_UP_H0_M = 522.0 * FT_M
M2_UP_SLOPE_S = 0.1968 * MIN_S
M2_MIN_H_M = 50.0 * FT_M
M2_TOP_LOW_H_M = 1650.0 * FT_M
M2_TOP_HIGH_H_M = 2450.0 * FT_M
M2_TOP_LOW_SPEED_MPS = 220.0 * KT_MPS
M2_TOP_HIGH_SPEED_MPS = 310.0 * KT_MPS


def mode1_level(height_agl_m: np.ndarray, descent_rate_mps: np.ndarray,
                scale: float = 1.0) -> np.ndarray:
    """Mode 1 level per point: 0 none, 1 caution (sink rate), 2 warning (pull up).

    ``descent_rate_mps`` is positive down (NED v_d). Non-finite inputs give 0.
    """
    h = np.asarray(height_agl_m, dtype=np.float64)
    d = np.asarray(descent_rate_mps, dtype=np.float64)
    band = (h >= scale * M1_MIN_H_M) & (h <= scale * M1_MAX_H_M)
    outer = scale * M1_OUTER_H0_M + M1_OUTER_SLOPE_S * d
    inner = np.minimum(scale * M1_INNER_LOW_H0_M + M1_INNER_LOW_SLOPE_S * d,
                       scale * M1_INNER_UP_H0_M + M1_INNER_UP_SLOPE_S * d)
    with np.errstate(invalid="ignore"):
        level = np.where(band & (h < inner), 2, np.where(band & (h < outer), 1, 0))
    return level.astype(np.int8)


def mode2_top_m(speed_mps: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Upper height limit of the mode 2A envelope (m) for a speed (m/s)."""
    v = np.asarray(speed_mps, dtype=np.float64)
    return scale * np.interp(v / scale, [M2_TOP_LOW_SPEED_MPS, M2_TOP_HIGH_SPEED_MPS],
                             [M2_TOP_LOW_H_M, M2_TOP_HIGH_H_M])


def mode2_inside(height_agl_m: np.ndarray, closure_rate_mps: np.ndarray,
                 speed_mps: np.ndarray, scale: float = 1.0,
                 top_m: float | None = None) -> np.ndarray:
    """True where (h, closure rate) is inside the mode 2A envelope.

    ``closure_rate_mps`` is the rate at which the height above terrain decreases
    (descent rate plus the rise of the terrain under the track). ``top_m`` (already
    scaled) lowers the upper limit further: 965-1176-601 Rev D, 1.3.1.2, reduces the mode
    2 envelope "to the TSO minimums" when the forward-looking terrain alerting is
    available and of high integrity (the mode 2B top is 789 ft).
    """
    h = np.asarray(height_agl_m, dtype=np.float64)
    c = np.asarray(closure_rate_mps, dtype=np.float64)
    ceiling = np.minimum(np.minimum(scale * M2_LOW_H0_M + M2_LOW_SLOPE_S * c,
                                    scale * M2_UP_H0_M + M2_UP_SLOPE_S * c),
                         mode2_top_m(speed_mps, scale))
    if top_m is not None:
        ceiling = np.minimum(ceiling, top_m)
    with np.errstate(invalid="ignore"):
        return (h >= scale * M2_MIN_H_M) & (h <= ceiling)


def _min_nan(a: float, b: float) -> float:
    """np.minimum of two floats (NaN if either is NaN)."""
    if a != a or b != b:
        return math.nan
    return a if a <= b else b


def mode1_level_float(height_agl_m: float, descent_rate_mps: float, scale: float = 1.0) -> int:
    """``mode1_level`` of one point, in plain floats (the same operations and result)."""
    h, d = height_agl_m, descent_rate_mps
    if not (scale * M1_MIN_H_M <= h <= scale * M1_MAX_H_M):
        return 0
    inner = _min_nan(scale * M1_INNER_LOW_H0_M + M1_INNER_LOW_SLOPE_S * d,
                     scale * M1_INNER_UP_H0_M + M1_INNER_UP_SLOPE_S * d)
    if h < inner:
        return 2
    return 1 if h < scale * M1_OUTER_H0_M + M1_OUTER_SLOPE_S * d else 0


def _interp_float(x: float, x0: float, x1: float, y0: float, y1: float) -> float:
    """``np.interp(x, [x0, x1], [y0, y1])`` for x0 < x1, with numpy's arithmetic: the end
    values outside and at the ends, else slope (x - x0) + y0 with slope
    (y1 - y0) / (x1 - x0); NaN stays NaN."""
    if x != x:
        return x
    if x < x0:
        return y0
    if x >= x1:
        return y1
    if x == x0:
        return y0
    r = (y1 - y0) / (x1 - x0) * (x - x0) + y0
    if r != r:  # numpy retries from the other end
        r = (y1 - y0) / (x1 - x0) * (x - x1) + y1
        if r != r and y0 == y1:
            r = y0
    return r


def mode2_top_m_float(speed_mps: float, scale: float = 1.0) -> float:
    """``mode2_top_m`` of one speed, in plain floats (the same operations and result)."""
    return scale * _interp_float(speed_mps / scale, M2_TOP_LOW_SPEED_MPS, M2_TOP_HIGH_SPEED_MPS,
                                 M2_TOP_LOW_H_M, M2_TOP_HIGH_H_M)


def mode2_inside_float(height_agl_m: float, closure_rate_mps: float, speed_mps: float,
                       scale: float = 1.0, top_m: float | None = None) -> bool:
    """``mode2_inside`` of one point, in plain floats (the same operations and result).

    The ceiling is only worked out when it can matter: below the envelope's floor, or
    with a ``top_m`` under the floor (the ceiling is at most ``top_m``, or NaN), the
    point is outside whatever the ceiling."""
    h, c = height_agl_m, closure_rate_mps
    floor = scale * M2_MIN_H_M
    if not h >= floor or (top_m is not None and top_m < floor):
        return False
    ceiling = _min_nan(_min_nan(scale * M2_LOW_H0_M + M2_LOW_SLOPE_S * c,
                                scale * M2_UP_H0_M + M2_UP_SLOPE_S * c),
                       mode2_top_m_float(speed_mps, scale))
    if top_m is not None:
        ceiling = _min_nan(ceiling, top_m)
    return h <= ceiling
