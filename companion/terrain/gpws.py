"""Ground-proximity alerting: forward-looking path check, escape feasibility, reactive
mode 1/2 envelopes, and the hysteresis that keeps an alert from chattering.

Levels (``companion.samples.Alert``):

- CAUTION when the predicted path (the blend) comes within ``clearance_buffer_m`` of
  the terrain within the caution look-ahead, or the mode 1 outer curve / mode 2
  envelope is entered;
- WARNING when it does within the warning look-ahead, when the last escape that still
  clears the buffer is at most ``escape_margin_s`` away (or none is left), or on the
  mode 1 inner curve / a lasting mode 2 penetration.

The look-aheads follow the maneuver state K_W (``GpwsParams.lookaheads_s``). Times are
relative to the time of the state (the Prediction's t0). The pure function
``assess_path`` gives the raw level; ``GroundProximity`` adds the mode 2 timer and the
``AlertLatch``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.samples import Alert
from companion.terrain.envelopes import (
    mode1_level,
    mode1_level_float,
    mode2_inside,
    mode2_inside_float,
)
from companion.terrain.escape import ESCAPE_NAMES, bank_and_load_factor, escape_paths_ned
from companion.terrain.grid import TerrainHealth
from companion.terrain.ned import NedTerrain
from companion.terrain.params import GpwsParams, escape_starts, escape_steps, path_steps

_LEVELS = (Alert.NONE, Alert.CAUTION, Alert.WARNING)
_RANK = {Alert.NONE: 0, Alert.CAUTION: 1, Alert.WARNING: 2}
_TEXT = {Alert.NONE: "", Alert.CAUTION: "TERRAIN", Alert.WARNING: "PULL UP"}
_ZERO3 = np.zeros(3)
_T0 = np.zeros(1)
_add_reduce = np.add.reduce
CLOSURE_PROBE_S = 1.0  # the terrain slope for the closure rate is taken over this much track


@dataclass(frozen=True, slots=True)
class GpwsResult:
    """One ground-proximity assessment. Times in s after the state's time, None when
    the quantity does not exist (no breach on the path, no bound on the escape within
    the search window, no terrain)."""

    t_us: int
    alert: Alert  # after hysteresis (equal to raw_alert from assess_path)
    raw_alert: Alert  # this assessment alone
    reason: str  # cause of raw_alert: "path_warning", "escape", "mode1_warning", ... or ""
    time_to_breach_s: float | None  # first time the path is within the buffer
    # least height above terrain on the path in the caution look-ahead, up to the first
    # sample inside the terrain (negative: the path goes into it)
    min_clearance_m: float | None
    time_of_min_clearance_s: float | None
    # time until the latest escape command (reaction delay included) that still clears the
    # buffer; 0 when none does any more, None when escapes stay open over escape_search_s
    time_to_last_escape_s: float | None
    escape: str | None  # the escape that clears for longest (or the least bad one)
    terrain_ok: bool  # terrain known at the aircraft and along the look-ahead
    health: TerrainHealth
    height_agl_m: float | None  # present height above terrain
    descent_rate_mps: float
    closure_rate_mps: float | None  # rate of decrease of height_agl_m
    mode1_level: int  # 0, 1 caution, 2 warning
    mode2_inside: bool
    caution_lookahead_s: float
    warning_lookahead_s: float

    @property
    def threat_level(self) -> int:
        """MAV_COLLISION_THREAT_LEVEL of ``alert``: 0 none, 1 low, 2 high."""
        return _RANK[self.alert]

    @property
    def statustext(self) -> str:
        """Operator text of ``alert``: "PULL UP" (warning), "TERRAIN" (caution) or ""."""
        return _TEXT[self.alert]

    def collision_fields(self) -> dict[str, float | int]:
        """Values for a MAVLink COLLISION message: ``threat_level``,
        ``time_to_minimum_delta`` (s: to the breach, else to the least clearance, else 0)
        and ``altitude_minimum_delta`` (m: the least clearance above the terrain, 0 when
        unknown); ``horizontal_minimum_delta`` is 0 (the terrain is below)."""
        t = self.time_to_breach_s
        if t is None:
            t = self.time_of_min_clearance_s
        return {
            "threat_level": self.threat_level,
            "time_to_minimum_delta": float(t) if t is not None else 0.0,
            "altitude_minimum_delta": (float(self.min_clearance_m)
                                       if self.min_clearance_m is not None else 0.0),
            "horizontal_minimum_delta": 0.0,
        }

    def log_fields(self) -> dict[str, float | int | bool | str | None]:
        """The ``gpws`` object of the prediction log (JSON-ready)."""
        return {
            "alert": self.alert.value,
            "raw_alert": self.raw_alert.value,
            "reason": self.reason,
            "time_to_breach_s": self.time_to_breach_s,
            "min_clearance_m": self.min_clearance_m,
            "time_of_min_clearance_s": self.time_of_min_clearance_s,
            "time_to_last_escape_s": self.time_to_last_escape_s,
            "escape": self.escape,
            "terrain_ok": self.terrain_ok,
            "health": self.health.value,
            "height_agl_m": self.height_agl_m,
            "descent_rate_mps": self.descent_rate_mps,
            "closure_rate_mps": self.closure_rate_mps,
            "mode1_level": self.mode1_level,
            "mode2_inside": self.mode2_inside,
            "caution_lookahead_s": self.caution_lookahead_s,
            "warning_lookahead_s": self.warning_lookahead_s,
        }


def path_time_grid(params: GpwsParams) -> np.ndarray:
    """The time grid (s after t0) on which ``assess`` wants the predicted path:
    0 to ``params.path_horizon_s`` in steps of ``params.path_dt_s``."""
    n = path_steps(params.path_horizon_s, params.path_dt_s)
    return params.path_dt_s * np.arange(n + 1)


def straight_line_path(pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray,
                       path_t_s: np.ndarray) -> np.ndarray:
    """Constant-velocity projection (M, 3): what ArduPilot's avoidance projects."""
    t = np.asarray(path_t_s, dtype=np.float64)
    return np.asarray(pos_ned_m, dtype=np.float64) + t[:, None] * np.asarray(vel_ned_mps,
                                                                             dtype=np.float64)


def first_breach_s(t_s: np.ndarray, clearance_m: np.ndarray, buffer_m: float) -> float | None:
    """First time the clearance (M,) drops below ``buffer_m``, linear between samples."""
    below = clearance_m < buffer_m
    if not below.size:
        return None
    i = int(below.argmax())  # the first True, or 0 when there is none
    if not below[i]:
        return None
    if i == 0:
        return float(t_s[0])
    c0, c1 = clearance_m[i - 1], clearance_m[i]
    return float(t_s[i - 1] + (c0 - buffer_m) / (c0 - c1) * (t_s[i] - t_s[i - 1]))


def _reactive(vel: np.ndarray, clr_now: float, ok_now: bool, clr_probe: float,
              ok_probe: bool) -> tuple[float | None, float, float | None, float]:
    """(height above terrain, descent rate, closure rate, speed) of the present state."""
    vd = float(vel[2])
    speed = math.sqrt(float(vel @ vel))
    if not ok_now:
        return None, vd, None, speed
    closure = vd + (clr_now - clr_probe) / CLOSURE_PROBE_S if ok_probe else None
    return clr_now, vd, closure, speed


def _probe_point(pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
    return np.array([pos[0] + vel[0] * CLOSURE_PROBE_S, pos[1] + vel[1] * CLOSURE_PROBE_S,
                     pos[2]])


def envelope_levels(params: GpwsParams, height_agl_m: float | None, descent_rate_mps: float,
                    closure_rate_mps: float | None, speed_mps: float,
                    with_prediction: bool = False) -> tuple[int, bool]:
    """(mode 1 level 0/1/2, inside the mode 2 envelope) for the present state;
    ``with_prediction``: the predicted path is checked against known terrain, the mode 2
    top is lowered to ``mode2_top_with_prediction_m``."""
    if height_agl_m is None:
        return 0, False
    # one point: the float forms of mode1_level / mode2_inside (same numbers, no numpy calls)
    m1 = mode1_level_float(float(height_agl_m), float(descent_rate_mps),
                           params.envelope_scale) if params.mode1_enabled else 0
    top = params.envelope_scale * params.mode2_top_with_prediction_m if with_prediction \
        else None
    m2 = mode2_inside_float(float(height_agl_m), float(closure_rate_mps), float(speed_mps),
                            params.envelope_scale, top) \
        if params.mode2_enabled and closure_rate_mps is not None else False
    return m1, m2


class _PathGrid:
    """What the assessment derives from the path's time grid alone, once per grid (the
    pipeline hands the same grid to every call): the validity checks, the buffer growth
    term, the grid as a list (for plain-float indexing) and the uniform-step prefix of the
    grid for the escape search's velocity. The numbers are those the per-call code
    would compute from the same grid."""

    __slots__ = ("growth_t2", "key", "size", "step", "t", "t_list", "uniform_n", "valid")

    def __init__(self, t: np.ndarray, growth_mps2: float) -> None:
        t = np.array(t, dtype=np.float64).reshape(-1)
        t.flags.writeable = False
        self.t = t
        self.key = t.tobytes()
        self.size = t.size
        self.t_list = t.tolist()
        self.valid = (bool(np.isfinite(t).all()) and t.size >= 1
                      and bool((t[1:] > t[:-1]).all()))
        half = 0.5 * growth_mps2
        self.growth_t2 = half * (t * t) if half > 0.0 else None
        d = np.diff(t)
        # np.gradient takes a grid as uniform when all its steps equal the first one
        if d.size:
            neq = np.nonzero(d != d[0])[0]
            self.uniform_n = int(neq[0]) if neq.size else d.size
            self.step = d[0]
        else:
            self.uniform_n, self.step = 0, None


def _path_velocity(pp: np.ndarray, grid: _PathGrid, usable: int) -> np.ndarray:
    """``np.gradient(pp, t[:usable], axis=0)`` (usable >= 2), with the uniform-step
    formula written out when the grid's steps are equal (the same operations)."""
    if usable - 1 > grid.uniform_n:
        return np.gradient(pp, grid.t[:usable], axis=0)
    dx = grid.step
    out = np.empty_like(pp)
    out[1:-1] = (pp[2:] - pp[:-2]) / (2.0 * dx)
    out[0] = (pp[1] - pp[0]) / dx
    out[-1] = (pp[-1] - pp[-2]) / dx
    return out


def _interp_rows(s: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """``np.column_stack([np.interp(s, xp, fp[:, k]) for k in range(fp.shape[1])])`` for
    a strictly increasing, finite ``xp``: numpy's arithmetic (slope (f1 - f0) / (x1 - x0),
    then slope (s - x0) + f0; the sample value on an exact hit and at the last point)
    over all columns at once."""
    n = xp.size
    j = np.searchsorted(xp, s, side="right") - 1
    if n < 2 or j.min() < 0 or not np.isfinite(s).all():  # left of the grid, NaN: numpy's
        return np.column_stack([np.interp(s, xp, fp[:, k]) for k in range(fp.shape[1])])
    last = j >= n - 1
    jj = np.minimum(j, n - 2)
    x0 = xp[jj]
    f0 = fp[jj]
    slope = (fp[jj + 1] - f0) / (xp[jj + 1] - x0)[:, None]
    out = slope * (s - x0)[:, None] + f0
    hit = (s == x0) & ~last
    if hit.any():
        out[hit] = f0[hit]
    if last.any():
        out[last] = fp[-1]
    if not np.isfinite(out).all():  # numpy retries a NaN from the other end: numpy's
        return np.column_stack([np.interp(s, xp, fp[:, k]) for k in range(fp.shape[1])])
    return out


def _escape_search(params: GpwsParams, grid: _PathGrid, path: np.ndarray, clr: np.ndarray,
                   usable: int, t_breach: float, vel: np.ndarray, bank: float, nz: float,
                   terrain: NedTerrain) -> tuple[float | None, str | None, bool]:
    """Time to the last escape start that clears the buffer, the best escape, and whether
    all escape paths had terrain."""
    B = params.clearance_buffer_m
    step = params.escape_delay_step_s
    t = grid.t
    t_end = grid.t_list[usable - 1]
    tau_max = min(params.escape_search_s, max(t_breach - params.reaction_delay_s, 0.0) + step,
                  t_end - params.reaction_delay_s)
    if tau_max < 0.0:
        return None, None, True
    tau = step * np.arange(escape_starts(tau_max, step))
    s = tau + params.reaction_delay_s
    tt, pp, cc = t[:usable], path[:usable], clr[:usable]
    if usable >= 2:
        vp = _path_velocity(pp, grid, usable)
        vp[0] = vel
        pv = _interp_rows(s, tt, np.concatenate([pp, vp], axis=1))
        p0, v0 = pv[:, :3], pv[:, 3:]
    else:
        vp = vel[None, :]
        p0 = np.column_stack([np.interp(s, tt, pp[:, k]) for k in range(3)])
        v0 = np.column_stack([np.interp(s, tt, vp[:, k]) for k in range(3)])
    V = np.sqrt(np.einsum("ij,ij->i", v0, v0))
    gamma = np.arcsin(np.clip(-v0[:, 2] / np.maximum(V, 1e-9), -1.0, 1.0))
    chi = np.arctan2(v0[:, 1], v0[:, 0])
    # least clearance along the path before each escape starts
    cummin = np.minimum.accumulate(cc)
    idx = np.searchsorted(tt, s, side="right") - 1
    np.maximum(idx, 0, out=idx)  # the clip to [0, usable - 1] of integers, as two ufuncs
    np.minimum(idx, usable - 1, out=idx)
    pre = np.minimum(cummin[idx], np.interp(s, tt, cc))
    n_steps = escape_steps(params.escape_duration_s, params.path_dt_s)
    K = tau.size
    # the escape paths step-major, (3, J, E, K): looked up by coordinate, least over J.
    # Over flat ground the down coordinate alone decides while north and east stay near
    # the origin: from finite start states every step moves at most V dt (1.01 covers
    # the rounding), so no point of an escape is farther than ``reach`` from it.
    bank_k, nz_k = np.full(K, bank), np.full(K, nz)
    reach = float(np.abs(p0[:, :2]).max()) + 1.01 * max(float(V.max()), 1.0) \
        * params.path_dt_s * n_steps
    if math.isfinite(reach + bank + nz + float(gamma.sum()) + float(chi.sum())) \
            and terrain.flat_within(reach):
        esc = escape_paths_ned(p0, V, gamma, chi, bank_k, nz_k, params, n_steps,
                               horizontal=False)
        c_esc, ok_esc, health = terrain.flat_clearance_m(esc[0].ravel())
    else:
        esc = escape_paths_ned(p0, V, gamma, chi, bank_k, nz_k, params, n_steps)
        c_esc, ok_esc, health = terrain.clearance_ned_m(esc[0].ravel(), esc[1].ravel(),
                                                        esc[2].ravel())
    all_ok = health is TerrainHealth.OK or bool(ok_esc.all())
    c_esc = c_esc.reshape(esc.shape[1:])
    if not all_ok:
        c_esc = np.where(ok_esc.reshape(esc.shape[1:]), c_esc, np.inf)
    margin = np.minimum(c_esc.min(axis=0), pre[None, :]) - B  # (E, K)
    best = margin.max(axis=0)  # (K,)
    if best[0] < 0.0:
        return 0.0, ESCAPE_NAMES[int(np.argmax(margin[:, 0]))], all_ok
    fail = np.nonzero(best < 0.0)[0]
    if fail.size == 0:
        return None, ESCAPE_NAMES[int(np.argmax(margin[:, -1]))], all_ok
    k = int(fail[0])
    m0, m1 = best[k - 1], best[k]
    t_last = float(tau[k - 1] + step * m0 / (m0 - m1))
    return t_last, ESCAPE_NAMES[int(np.argmax(margin[:, k - 1]))], all_ok


def _all_finite(a: np.ndarray) -> bool:
    """``np.isfinite(a).all()``: a finite sum proves it in one reduction (a NaN or an
    infinity makes the sum NaN or infinite); otherwise the element-wise check decides."""
    return math.isfinite(_add_reduce(a, None)) or bool(np.isfinite(a).all())


def _all_finite_floats(values: list[float]) -> bool:
    """``_all_finite`` of a few Python floats."""
    return math.isfinite(sum(values)) or all(map(math.isfinite, values))


def assess_path(params: GpwsParams, t_us: int, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray,
                acc_ned_mps2: np.ndarray, euler_rad: np.ndarray, path_t_s: np.ndarray,
                path_ned_m: np.ndarray, kw: float, terrain: NedTerrain,
                mode2_inside_for_s: float = 0.0, escapes: bool = True,
                known_escape: tuple[float | None, str | None] | None = None) -> GpwsResult:
    """Raw ground-proximity level of one state and its predicted path (no hysteresis).

    ``path_t_s`` (M,) increasing, from the state's time (0); ``path_ned_m`` (M, 3) the
    predicted c.g. positions on it; ``kw`` the blend weight (1 steady .. 0 transient).
    ``mode2_inside_for_s`` is how long the state has been inside the mode 2 envelope
    before this call (the stateful caller tracks it). ``known_escape`` (time to the last
    escape, its name), when given, stands in for the escape search (the caller's
    extrapolation of a recent one). Never raises for a data condition.
    """
    grid = _PathGrid(np.asarray(path_t_s, dtype=np.float64), params.buffer_growth_mps2)
    return _assess(params, grid, t_us, pos_ned_m, vel_ned_mps, acc_ned_mps2, euler_rad,
                   path_ned_m, kw, terrain, mode2_inside_for_s, escapes, known_escape)


def _assess(params: GpwsParams, grid: _PathGrid, t_us: int, pos_ned_m: np.ndarray,
            vel_ned_mps: np.ndarray, acc_ned_mps2: np.ndarray, euler_rad: np.ndarray,
            path_ned_m: np.ndarray, kw: float, terrain: NedTerrain, mode2_inside_for_s: float,
            escapes: bool, known_escape: tuple[float | None, str | None] | None) -> GpwsResult:
    """``assess_path`` on a prepared time grid (see there)."""
    pos = np.asarray(pos_ned_m, dtype=np.float64).reshape(3)
    vel = np.asarray(vel_ned_mps, dtype=np.float64).reshape(3)
    acc = np.asarray(acc_ned_mps2, dtype=np.float64).reshape(3)
    eul = np.asarray(euler_rad, dtype=np.float64).reshape(3)
    path = np.asarray(path_ned_m, dtype=np.float64).reshape(-1, 3)
    M = grid.size
    if path.shape[0] != M:
        raise ValueError(f"path_ned_m: expected ({M}, 3) rows to match path_t_s, "
                         f"got {path.shape}")
    caution_s, warning_s = params.lookaheads_s(kw)
    pl, vl = pos.tolist(), vel.tolist()
    state = pl + vl + acc.tolist() + eul.tolist()
    query = np.empty((M + 2, 3))  # the state, the closure probe, the path
    query[0] = pos
    query[1] = (pl[0] + vl[0] * CLOSURE_PROBE_S, pl[1] + vl[1] * CLOSURE_PROBE_S, pl[2])
    query[2:] = path
    # the largest coordinate: finite shows the path finite (else the element-wise check
    # decides), and over flat ground it bounds north and east for the direct look-up
    reach = float(np.abs(query).max())
    if not (_all_finite_floats(state) and grid.valid
            and (math.isfinite(reach) or _all_finite(path))):
        return _empty(t_us, "bad_input", TerrainHealth.UNAVAILABLE, vl[2], caution_s,
                      warning_s)
    if terrain.flat_within(reach):
        clr_all, ok_all, health = terrain.flat_clearance_m(query[:, 2])
    else:
        clr_all, ok_all, health = terrain.clearance_m(query)
    if health is TerrainHealth.NO_ORIGIN:
        return _empty(t_us, "no_origin", health, vl[2], caution_s, warning_s)
    c_now, c_probe = clr_all[:2].tolist()
    ok_now, ok_probe = ok_all[:2].tolist()
    height, descent, closure, speed = _reactive(vel, c_now, ok_now, c_probe, ok_probe)

    clr = clr_all[2:]
    if health is TerrainHealth.OK:  # every point valid
        usable = M
    else:
        ok = ok_all[2:]
        usable = int(np.argmin(ok)) if not ok.all() else M  # up to the first unknown point
    terrain_ok = ok_now and (usable == M or grid.t_list[usable] > caution_s)
    m1, m2 = envelope_levels(params, height, descent, closure, speed,
                             with_prediction=escapes and M > 1 and terrain_ok)

    # the buffer grows with the horizon by the drift of an unmodelled normal acceleration
    # (buffer_growth_mps2): the prediction's own uncertainty, 1/2 a t^2
    t_breach = None
    n_caution = min(int(grid.t.searchsorted(caution_s, "right")), usable)  # t <= caution_s
    if usable > 0:
        cu = clr if usable == M else clr[:usable]
        g_t2 = grid.growth_t2
        clr_b = cu - (g_t2 if usable == M else g_t2[:usable]) if g_t2 is not None else cu
        if not clr_b.min() >= params.clearance_buffer_m:
            t_breach = first_breach_s(grid.t[:usable], clr_b, params.clearance_buffer_m)
            # beyond the impact the path means nothing: stop at its first sample (clr < 0
            # implies clr_b < buffer, so without a breach there is no impact either)
            into = cu < 0.0
            i_into = int(into.argmax())
            if into[i_into]:
                n_caution = min(n_caution, i_into + 1)
    if n_caution > 0:
        cw = clr[:n_caution]
        i_min = int(cw.argmin())
        min_clr, t_min = float(cw[i_min]), grid.t_list[i_min]
    else:
        min_clr = t_min = None

    t_last = esc_name = None
    if escapes and t_breach is not None and usable >= 1 and known_escape is not None:
        t_last, esc_name = known_escape
    elif escapes and t_breach is not None and usable >= 1:
        bank, nz = bank_and_load_factor(vel, acc, eul)
        t_last, esc_name, esc_ok = _escape_search(params, grid, path, clr, usable, t_breach,
                                                  vel, bank, nz, terrain)
        terrain_ok = terrain_ok and esc_ok

    # the first warning cause, else the first caution cause
    if t_breach is not None and t_breach <= warning_s:
        level, reason = 2, "path_warning"
    elif t_last is not None and t_last <= params.escape_margin_s:
        level, reason = 2, "escape"
    elif m1 == 2:
        level, reason = 2, "mode1_warning"
    elif m2 and mode2_inside_for_s >= params.mode2_pull_up_after_s:
        level, reason = 2, "mode2_warning"
    elif t_breach is not None and t_breach <= caution_s:
        level, reason = 1, "path_caution"
    elif m1 == 1:
        level, reason = 1, "mode1_caution"
    elif m2:
        level, reason = 1, "mode2_caution"
    else:
        level, reason = 0, ("" if terrain_ok else "terrain_unavailable")
    raw = _LEVELS[level]
    return GpwsResult(
        t_us=int(t_us), alert=raw, raw_alert=raw, reason=reason, time_to_breach_s=t_breach,
        min_clearance_m=min_clr, time_of_min_clearance_s=t_min, time_to_last_escape_s=t_last,
        escape=esc_name, terrain_ok=terrain_ok, health=health, height_agl_m=height,
        descent_rate_mps=descent, closure_rate_mps=closure, mode1_level=m1, mode2_inside=m2,
        caution_lookahead_s=caution_s, warning_lookahead_s=warning_s)


def _empty(t_us: int, reason: str, health: TerrainHealth, descent: float, caution_s: float,
           warning_s: float) -> GpwsResult:
    return GpwsResult(
        t_us=int(t_us), alert=Alert.NONE, raw_alert=Alert.NONE, reason=reason,
        time_to_breach_s=None, min_clearance_m=None, time_of_min_clearance_s=None,
        time_to_last_escape_s=None, escape=None, terrain_ok=False, health=health,
        height_agl_m=None, descent_rate_mps=descent if math.isfinite(descent) else 0.0,
        closure_rate_mps=None, mode1_level=0, mode2_inside=False,
        caution_lookahead_s=caution_s, warning_lookahead_s=warning_s)


class AlertLatch:
    """Hysteresis on an alert level: a level is taken at once when the raw level rises
    to it, holds at least ``hold_s``, and lowers (to the raw level) only after the raw
    level has stayed below it for ``clear_s``. A clock going backwards resets it."""

    __slots__ = ("_below_since_us", "_clear_us", "_hold_us", "_last_us", "_level", "_since_us")

    def __init__(self, hold_s: float, clear_s: float) -> None:
        if not (math.isfinite(hold_s) and hold_s >= 0.0):
            raise ValueError(f"hold_s: must be >= 0, got {hold_s}")
        if not (math.isfinite(clear_s) and clear_s >= 0.0):
            raise ValueError(f"clear_s: must be >= 0, got {clear_s}")
        self._hold_us = round(hold_s * 1e6)
        self._clear_us = round(clear_s * 1e6)
        self.reset()

    def reset(self) -> None:
        self._level = 0
        self._since_us = 0
        self._below_since_us: int | None = None
        self._last_us: int | None = None

    @property
    def level(self) -> Alert:
        return _LEVELS[self._level]

    def step(self, t_us: int, raw: Alert) -> Alert:
        if self._last_us is not None and t_us < self._last_us:
            self.reset()
        self._last_us = t_us
        r = _RANK[raw]
        if r >= self._level:
            if r > self._level:
                self._level = r
                self._since_us = t_us
            self._below_since_us = None
        else:
            if self._below_since_us is None:
                self._below_since_us = t_us
            if (t_us - self._since_us >= self._hold_us
                    and t_us - self._below_since_us >= self._clear_us):
                self._level = r
                self._since_us = t_us
                self._below_since_us = None
        return _LEVELS[self._level]


class _Mode2Timer:
    __slots__ = ("_entered_us", "_last_us")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._entered_us: int | None = None
        self._last_us: int | None = None

    def inside_for_s(self, t_us: int) -> float:
        """How long the state has been inside the envelope until the previous call."""
        if self._entered_us is None or (self._last_us is not None and t_us < self._last_us):
            return 0.0
        return (t_us - self._entered_us) * 1e-6

    def update(self, t_us: int, inside: bool) -> None:
        if self._last_us is not None and t_us < self._last_us:
            self._entered_us = None
        if inside:
            if self._entered_us is None:
                self._entered_us = t_us
        else:
            self._entered_us = None
        self._last_us = t_us


class GroundProximity:
    """The stateful ground-proximity monitor: ``assess`` once per prediction.

    >>> gp = GroundProximity(GpwsParams())
    >>> r = gp.assess(t0_us, pos, vel, acc, euler, path_t_s, path_ned_m, kw, terrain)
    >>> r.alert, r.time_to_breach_s, r.time_to_last_escape_s
    """

    def __init__(self, params: GpwsParams) -> None:
        if not isinstance(params, GpwsParams):
            raise ValueError(f"params: expected GpwsParams, got {type(params).__name__}")
        self.params = params
        self._latch = AlertLatch(params.alert_hold_s, params.alert_clear_s)
        self._mode2 = _Mode2Timer()
        self._escape_us = round(params.escape_interval_s * 1e6)
        self._esc: tuple[int, float | None, str | None] | None = None
        self._grids: dict[bytes, _PathGrid] = {}
        self._fixed_t_s: np.ndarray | None = None
        self._fixed_grid: _PathGrid | None = None

    def reset(self) -> None:
        self._latch.reset()
        self._mode2.reset()
        self._esc = None

    @property
    def alert(self) -> Alert:
        return self._latch.level

    def _known_escape(self, t_us: int) -> tuple[float | None, str | None] | None:
        """The last escape search carried forward (its time to the last escape less the
        time since), while it is younger than ``escape_interval_s`` and its answer is not
        near the warning threshold; None: search again."""
        e = self._esc
        if e is None or self._escape_us <= 0:
            return None
        dt_us = t_us - e[0]
        if not 0 <= dt_us < self._escape_us:
            return None
        if e[1] is None:
            return None, e[2]
        t_last = e[1] - dt_us * 1e-6
        if t_last <= self.params.escape_margin_s + self.params.escape_interval_s:
            return None
        return t_last, e[2]

    def path_time_grid(self) -> np.ndarray:
        return path_time_grid(self.params)

    def _grid(self, path_t_s: np.ndarray) -> _PathGrid:
        """The prepared time grid of ``path_t_s``, kept across calls by its content (the
        pipeline alternates between its path grid and the one-point reactive grid), and
        by identity for a read-only array that owns its data (the pipeline's path grid:
        its content cannot change, so it need not be read)."""
        if path_t_s is self._fixed_t_s:
            return self._fixed_grid
        t = np.asarray(path_t_s, dtype=np.float64).reshape(-1)
        key = t.tobytes()
        grid = self._grids.get(key)
        if grid is None:
            if len(self._grids) >= 8:
                self._grids.clear()
            grid = self._grids[key] = _PathGrid(t, self.params.buffer_growth_mps2)
        if _immutable_float_array(path_t_s):
            self._fixed_t_s, self._fixed_grid = path_t_s, grid
        return grid

    def assess(self, t_us: int, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray,
               acc_ned_mps2: np.ndarray, euler_rad: np.ndarray, path_t_s: np.ndarray,
               path_ned_m: np.ndarray, kw: float, terrain: NedTerrain) -> GpwsResult:
        """Assess one state (time ``t_us`` of the state, µs) and its predicted path.

        See ``assess_path`` for the arguments; ``alert`` of the result has the hysteresis.
        """
        grid = self._grid(path_t_s)
        inside_for = self._mode2.inside_for_s(t_us)
        known = self._known_escape(t_us) if grid.size > 1 else None
        r = _assess(self.params, grid, t_us, pos_ned_m, vel_ned_mps, acc_ned_mps2, euler_rad,
                    path_ned_m, kw, terrain, inside_for, True, known)
        if known is None:  # a fresh search (or none needed: no breach on the path)
            searched = r.time_to_breach_s is not None and grid.size > 1 \
                and r.health is not TerrainHealth.NO_ORIGIN
            self._esc = (int(t_us), r.time_to_last_escape_s, r.escape) if searched else None
        elif r.time_to_breach_s is None:
            self._esc = None
        self._mode2.update(t_us, r.mode2_inside)
        level = self._latch.step(t_us, r.raw_alert)
        if level is r.alert:
            return r
        return _replace_alert(r, level)

    def assess_reactive(self, t_us: int, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray,
                        terrain: NedTerrain) -> GpwsResult:
        """Assess without a prediction (status not OK): the mode 1/2 envelopes and the
        present clearance only, through the same timer and hysteresis."""
        pos = np.asarray(pos_ned_m, dtype=np.float64).reshape(1, 3)
        return self.assess(t_us, pos[0], vel_ned_mps, _ZERO3, _ZERO3, _T0, pos, 0.0, terrain)


def _immutable_float_array(x) -> bool:
    """A float64 ndarray that owns its data and is read-only: its content cannot change."""
    return type(x) is np.ndarray and x.base is None and not x.flags.writeable \
        and x.dtype == np.float64


def _replace_alert(r: GpwsResult, level: Alert) -> GpwsResult:
    values = {name: getattr(r, name) for name in GpwsResult.__slots__}
    values["alert"] = level
    return GpwsResult(**values)


# ---------------------------------------------------------------- baselines

def straight_line_alert(params: GpwsParams, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray,
                        terrain: NedTerrain, path_t_s: np.ndarray | None = None
                        ) -> tuple[Alert, float | None]:
    """Baseline: constant-velocity look-ahead, steady look-aheads, no escapes, no envelopes.

    Returns the raw level and the time to the breach of the buffer (or None).
    """
    t = path_time_grid(params) if path_t_s is None else np.asarray(path_t_s, dtype=np.float64)
    pos = np.asarray(pos_ned_m, dtype=np.float64)
    vel = np.asarray(vel_ned_mps, dtype=np.float64)
    if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
        return Alert.NONE, None
    clr, ok, health = terrain.clearance_m(straight_line_path(pos, vel, t))
    if health is TerrainHealth.NO_ORIGIN:
        return Alert.NONE, None
    usable = int(np.argmin(ok)) if not ok.all() else ok.size
    tb = first_breach_s(t[:usable], clr[:usable], params.clearance_buffer_m) if usable else None
    if tb is None:
        return Alert.NONE, None
    if tb <= params.warning_lookahead_steady_s:
        return Alert.WARNING, tb
    if tb <= params.caution_lookahead_steady_s:
        return Alert.CAUTION, tb
    return Alert.NONE, tb


def envelope_alert(params: GpwsParams, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray,
                   terrain: NedTerrain, mode2_inside_for_s: float = 0.0
                   ) -> tuple[Alert, bool]:
    """Baseline: the mode 1/2 envelopes alone (both enabled whatever the params say).

    Returns the raw level and whether the state is inside the mode 2 envelope.
    """
    pos = np.asarray(pos_ned_m, dtype=np.float64)
    vel = np.asarray(vel_ned_mps, dtype=np.float64)
    if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
        return Alert.NONE, False
    clr, ok, health = terrain.clearance_m(np.vstack([pos, _probe_point(pos, vel)]))
    if health is TerrainHealth.NO_ORIGIN:
        return Alert.NONE, False
    height, descent, closure, speed = _reactive(vel, float(clr[0]), bool(ok[0]), float(clr[1]),
                                                bool(ok[1]))
    if height is None:
        return Alert.NONE, False
    m1 = int(mode1_level(height, descent, params.envelope_scale))
    m2 = closure is not None and bool(mode2_inside(height, closure, speed, params.envelope_scale))
    level = m1
    if m2:
        level = max(level, 2 if mode2_inside_for_s >= params.mode2_pull_up_after_s else 1)
    return _LEVELS[level], m2


class StraightLineBaseline:
    """``straight_line_alert`` with the same hysteresis as ``GroundProximity``."""

    def __init__(self, params: GpwsParams) -> None:
        self.params = params
        self._latch = AlertLatch(params.alert_hold_s, params.alert_clear_s)
        self._t = path_time_grid(params)

    def reset(self) -> None:
        self._latch.reset()

    def step(self, t_us: int, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray,
             terrain: NedTerrain) -> Alert:
        raw, _ = straight_line_alert(self.params, pos_ned_m, vel_ned_mps, terrain, self._t)
        return self._latch.step(t_us, raw)


class EnvelopeBaseline:
    """``envelope_alert`` with the mode 2 timer and the same hysteresis."""

    def __init__(self, params: GpwsParams) -> None:
        self.params = params
        self._latch = AlertLatch(params.alert_hold_s, params.alert_clear_s)
        self._mode2 = _Mode2Timer()

    def reset(self) -> None:
        self._latch.reset()
        self._mode2.reset()

    def step(self, t_us: int, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray,
             terrain: NedTerrain) -> Alert:
        raw, inside = envelope_alert(self.params, pos_ned_m, vel_ned_mps, terrain,
                                     self._mode2.inside_for_s(t_us))
        self._mode2.update(t_us, inside)
        return self._latch.step(t_us, raw)
