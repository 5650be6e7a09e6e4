"""Gyro-mode intrinsic variables and the far-range path they predict.

The paper's helix (Eq. 5) takes k1, k2 from Eq. 2, i.e. from the agility vector: the
derivative of the acceleration and the second derivative of the gyro signals through the
IMU lever arm, the noisiest outputs of the smoother. Gyro mode keeps the paper's
structure (a long-range steady-flight predictor, the series of Eq. 6 in transients, the
blend K_W) and estimates what the far part needs without differentiating:

``SteadyAverage``
    In steady flight a_G and w are constant in body axes (the body turns with the
    path), so they are averaged over the steady flight so far: Brown's double
    exponential smoothing (no lag on a slow linear drift), restarted at a transient
    (a jump beyond ``TRANSIENT_SIGMAS`` of the smoother's own noise).

``settling_turn``
    The far-range path: a turn about the vertical (a steady turn is a helix about the
    vertical, Eq. 3) whose heading rate starts at the path's own rate chi'_p (from
    a_G: the true curvature now) and converges, with the path lag ``PATH_LAG_S``, to
    the body's heading rate (from the gyros): in steady flight the rate at which the
    body's rotation carries the velocity (``carried_path_rates``: the heading rate
    psi' in a steady turn, 0 in a steady roll about the velocity), in transients psi'.
    The body leads the path: the flight path follows the attitude with the aerodynamic
    lag, so a difference between the two is the turn rate still settling after a
    maneuver. The flight-path angle the same way: its rate starts at gamma'_p (from a_G)
    and converges to the body's, gamma'_b: in steady flight the rate at which the body's
    rotation carries the velocity up or down (``carried_path_rates``: 0 in a level or
    climbing turn and in a roll about the velocity, gamma' itself in a push-over the
    pilot holds), in transients the nose's pitch rate theta'. So a pull-up or push-over
    that the attitude has stopped fades within the lag, and one the body keeps flying
    is kept (the descent toward the terrain that a faded gamma' would have stopped).
    Either lead of the body over the path is shrunk to its significance. In transients the
    trend psi'' of psi' (from the gyro derivative of the smoother, no second
    differentiation) is carried for ``TREND_S``, less when the bank rate is already
    decaying (the roll stops in |phi'/phi''|).

Every correction that an estimate cannot tell from its noise is shrunk to zero:
x -> x (1 - exp(-(x / (k sigma))^2)), ``k = SIGNIFICANCE_SIGMAS`` and sigma the smoother's
steady-state noise of that quantity, so steady and straight flight get no spurious
curvature, trend or pull-up while real ones pass nearly unchanged.

Near a vertical path or attitude (``settling_weight``) the settling turn gives way to the
Frenet helix (Eq. 5) of the averaged intrinsics: a turn about the vertical has no
heading there, and its rates, from a_G over v_h^2 and from the gyros over cos theta,
amplify the noise without bound. A loop, or the pull-through of a vertical dive, is a
helix about a horizontal axis, which the Frenet helix describes at any attitude.

The same helix is the far path of flight that is steady about a tilted axis (a loop
with a yaw rate, a banked loop, a loop with sideslip), which the pipeline tells from a
transient by an established steady average: the turn about the vertical would take
the nose's heading rate there for a turn.

``GyroIntrinsics`` composes these for the pipeline: ``average`` once per output, then
``far_weights``, the shares of the far path's three models (steady settling turn,
transient settling turn, averaged Frenet helix), then ``far_turns``, the settling
path's turns with the steady weight that blends the steady model (averages) with the
transient one (instantaneous values with the trend).

Units SI; NED vectors (north, east, down); heading chi = atan2(v_e, v_n), flight-path
angle gamma = atan2(-v_d, |v_h|) (positive climbing).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from companion.geometry.rotations import pitch_rate_radps
from companion.prediction.helix import SMALL_N

STEADY_ALPHA_MIN = 0.1  # steady averages span up to 1/0.1 outputs
TRANSIENT_SIGMAS = 4.5  # a jump beyond this many noise sigmas ends the steady average
AXIS_TILT_RAD = 0.1  # helix axes tilted this far from the vertical weigh e^-1
TILTED_FROM_RAD = 0.2  # steady flight about an axis tilted beyond this is a tilted helix,
TILTED_FULL_RAD = 0.5  # fully beyond this (tilted_axis_weight),
ESTABLISHED_OUTPUTS = 10  # once the steady average spans this many outputs (not the start
# of a transient)
PATH_LAG_S = 1.0  # the path's rates converge to the body's with this time constant
TREND_S = 0.5  # the heading-rate trend of a transient is carried this long
SIGNIFICANCE_SIGMAS = 2.0  # corrections below ~this many noise sigmas are shrunk away
PANEL_S = 0.25  # Simpson panel width of the far-range path's integral
# near a vertical path or attitude the settling turn gives way to the Frenet helix: fully
# within VERTICAL_ONLY_HELIX_RAD of the vertical, not at all beyond VERTICAL_FADE_RAD
VERTICAL_ONLY_HELIX_RAD = math.radians(5.0)
VERTICAL_FADE_RAD = math.radians(30.0)
_SIN_ONLY_HELIX = math.sin(VERTICAL_ONLY_HELIX_RAD)
_SIN_FADE = math.sin(VERTICAL_FADE_RAD)
_MIN_VH_MPS = 1e-3


def significant(x: float, sigma: float) -> float:
    """x (1 - exp(-(x/sigma)^2)): x itself where |x| >> sigma (exactly, to rounding, beyond
    ~6 sigma), ~x^3/sigma^2 (-> 0) where |x| << sigma, and exactly 0 once that factor is
    below the float resolution (|x| < 1e-8 sigma: a rounding residue of a difference
    that is zero, which then keeps a steady turn on its closed form)."""
    if sigma <= 0.0:
        return x
    u = x / sigma
    if abs(u) < 1e-8:
        return 0.0
    return -x * math.expm1(-u * u)


def vertical_axis_helix(vel_ned_mps, rate_radps: float, horizons_s: np.ndarray) -> np.ndarray:
    """Displacements (H, 3) along the horizontal circle at heading rate ``rate_radps`` with
    the current horizontal velocity plus the current vertical speed (the same path as
    ``baselines.circular_continuation``), exact to rounding for any rate including 0."""
    h = horizons_s
    vn, ve, vd = float(vel_ned_mps[0]), float(vel_ned_mps[1]), float(vel_ned_mps[2])
    if h.size <= SMALL_N:  # plain floats, the same operations
        rate = float(rate_radps)
        hs = h.tolist()
        vals: list[float] = []
        if abs(rate) * (hs[-1] if len(hs) == 1 else max(hs)) < 1e-3:
            for hi in hs:
                u = rate * hi
                u2 = u * u
                S = hi * (1.0 - u2 * (1.0 / 6.0 - u2 / 120.0))
                C = hi * u * (0.5 - u2 * (1.0 / 24.0 - u2 / 720.0))
                vals += (vn * S - ve * C, ve * S + vn * C, vd * hi)
        else:
            c2 = 2.0 / rate
            for hi in hs:
                u = rate * hi
                S = math.sin(u) / rate
                C = math.sin(0.5 * u)
                C = C * (C * c2)
                vals += (vn * S - ve * C, ve * S + vn * C, vd * hi)
        return np.array(vals).reshape(len(hs), 3)
    u = rate_radps * h
    if abs(rate_radps) * float(h[-1] if h.size == 1 else h.max()) < 1e-3:
        u2 = u * u
        S = h * (1.0 - u2 * (1.0 / 6.0 - u2 / 120.0))  # sin(u)/rate
        C = h * u * (0.5 - u2 * (1.0 / 24.0 - u2 / 720.0))  # (1 - cos u)/rate
    else:
        S = np.sin(u) / rate_radps
        C = np.sin(0.5 * u)
        C *= C * (2.0 / rate_radps)
    out = np.empty((h.size, 3))
    out[:, 0] = vn * S - ve * C
    out[:, 1] = ve * S + vn * C
    out[:, 2] = vd * h
    return out


def vertical_axis_helices(vel_ned_mps, rates_radps, horizons_s: np.ndarray) -> np.ndarray:
    """``vertical_axis_helix`` for several heading rates at once: (K, H, 3), the same
    numbers; one numpy pass over all rates when none needs the small-angle series."""
    h = horizons_s
    hmax = float(h[-1] if h.size == 1 else h.max())
    if h.size <= SMALL_N or min(abs(r) for r in rates_radps) * hmax < 1e-3:
        return np.stack([vertical_axis_helix(vel_ned_mps, r, h) for r in rates_radps])
    vn, ve, vd = float(vel_ned_mps[0]), float(vel_ned_mps[1]), float(vel_ned_mps[2])
    r = np.array(rates_radps, dtype=np.float64)[:, None]
    u = r * h
    S = np.sin(u)
    S /= r
    u *= 0.5
    C = np.sin(u)
    C *= C * (2.0 / r)
    out = np.empty((r.shape[0], h.size, 3))
    out[..., 0] = vn * S - ve * C
    out[..., 1] = ve * S + vn * C
    out[..., 2] = vd * h
    return out


def path_rates(vel_ned_mps, acc_ned_mps2) -> tuple[float, float]:
    """(chi', gamma') of the flight path, rad/s, from the c.g. velocity and acceleration.

    chi' = (v_n a_e - v_e a_n) / v_h^2; gamma' = (-v_h a_d + v_d v_h') / |V|^2. chi' is 0
    when the path is vertical (heading undefined)."""
    vn, ve, vd = float(vel_ned_mps[0]), float(vel_ned_mps[1]), float(vel_ned_mps[2])
    an, ae, ad = float(acc_ned_mps2[0]), float(acc_ned_mps2[1]), float(acc_ned_mps2[2])
    vh2 = vn * vn + ve * ve
    v2 = vh2 + vd * vd
    if v2 <= 0.0:
        return 0.0, 0.0
    vh = math.sqrt(vh2)
    if vh < _MIN_VH_MPS:
        return 0.0, -ad * 0.0
    vh_dot = (vn * an + ve * ae) / vh
    return (vn * ae - ve * an) / vh2, (-vh * ad + vd * vh_dot) / v2


def carried_path_rates(vel_ned_mps, omega_ned_radps) -> tuple[float, float]:
    """(chi'_b, gamma'_b), rad/s: the heading and flight-path angle rates at which a body
    rotation omega (NED) carries the velocity, the path rates ``path_rates`` gives for
    dV/dt = omega x V (as while the aerodynamic angles hold).

    In a steady turn chi'_b is the body's heading rate psi' and gamma'_b is 0 (a level or
    climbing turn rotates about the vertical); in a push-over or pull-up held, gamma'_b
    is the pitch rate. In a roll about the velocity both are 0, where
    psi' = (q sin phi + r cos phi) / cos theta swings with the roll (the nose cones about
    V at the angle of attack) and would be taken for a turn. No 1/cos theta: near a
    vertical attitude the gyro noise is not amplified. chi'_b is 0 for a vertical path
    (heading undefined)."""
    vn, ve, vd = float(vel_ned_mps[0]), float(vel_ned_mps[1]), float(vel_ned_mps[2])
    wn, we, wd = float(omega_ned_radps[0]), float(omega_ned_radps[1]), float(omega_ned_radps[2])
    return path_rates(vel_ned_mps, (we * vd - wd * ve, wd * vn - wn * vd, wn * ve - we * vn))


def heading_rate_trend(roll: float, pitch: float, omega_body_radps, domega_body_radps2
                       ) -> tuple[float, float, float]:
    """(psi'', phi', phi'') from the body rates and their derivative (smoother outputs).

    psi' = (q sin phi + r cos phi)/cos theta; with theta' neglected,
    psi'' = (q' sin phi + r' cos phi + phi' (q cos phi - r sin phi))/cos theta,
    phi' = p + (q sin phi + r cos phi) tan theta, phi'' ~ p'. Zeros for a vertical
    attitude."""
    ct = math.cos(pitch)
    if abs(ct) < 1e-6:
        return 0.0, 0.0, 0.0
    p, q, r = float(omega_body_radps[0]), float(omega_body_radps[1]), float(omega_body_radps[2])
    dp, dq, dr = (float(domega_body_radps2[0]), float(domega_body_radps2[1]),
                  float(domega_body_radps2[2]))
    cr, sr = math.cos(roll), math.sin(roll)
    phi_dot = p + (q * sr + r * cr) * math.sin(pitch) / ct
    psi_ddot = (dq * sr + dr * cr + phi_dot * (q * cr - r * sr)) / ct
    return psi_ddot, phi_dot, dp


class HorizonGrid:
    """Integration grid of the settling turn: Simpson panels of at most ``panel_s``
    between 0 and the horizons, so every horizon is a panel end. ``tau_s`` (G,) = 0, then
    per panel its midpoint and its end; ``index`` (H,) of each horizon in it;
    ``weights`` (H, G): the integral from 0 to horizon j of a function sampled on the
    grid is ``weights[j] @ f``.

    The path (the unit tangent) varies on the path lag (1 s), the heading-rate trend
    (0.5 s) and the turn rate: Simpson's rule, O(panel^4), at 0.25 s panels is within
    ~1e-8 of s of a dense integral for an aircraft's turn rates (1e-6 at 1 rad/s), at a
    fifth of the points a 0.025 s trapezoid needs for 1e-6. The angles are linear in the
    rows of ``basis`` (1, tau, the path-lag factor T (1 - e^(-tau/T)), the trend factor
    of ``TREND_S``), precomputed.
    """

    def __init__(self, horizons_s: np.ndarray, panel_s: float = PANEL_S,
                 path_lag_s: float = PATH_LAG_S) -> None:
        h = np.asarray(horizons_s, dtype=np.float64)
        if h.ndim != 1 or h.size == 0 or not np.all(np.isfinite(h)) or np.any(h < 0):
            raise ValueError(f"horizons_s: expected finite times >= 0, got {horizons_s!r}")
        if not (math.isfinite(panel_s) and panel_s > 0):
            raise ValueError(f"panel_s: must be > 0, got {panel_s!r}")
        if not (math.isfinite(path_lag_s) and path_lag_s > 0):
            raise ValueError(f"path_lag_s: must be > 0, got {path_lag_s!r}")
        knots = np.unique(np.concatenate([[0.0], h])).tolist()
        parts = [np.zeros(1)]
        for a, b in itertools.pairwise(knots):
            n = max(1, math.ceil((b - a) / panel_s - 1e-9))
            parts.append(np.linspace(a, b, 2 * n + 1)[1:])  # midpoint, end; per panel
        tau = self.tau_s = np.concatenate(parts)
        self.index = np.searchsorted(tau, h)
        self.horizons_s = h.copy()
        sixth = self._sixth_s = np.diff(tau[::2]) / 6.0  # per panel
        cum = np.zeros((sixth.size + 1, tau.size))  # integral weights up to each panel end
        for p, w6 in enumerate(sixth):
            cum[p + 1] = cum[p]
            cum[p + 1, 2 * p:2 * p + 3] += (w6, 4.0 * w6, w6)
        self.weights = cum[self.index // 2]
        self.path_lag_s = float(path_lag_s)
        self.lag_factor = path_lag_s * -np.expm1(-tau / path_lag_s)
        self.basis = np.stack([np.ones_like(tau), tau, self.lag_factor,
                               self.trend_factor(TREND_S)])
        g = tau.size
        # scratch (up to 2 turns): chi and gamma rows, their cos and sin, the tangents
        self._ang = np.empty((4, g))
        self._cs = np.empty((2, 4, g))
        self._tan = np.empty((3, 2, g))

    @property
    def panel_count(self) -> int:
        return self._sixth_s.size

    def panel_end_integrals(self, f: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The integrals from 0 to each panel end of the rows of ``f`` (r, G) sampled on
        the grid, into ``out`` (r, panel_count + 1; column 0 is tau = 0): Simpson's rule
        panel by panel, then one cumulative sum. The same integrals as ``weights`` at the
        panel ends (horizon j is panel end ``index[j] // 2``), in O(G) rather than the
        O(H G) of a product with them, for many horizons."""
        out[:, 0] = 0.0
        body = out[:, 1:]
        np.multiply(f[:, 1::2], 4.0, out=body)
        body += f[:, 0:-1:2]
        body += f[:, 2::2]
        body *= self._sixth_s
        return np.add.accumulate(out, axis=1, out=out)

    def trend_factor(self, trend_s: float, a: int = 0, b: int | None = None) -> np.ndarray:
        """Grid columns [a, b) of the integral over [0, tau] of T_r (1 - e^(-t/T_r)) dt,
        T_r (tau - T_r (1 - e^(-tau/T_r))), as a new array (``basis`` row 3 holds it for
        ``TREND_S``)."""
        t = self.tau_s[a:b]
        e = np.expm1(t / -trend_s)
        e *= trend_s
        e += t
        e *= trend_s
        return e


def settling_turn(grid: HorizonGrid, vel_ned_mps, track_rate_path: float,
                  path_angle_rate: float, track_rate_body: float, track_accel: float = 0.0,
                  trend_s: float = TREND_S, path_angle_rate_body: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Displacements (H, 3) from the position at t0 and unit tangents (H, 3), NED.

    Heading chi(tau) = chi0 + chi'_b tau + (chi'_p - chi'_b) T (1 - e^(-tau/T))
    + psi'' T_r (tau - T_r (1 - e^(-tau/T_r))), flight-path angle
    gamma(tau) = gamma0 + gamma'_b tau + (gamma'_p - gamma'_b) T (1 - e^(-tau/T)), T the
    grid's path lag and T_r ``trend_s``; constant speed |V|. Positions: |V| times the
    integral of the tangent over the grid; a steady turn (chi'_p = chi'_b,
    gamma'_p = gamma'_b = psi'' = 0) is the closed form ``vertical_axis_helix``, exact to
    rounding at any horizon.
    """
    return settling_path(grid, vel_ned_mps, ((track_rate_path, path_angle_rate,
                                              track_rate_body, track_accel, trend_s,
                                              path_angle_rate_body),), (1.0,))


def settling_path(grid: HorizonGrid, vel_ned_mps, turns, weights
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The blend, with ``weights`` (summing to 1), of one or two ``settling_turn``s given
    as parameter sets ``turns`` of (track_rate_path, path_angle_rate, track_rate_body,
    track_accel, trend_s, path_angle_rate_body): displacements (H, 3) and the blended
    tangents (H, 3), in one pass over the grid (the integral is linear: the tangents are
    blended first)."""
    path = _SettlingPath(grid, vel_ned_mps, turns, weights)
    if path.result is None:
        path.columns(0, grid.tau_s.size)
    disp, tan = path.rows(0, grid.index.size, grid.tau_s.size)
    return disp, tan


class _SettlingPath:
    """One ``settling_path`` in column ranges, so ``SplitTurns`` can stop and resume it:
    the angle coefficients on the grid's basis and the blend weights; ``result`` is set
    where no integral is needed (zero speed, no turn departing from its helix)."""

    __slots__ = ("coef_rows", "grid", "k", "result", "speed", "trends", "wk")

    def __init__(self, grid: HorizonGrid, vel_ned_mps, turns, weights) -> None:
        k = len(turns)
        if not 1 <= k <= 2 or len(weights) != k:
            raise ValueError(f"turns, weights: expected 1 or 2 parameter sets and as many "
                             f"weights, got {k} and {len(weights)}")
        self.grid, self.k, self.result = grid, k, None
        vn, ve, vd = float(vel_ned_mps[0]), float(vel_ned_mps[1]), float(vel_ned_mps[2])
        vh = math.hypot(vn, ve)
        speed = math.sqrt(vh * vh + vd * vd)
        h = grid.horizons_s
        self.speed = speed
        if speed == 0.0:
            self.result = np.zeros((2, h.size, 3))
            self.speed = 1.0  # (per unit speed: zeros too)
            return
        chi0, gam0 = math.atan2(ve, vn), math.atan2(-vd, vh)
        if not any(tp - tb != 0.0 or gp != 0.0 or gb != 0.0 or (ta != 0.0 and ts > 0.0)
                   for tp, gp, tb, ta, ts, gb in turns):  # helices: the closed form
            rates = [t[2] for t in turns]
            bases = vertical_axis_helices(vel_ned_mps, rates, h)
            chi = np.multiply.outer(rates, h)
            chi += chi0
            tan = np.empty((k, h.size, 3))
            np.multiply(np.cos(chi), vh / speed, out=tan[..., 0])
            np.multiply(np.sin(chi), vh / speed, out=tan[..., 1])
            tan[..., 2] = vd / speed
            if k == 1:
                self.result = np.stack((bases[0], tan[0]))
            else:
                w0, w1 = weights
                self.result = np.stack((w0 * bases[0] + w1 * bases[1],
                                        w0 * tan[0] + w1 * tan[1]))
            return
        # angles on the basis (1, tau, lag factor, trend factor of TREND_S); a trend of
        # another span is added by ``columns`` (and folded into the coefficients by
        # ``SplitTurns.near``)
        chi_rows, gam_rows, trends = [], [], []
        for i, (tp, gp, tb, ta, ts, gb) in enumerate(turns):
            chi_rows.append((chi0, tb, tp - tb, ta if ts == TREND_S else 0.0))
            gam_rows.append((gam0, gb, gp - gb, 0.0))
            if ta != 0.0 and ts > 0.0 and ts != TREND_S:
                trends.append((i, ta, ts))
        self.coef_rows = chi_rows + gam_rows
        self.trends = trends
        self.wk = weights

    def columns(self, a: int, b: int) -> None:
        """Grid columns [a, b) of the angles and unit tangents (column by column: any
        split gives the same numbers)."""
        grid, k = self.grid, self.k
        ang = grid._ang[:2 * k, a:b]  # chi rows, then gamma rows
        np.matmul(np.array(self.coef_rows), grid.basis[:, a:b], out=ang)
        for i, ta, ts in self.trends:
            tf = grid.trend_factor(ts, a, b)
            tf *= ta
            ang[i] += tf
        cs = grid._cs[:, :2 * k, a:b]
        np.cos(ang, out=cs[0])
        np.sin(ang, out=cs[1])
        tan = grid._tan[:, :k, a:b]
        np.multiply(cs[:, :k], cs[0, k:], out=tan[:2])  # (cos chi, sin chi) cos gamma
        np.negative(cs[1, k:], out=tan[2])

    def rows(self, r0: int, r1: int, cols: int, per_speed: bool = False) -> np.ndarray:
        """Horizons [r0, r1) of the blend, (2, r1 - r0, 3): [0] displacements (divided by
        |V| with ``per_speed``), [1] unit tangents, from grid columns [0, cols)
        (``columns`` must have filled them; the horizons must end by then)."""
        if self.result is not None:
            out = self.result[:, r0:r1]
            return out / np.array((self.speed, 1.0))[:, None, None] if per_speed else out
        grid = self.grid
        tan = np.array(self.wk, dtype=np.float64) @ grid._tan[:, :self.k, :cols]  # blended
        out = np.empty((2, r1 - r0, 3))
        np.matmul(grid.weights[r0:r1, :cols], tan.T, out=out[0])
        if not per_speed:
            out[0] *= self.speed
        out[1] = tan.T[grid.index[r0:r1]]
        return out


def settling_weight(vel_ned_mps, speed_mps: float, pitch_rad: float) -> float:
    """Weight of the settling turn (the rest: the Frenet helix, Eq. 5) by how far the path
    and the body are from the vertical: 1 beyond ``VERTICAL_FADE_RAD`` of it, 0 within
    ``VERTICAL_ONLY_HELIX_RAD``, a smoothstep in the cosine of the path angle (or of the
    pitch, the smaller) between.

    The settling turn is a turn about the vertical in heading and flight-path angle:
    heading and its rates are undefined at a vertical path and amplified by 1/cos near
    one (chi' = (v_n a_e - v_e a_n)/v_h^2, psi' = (q sin phi + r cos phi)/cos theta), so
    in a loop or the pull-through of a vertical dive the noise of a_G and the gyros
    grows without bound there (with the F-16's sensor noise, 60 % of the distance off at
    5 s within 5 degrees of the vertical). The Frenet helix has no such axis."""
    vn, ve = float(vel_ned_mps[0]), float(vel_ned_mps[1])
    c = min(math.sqrt(vn * vn + ve * ve) / speed_mps, math.cos(pitch_rad))
    if c >= _SIN_FADE:
        return 1.0
    if c <= _SIN_ONLY_HELIX:
        return 0.0
    x = (c - _SIN_ONLY_HELIX) / (_SIN_FADE - _SIN_ONLY_HELIX)
    return x * x * (3.0 - 2.0 * x)


def helix_axis_tilt_rad(t, b, k1_per_m: float, k2_per_m: float) -> float:
    """The angle between the helix axis (the Darboux vector k2 t + k1 b, NED) and the
    vertical, 0 .. pi/2 (0 without an axis: k1 = k2 = 0)."""
    a0 = k2_per_m * t[0] + k1_per_m * b[0]
    a1 = k2_per_m * t[1] + k1_per_m * b[1]
    a2 = k2_per_m * t[2] + k1_per_m * b[2]
    norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if norm == 0.0:
        return 0.0
    return math.acos(min(1.0, abs(a2) / norm))


def vertical_axis_weight(t, b, k1_per_m: float, k2_per_m: float,
                         tilt_rad: float = AXIS_TILT_RAD) -> float:
    """exp(-(tilt/tilt_rad)^2) of ``helix_axis_tilt_rad``: 1 for a steady turn, small for
    a helix a transient has tilted."""
    return _vertical_weight(helix_axis_tilt_rad(t, b, k1_per_m, k2_per_m), tilt_rad)


def _vertical_weight(tilt_rad: float, scale_rad: float = AXIS_TILT_RAD) -> float:
    return math.exp(-((tilt_rad / scale_rad) ** 2))


def tilted_axis_weight(tilt_rad: float) -> float:
    """How far a helix axis ``tilt_rad`` from the vertical is a tilted one (a loop, a
    banked loop): 0 up to ``TILTED_FROM_RAD`` (a steady turn's axis with its noise), 1
    beyond ``TILTED_FULL_RAD``, a smoothstep between."""
    if tilt_rad <= TILTED_FROM_RAD:
        return 0.0
    if tilt_rad >= TILTED_FULL_RAD:
        return 1.0
    x = (tilt_rad - TILTED_FROM_RAD) / (TILTED_FULL_RAD - TILTED_FROM_RAD)
    return x * x * (3.0 - 2.0 * x)


class SteadyAverage:
    """a_G, w (body axes) and a switch jerk averaged over the steady flight so far.

    Brown's double exponential smoothing (s1 = EMA(x), s2 = EMA(s1), level 2 s1 - s2: no
    lag on a linear drift, such as the slow settling after a maneuver) with
    alpha = max(1/n, STEADY_ALPHA_MIN), n the updates since the restart; the jerk (zero
    mean when steady) by the EMA alone. A jump of a_G or w beyond ``jump_accel_mps2`` or
    ``jump_gyro_radps`` in any component from the average is a transient: everything
    restarts from the current values.
    """

    def __init__(self, jump_accel_mps2: float, jump_gyro_radps: float,
                 alpha_min: float = STEADY_ALPHA_MIN) -> None:
        for name, v in (("jump_accel_mps2", jump_accel_mps2),
                        ("jump_gyro_radps", jump_gyro_radps)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be > 0, got {v!r}")
        if not (0 < alpha_min <= 1):
            raise ValueError(f"alpha_min: must be in (0, 1], got {alpha_min!r}")
        self._ja, self._jw, self._amin = float(jump_accel_mps2), float(jump_gyro_radps), alpha_min
        self._s1 = [0.0] * 9
        self._s2 = [0.0] * 6
        self.count = 0

    def reset(self) -> None:
        self.count = 0

    def update(self, a_b, w, j) -> tuple[tuple[float, float, float], tuple[float, float, float],
                                         tuple[float, float, float]]:
        """Add one output's a_G, w, jerk (body); return their averages (a_G, w, jerk)."""
        s1, s2 = self._s1, self._s2
        n = self.count
        if n:
            ja, jw = self._ja, self._jw
            for i in range(3):
                if abs(a_b[i] - s1[i]) > ja or abs(w[i] - s1[3 + i]) > jw:
                    n = 0
                    break
        if n == 0:
            s1[0], s1[1], s1[2] = a_b
            s1[3], s1[4], s1[5] = w
            s1[6], s1[7], s1[8] = j
            s2[:] = s1[:6]
            self.count = 1
        else:
            n += 1
            self.count = n
            alpha = max(1.0 / n, self._amin)
            for i in range(3):
                s1[i] += alpha * (a_b[i] - s1[i])
                s1[3 + i] += alpha * (w[i] - s1[3 + i])
                s1[6 + i] += alpha * (j[i] - s1[6 + i])
            for i in range(6):
                s2[i] += alpha * (s1[i] - s2[i])
        return ((2.0 * s1[0] - s2[0], 2.0 * s1[1] - s2[1], 2.0 * s1[2] - s2[2]),
                (2.0 * s1[3] - s2[3], 2.0 * s1[4] - s2[4], 2.0 * s1[5] - s2[5]),
                (s1[6], s1[7], s1[8]))


class GyroIntrinsics:
    """The gyro-mode estimator: steady averages and the far-range settling turn.

    ``sigma_accel_mps2``, ``sigma_gyro_radps`` and ``sigma_gyro_rate_radps2`` are the
    steady-state noise (1 sigma) of the smoothed accelerometer, gyro and gyro
    derivative (``FixedLagSmoother`` covariance at the lag); ``lever_m`` is |R_A|.
    They scale the transient detector and the significance shrinkage.
    """

    def __init__(self, horizons_s: np.ndarray, sigma_accel_mps2: float,
                 sigma_gyro_radps: float, sigma_gyro_rate_radps2: float,
                 lever_m: float = 0.0) -> None:
        for name, v in (("sigma_accel_mps2", sigma_accel_mps2),
                        ("sigma_gyro_radps", sigma_gyro_radps),
                        ("sigma_gyro_rate_radps2", sigma_gyro_rate_radps2)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be > 0, got {v!r}")
        if not (math.isfinite(lever_m) and lever_m >= 0):
            raise ValueError(f"lever_m: must be >= 0, got {lever_m!r}")
        self.grid = HorizonGrid(horizons_s)
        self.average = SteadyAverage(
            TRANSIENT_SIGMAS * math.hypot(sigma_accel_mps2, sigma_gyro_rate_radps2 * lever_m),
            TRANSIENT_SIGMAS * sigma_gyro_radps)
        k = SIGNIFICANCE_SIGMAS
        self._sig_a = k * sigma_accel_mps2  # divided by |V| for a path rate
        self._sig_lead_w = k * sigma_gyro_radps
        self._sig_trend = k * sigma_gyro_rate_radps2

    def reset(self) -> None:
        self.average.reset()

    def far_weights(self, kw: float, tilt_rad: float) -> tuple[float, float]:
        """How the far path divides among its three models, from the blend weight K_W and
        the averaged Frenet helix axis' ``tilt_rad`` from the vertical: (the steady
        model's share of the settling turns, the settling turns' share of the far path;
        the rest is the averaged Frenet helix).

        Steady (K_W) about a vertical axis (``vertical_axis_weight``): the steady settling
        turn. Steady about a tilted axis (``tilted_axis_weight``), once the average spans
        ``ESTABLISHED_OUTPUTS`` outputs: the helix itself, as a loop with a yaw rate, a
        banked loop or a loop with sideslip is. The rest, transients (a roll-in restarts
        the average all through it): the transient settling turn."""
        vaw = _vertical_weight(tilt_rad)
        w_tilted = 0.0
        if tilt_rad > TILTED_FROM_RAD:
            est = min(1.0, (self.average.count - 1) / (ESTABLISHED_OUTPUTS - 1))
            w_tilted = kw * (1.0 - vaw) * est * tilted_axis_weight(tilt_rad)
        w_settle = 1.0 - w_tilted
        return (kw * vaw / w_settle if w_settle > 0.0 else 1.0), w_settle

    def _lead_sigma(self, speed_mps: float) -> float:
        """The noise scale of a body rate's lead over a path rate: the gyro's and the
        accelerometer's over |V|, each at its significance."""
        return math.hypot(self._sig_lead_w, self._sig_a / speed_mps)

    def steady_rates(self, vel_ned_mps, speed_mps: float, a_avg_ned_mps2,
                     w_avg_ned_radps) -> tuple[float, float, float, float]:
        """(chi'_p, gamma'_p, chi'_b, gamma'_b) of the steady model, each shrunk to its
        significance: the path rates against the accelerometer noise over |V|, the body's
        leads over the path (``carried_path_rates`` of the averaged w) against the gyro
        noise."""
        cp, gp = path_rates(vel_ned_mps, a_avg_ned_mps2)
        cb, gb = carried_path_rates(vel_ned_mps, w_avg_ned_radps)
        sig_p = self._sig_a / speed_mps
        cp_s = significant(cp, sig_p)
        gp_s = significant(gp, sig_p)
        sig_lead = self._lead_sigma(speed_mps)
        return (cp_s, gp_s, cp_s + significant(cb - cp, sig_lead),
                gp_s + significant(gb - gp, sig_lead))

    def far_turns(self, vel_ned_mps, speed_mps: float, roll: float, pitch: float, yaw: float,
                  a_avg_ned_mps2, w_avg_ned_radps, a_ned_mps2, omega_body_radps,
                  domega_body_radps2, heading_rate_radps: float, steady_weight: float
                  ) -> tuple[tuple, tuple[float, ...]]:
        """The far-range path as ``settling_path`` parameter sets and their weights.

        ``steady_weight`` (0..1) of the steady model (averaged a_G, and w in NED); the
        rest goes to the transient model: instantaneous path rates (a_G), the nose's
        heading rate ``heading_rate_radps`` psi' and pitch rate theta' (its lead over
        gamma'_p shrunk to its significance; with the sign of the Euler triple whose yaw is
        the path's heading: across the vertical the body's triple flips to (roll + pi,
        pi - pitch, yaw + pi) before or after the path's does, and theta' with it), and the
        trend psi'' of psi' over ``TREND_S``
        (shorter when the bank rate decays: the roll stops in |phi'/phi''|, the trend is
        carried half of that). The transient reads a roll about the velocity as the start
        of a turn, psi' leading the new turn by p tan(theta): in a reversal it is; in a
        continuous aileron roll it is not, and only the steady model (which takes the
        carried rate, 0 there) gets it right.
        """
        if steady_weight > 0.0:
            cp, gp, cb, gb = self.steady_rates(vel_ned_mps, speed_mps, a_avg_ned_mps2,
                                               w_avg_ned_radps)
            steady = (cp, gp, cb, 0.0, TREND_S, gb)
            if steady_weight >= 1.0:
                return (steady,), (1.0,)
        cpi, gpi = path_rates(vel_ned_mps, a_ned_mps2)
        sig_lead = self._lead_sigma(speed_mps)
        theta_d = pitch_rate_radps(roll, float(omega_body_radps[1]), float(omega_body_radps[2]))
        if float(vel_ned_mps[0]) * math.cos(yaw) + float(vel_ned_mps[1]) * math.sin(yaw) < 0.0:
            theta_d = -theta_d
        gbi = gpi + significant(theta_d - gpi, sig_lead)
        psi_dd, phi_d, phi_dd = heading_rate_trend(roll, pitch, omega_body_radps,
                                                   domega_body_radps2)
        psi_dd = significant(psi_dd, self._sig_trend)
        trend_s = TREND_S
        if phi_d * phi_dd < 0.0:
            trend_s = min(trend_s, max(0.5 * abs(phi_d / phi_dd), 1e-3))
        transient = (cpi, gpi, heading_rate_radps, psi_dd, trend_s, gbi)
        if steady_weight <= 0.0:
            return (transient,), (1.0,)
        return (steady, transient), (steady_weight, 1.0 - steady_weight)


class SplitTurns:
    """``settling_path`` in two parts: ``near()`` gives the rows of the first ``n_near``
    horizons from the grid columns up to the last of them, ``far()`` the other rows from
    the whole grid. So the output horizons can be sent before the long ground-proximity
    grid is computed. Both are the one-pass path's numbers to rounding, and the same for
    any caller that splits the same way.

    ``near()`` is the latency-critical step of a live output, so it makes as few numpy
    calls as the numbers allow, into scratch sized at construction: the angles on the
    near columns (one matmul), their cos and sin, each turn's unit tangents, then one
    matmul with the precomputed (Simpson weights | horizon selection) matrix gives every
    turn's displacements and tangents at once, blended afterwards (the integral is
    linear). ``far()`` runs at every output with the ground-proximity check: it takes the
    near columns' tangents from that scratch, computes the other columns the same way,
    blends the tangents and integrates them panel by panel (a cumulative sum: the far
    horizons are many, and one panel apart). The scratch is shared: results are valid
    until the next call, and ``far()`` belongs to the latest ``near()`` only."""

    def __init__(self, grid: HorizonGrid, n_near: int) -> None:
        if not 1 <= n_near <= grid.index.size:
            raise ValueError(f"n_near: expected 1 .. {grid.index.size}, got {n_near!r}")
        self.grid = grid
        n = self.n_near = int(n_near)
        cut = self.cut = int(grid.index[:n].max()) + 1  # grid columns the near part needs
        self._path: _SettlingPath | None = None
        g = grid.tau_s.size
        self._near_cols = _ColumnTangents(grid, 0, cut)
        self._far_cols = _ColumnTangents(grid, cut, g)
        # (Simpson weights | one-hot horizon columns): displacements / |V| and tangents
        self._integrate = np.zeros((cut, 2 * n))
        self._integrate[:, :n] = grid.weights[:n, :cut].T
        self._integrate[grid.index[:n], n + np.arange(n)] = 1.0
        self._near_rows = {k: _NearRows(k, n) for k in (1, 2)}
        self._tan = np.empty((3, g))  # far(): the blended tangents on the whole grid
        self._panels = np.empty((3, grid.panel_count + 1))  # and their integrals
        self._far_index = grid.index[n:].copy()
        self._far_panel = self._far_index // 2  # each far horizon's panel end

    def near(self, vel_ned_mps, turns, weights) -> np.ndarray:
        """Rows [0, n_near) of ``settling_path``: (2, n_near, 3), [0] displacements
        divided by |V| (the integral of the unit tangent; the caller scales, on plain
        floats), [1] tangents. A view of the scratch."""
        p = self._path = _SettlingPath(self.grid, vel_ned_mps, turns, weights)
        if p.result is not None:
            return p.rows(0, self.n_near, 0, per_speed=True)
        sc = self._near_cols.fill(p)
        nr = self._near_rows[p.k]
        np.matmul(sc.tan_rows, self._integrate, out=nr.rows)  # (3 k, 2 n)
        if p.k == 2:
            nr.wk[:] = weights
            np.matmul(nr.wk, nr.rows3, out=nr.blend)
        return nr.out

    def far(self, tangents: bool = True) -> np.ndarray:
        """Rows [n_near, H) of the last ``near()``'s path, as ``near`` gives them
        (displacements divided by |V|), a new array; without ``tangents`` only [0], the
        displacements, (1, H - n_near, 3)."""
        p, self._path = self._path, None
        if p is None:
            raise ValueError("far: no near() to continue")
        if p.result is not None:
            out = p.rows(self.n_near, self.grid.index.size, 0, per_speed=True)
            return out if tangents else out[:1]
        k, cut, tan = p.k, self.cut, self._tan
        near_tan = self._near_cols.scratch[k].tan
        far_tan = self._far_cols.fill(p).tan
        if k == 1:
            tan[:, :cut] = near_tan[:, 0]
            tan[:, cut:] = far_tan[:, 0]
        else:
            wk = self._near_rows[2].wk  # near()'s weights
            np.matmul(wk, near_tan, out=tan[:, :cut])
            np.matmul(wk, far_tan, out=tan[:, cut:])
        panels = self.grid.panel_end_integrals(tan, self._panels)
        out = np.empty((2 if tangents else 1, self._far_index.size, 3))
        out[0] = panels.T[self._far_panel]
        if tangents:
            out[1] = tan.T[self._far_index]
        return out


class _ColumnTangents:
    """The unit tangents of a ``_SettlingPath`` on grid columns [a, b): the basis there
    (with a fifth row for a trend of another span than ``TREND_S``) and scratch per
    number of turns."""

    def __init__(self, grid: HorizonGrid, a: int, b: int) -> None:
        self.grid, self.a, self.b = grid, a, b
        self.basis = np.ascontiguousarray(grid.basis[:, a:b])
        self.basis5 = np.vstack((self.basis, np.zeros(b - a)))
        self.tau = self.basis[1].copy()
        self.scratch = {k: _TangentScratch(k, b - a) for k in (1, 2)}

    def fill(self, p: _SettlingPath) -> _TangentScratch:
        """The angles, their cos and sin, and the unit tangents of ``p``: the scratch for
        its number of turns, valid until the next call."""
        sc = self.scratch[p.k]
        rows, trends = p.coef_rows, p.trends
        if trends:
            # T_r (tau - T_r (1 - e^(-tau/T_r))) = T_r tau + T_r^2 expm1(-tau/T_r): the first
            # part on the tau row, the second on the fifth basis row
            i, ta, ts = trends[0]
            rows = [(*r, 0.0) for r in rows]
            c0, c1, c2, c3, _ = rows[i]
            rows[i] = (c0, c1 + ta * ts, c2, c3, ta * ts * ts)
            e = self.basis5[4]
            np.multiply(self.tau, -1.0 / ts, out=e)
            np.expm1(e, out=e)
            np.matmul(np.array(rows), self.basis5, out=sc.ang)
            for i, ta, ts in trends[1:]:
                tf = self.grid.trend_factor(ts, self.a, self.b)
                tf *= ta
                sc.ang[i] += tf
        else:
            np.matmul(np.array(rows), self.basis, out=sc.ang)
        np.cos(sc.ang, out=sc.cos)
        np.sin(sc.ang, out=sc.sin)
        np.multiply(sc.cs_chi, sc.cos_gam, out=sc.tan_xy)  # (cos chi, sin chi) cos gamma
        np.negative(sc.sin_gam, out=sc.tan_z)
        return sc


class _TangentScratch:
    """``_ColumnTangents``' buffers for k turns on its columns, with the views each step
    writes through made once."""

    def __init__(self, k: int, cols: int) -> None:
        self.ang = np.empty((2 * k, cols))  # chi rows, then gamma rows
        cs = np.empty((2, 2 * k, cols))  # cos, sin
        self.cos, self.sin = cs[0], cs[1]
        self.cs_chi, self.cos_gam, self.sin_gam = cs[:, :k], cs[0, k:], cs[1, k:]
        self.tan = np.empty((3, k, cols))  # (x, y, z) rows per turn
        self.tan_xy, self.tan_z = self.tan[:2], self.tan[2]
        self.tan_rows = self.tan.reshape(3 * k, cols)


class _NearRows:
    """``SplitTurns.near``'s results for k turns and n horizons, with the views it writes
    through made once."""

    def __init__(self, k: int, n: int) -> None:
        self.rows = np.empty((3 * k, 2 * n))
        self.rows3 = self.rows.reshape(3, k, 2 * n)
        self.wk = np.empty(k)
        self.blend = np.empty((3, 2 * n))
        # (2, n, 3) views: [0] displacements, [1] tangents
        self.out = (self.rows if k == 1 else self.blend).reshape(3, 2, n).transpose(1, 2, 0)
