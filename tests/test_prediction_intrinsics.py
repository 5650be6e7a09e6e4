"""Gyro-mode intrinsics (companion.prediction.intrinsics) against analytic and dense references."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from companion.geometry.rotations import R_ned_from_body, pitch_rate_radps, turn_rate_radps
from companion.prediction.baselines import circular_continuation
from companion.prediction.intrinsics import (
    GyroIntrinsics,
    HorizonGrid,
    SplitTurns,
    SteadyAverage,
    carried_path_rates,
    heading_rate_trend,
    helix_axis_tilt_rad,
    path_rates,
    settling_path,
    settling_turn,
    settling_weight,
    significant,
    tilted_axis_weight,
    vertical_axis_weight,
)

H = np.array([0.5, 1.0, 2.0, 3.0, 5.0, 10.0, 22.0])


def _dense_reference(vel, cp, gp, cb, cbd, trend_s, lag_s, h, n=400_000, gb=0.0):
    """The settling-turn model integrated by the trapezoid rule on a very fine grid."""
    vn, ve, vd = vel
    vh = math.hypot(vn, ve)
    speed = math.sqrt(vh * vh + vd * vd)
    tau = np.linspace(0.0, h.max(), n + 1)
    f = lag_s * -np.expm1(-tau / lag_s)
    chi = math.atan2(ve, vn) + cb * tau + (cp - cb) * f
    if cbd:
        chi += cbd * trend_s * (tau - trend_s * -np.expm1(-tau / trend_s))
    gam = math.atan2(-vd, vh) + gb * tau + (gp - gb) * f
    tan = np.stack([np.cos(gam) * np.cos(chi), np.cos(gam) * np.sin(chi), -np.sin(gam)], 1)
    pos = np.zeros_like(tan)
    pos[1:] = np.cumsum(0.5 * np.diff(tau)[:, None] * (tan[1:] + tan[:-1]), axis=0)
    return np.stack([np.interp(h, tau, speed * pos[:, k]) for k in range(3)], axis=1)


@pytest.mark.parametrize("rate", [0.25, -0.14, 0.0, 1e-9])
@pytest.mark.parametrize("vel", [(100.0, 60.0, -10.0), (-120.0, 5.0, 25.0), (0.0, 122.0, 0.0)])
def test_settling_turn_with_body_and_path_agreeing_is_the_vertical_axis_helix(vel, rate) -> None:
    grid = HorizonGrid(H)
    v = np.array(vel)
    d, tan = settling_turn(grid, v, rate, 0.0, rate)
    ref = circular_continuation(np.zeros(3), v, rate, H)
    s = np.linalg.norm(v) * H
    assert np.max(np.linalg.norm(d - ref, axis=1) / s) < 1e-12
    dref = np.gradient(ref, axis=0)  # direction check only: unit length and sign of travel
    assert np.max(np.abs(np.linalg.norm(tan, axis=1) - 1.0)) < 1e-12
    assert np.all(np.einsum("ij,ij->i", tan, dref) > 0)


@pytest.mark.parametrize(("cp", "gp", "cb", "cbd", "trend_s", "gb", "tol"), [
    (0.20, 0.0, 0.25, 0.0, 0.5, 0.0, 2e-7),      # heading rate still converging to the body's
    (0.25, 0.004, 0.25, 0.0, 0.5, 0.0, 2e-7),    # a decaying pull-up
    (0.0, -0.03, 0.0, 0.0, 0.5, -0.04, 2e-7),    # a push-over the body steepens
    (-0.05, -0.01, 0.10, 0.03, 0.5, 0.0, 1e-6),  # a reversal with its heading-rate trend
    (0.6, 0.02, -0.4, -0.2, 0.5, 0.01, 1e-5),    # a hard reversal of a slow aircraft
    (0.6, 0.02, -0.4, -0.2, 0.01, 0.0, 1e-5),    # ... whose roll is about to stop
])
def test_settling_turn_matches_a_dense_integration_of_its_model(cp, gp, cb, cbd, trend_s, gb,
                                                                 tol) -> None:
    """Simpson panels of 0.25 s (177 points to 22 s) against 400,000 trapezoid steps."""
    vel = np.array([110.0, -40.0, -8.0])
    grid = HorizonGrid(H)
    assert grid.tau_s.size == 2 * 4 * 22 + 1
    d, _ = settling_turn(grid, vel, cp, gp, cb, cbd, trend_s, gb)
    ref = _dense_reference(vel, cp, gp, cb, cbd, trend_s, grid.path_lag_s, H, gb=gb)
    s = np.linalg.norm(vel) * H
    assert np.max(np.linalg.norm(d - ref, axis=1) / s) < tol


def test_a_split_path_whose_far_rows_start_at_zero_is_the_one_pass_path() -> None:
    """The pipeline's split: the output horizons first, then the ground-proximity grid
    from 0 s, most of whose rows lie among the near columns."""
    vel = np.array([110.0, -40.0, -8.0])
    hz = np.concatenate([[1.0, 2.0, 3.0, 4.0, 5.0], 0.25 * np.arange(41)])
    grid = HorizonGrid(hz)
    split = SplitTurns(grid, 5)
    turns = ((0.2, 0.004, 0.25, 0.0, 0.5, 0.0), (-0.05, -0.01, 0.1, 0.03, 0.3, -0.02))
    for weights in ((0.3, 0.7), (1.0, 0.0)):
        d, t = settling_path(grid, vel, turns, weights)
        split.near(vel, turns, weights)
        df, tf = split.far()
        s = np.linalg.norm(vel) * np.maximum(hz[5:], 1.0)[:, None]
        np.testing.assert_allclose(df * np.linalg.norm(vel) / s, d[5:] / s, rtol=0, atol=1e-13)
        np.testing.assert_allclose(tf, t[5:], rtol=0, atol=1e-15)
    assert np.all(df[0] == 0.0)  # the row at 0 s


def test_a_split_path_and_a_blend_of_two_turns_agree_with_their_parts() -> None:
    """SplitTurns (near horizons, then the rest) gives the one-pass path; the blend of
    two turns is the weighted sum of each alone (the integral is linear)."""
    vel = np.array([110.0, -40.0, -8.0])
    grid = HorizonGrid(H)
    split = SplitTurns(grid, int(np.sum(H <= 3.0)))
    s = np.linalg.norm(vel) * H[:, None]
    for turns, weights in ((((0.2, 0.0, 0.25, 0.0, 0.5, 0.0),), (1.0,)),
                           (((0.2, 0.004, 0.25, 0.0, 0.5, 0.0),
                             (-0.05, -0.01, 0.1, 0.03, 0.3, -0.02)), (0.3, 0.7)),
                           (((0.25, 0.0, 0.25, 0.0, 0.5, 0.0), (0.1, 0.0, 0.2, 0.0, 0.5, 0.0)),
                            (0.6, 0.4))):
        d, t = settling_path(grid, vel, turns, weights)
        dn, tn = split.near(vel, turns, weights).copy()
        df_only = None
        if len(turns) == 2:  # (a second near(): far() belongs to the latest one)
            split.near(vel, turns, weights)
            df_only = split.far(tangents=False)
            split.near(vel, turns, weights)
        df, tf = split.far()
        if df_only is not None:
            assert df_only.shape == (1, *df.shape)
            np.testing.assert_array_equal(df_only[0], df)
        speed = np.linalg.norm(vel)
        np.testing.assert_allclose(np.concatenate([dn, df]) * speed / s, d / s, rtol=0,
                                   atol=1e-13)
        np.testing.assert_allclose(np.concatenate([tn, tf]), t, rtol=0, atol=1e-15)
        parts = [settling_turn(grid, vel, *turn) for turn in turns]
        d_sum = sum(w * p[0] for w, p in zip(weights, parts, strict=True))
        t_sum = sum(w * p[1] for w, p in zip(weights, parts, strict=True))
        # (a turn without departure alone is the closed-form helix; in a blend with one
        # that departs it is integrated too: Simpson's error, ~1e-8 of s at 0.25 rad/s)
        np.testing.assert_allclose(d / s, d_sum / s, rtol=0, atol=1e-8)
        np.testing.assert_allclose(t, t_sum, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="far"):
        split.far()
    with pytest.raises(ValueError, match="n_near"):
        SplitTurns(grid, 0)
    with pytest.raises(ValueError, match="weights"):
        settling_path(grid, vel, ((0.2, 0.0, 0.25, 0.0, 0.5, 0.0),), (0.5, 0.5))


def test_settling_turn_fades_a_flight_path_rate_the_body_does_not_fly() -> None:
    vel = np.array([122.0, 0.0, 0.0])
    gp = 0.01  # rad/s: a pull-up the attitude has stopped: settles with the path lag
    grid = HorizonGrid(H)
    _, tan = settling_turn(grid, vel, 0.0, gp, 0.0)
    gamma = np.arcsin(-tan[:, 2])
    np.testing.assert_allclose(gamma, gp * grid.path_lag_s * -np.expm1(-H / grid.path_lag_s),
                               rtol=1e-12, atol=1e-15)


def test_settling_turn_keeps_a_push_over_the_body_keeps_flying() -> None:
    """The body pitching with the path (gamma'_b = gamma'_p): the vertical circle, whose
    tangent turns at gamma' for good (a faded gamma' stopped the dive within ~1 s)."""
    vel = np.array([122.0, 0.0, 0.0])
    gp = -0.04
    grid = HorizonGrid(H)
    d, tan = settling_turn(grid, vel, 0.0, gp, 0.0, path_angle_rate_body=gp)
    np.testing.assert_allclose(np.arcsin(-tan[:, 2]), gp * H, rtol=1e-12, atol=1e-15)
    radius = 122.0 / abs(gp)
    circle = np.stack([radius * np.sin(abs(gp) * H), np.zeros_like(H),
                       radius * (1.0 - np.cos(gp * H))], axis=1)
    assert np.max(np.linalg.norm(d - circle, axis=1) / (122.0 * H)) < 1e-8


def test_path_rates_of_a_climbing_turn_and_a_pull_up() -> None:
    w, vh, c, chi = 0.2, 120.0, 10.0, 0.7
    vel = (vh * math.cos(chi), vh * math.sin(chi), -c)
    acc = (-w * vh * math.sin(chi), w * vh * math.cos(chi), 0.0)
    cp, gp = path_rates(vel, acc)
    assert cp == pytest.approx(w, rel=1e-14)
    assert abs(gp) < 1e-16
    # pull-up: normal acceleration a_n in the vertical plane, gamma' = a_n / V
    gam, a_n, speed = 0.1, 5.0, 121.0
    vel = (speed * math.cos(gam), 0.0, -speed * math.sin(gam))
    acc = (-a_n * math.sin(gam), 0.0, -a_n * math.cos(gam))
    cp, gp = path_rates(vel, acc)
    assert abs(cp) < 1e-16
    assert gp == pytest.approx(a_n / speed, rel=1e-14)
    assert path_rates((0.0, 0.0, -50.0), (1.0, 2.0, 0.0)) == (0.0, 0.0)  # vertical: no heading
    assert path_rates((0.0, 0.0, 0.0), (1.0, 2.0, 3.0)) == (0.0, 0.0)


def test_significant_keeps_large_values_and_kills_small_ones() -> None:
    sigma = 2e-3
    for x in (6.5 * sigma, -10 * sigma, 0.3, -4.0):
        assert significant(x, sigma) == x
    for x in (1e-2 * sigma, -3e-2 * sigma):
        assert significant(x, sigma) == pytest.approx(x ** 3 / sigma ** 2, rel=1e-3)
    assert significant(0.0, sigma) == 0.0
    assert significant(0.7, 0.0) == 0.7
    assert abs(significant(sigma, sigma)) < sigma  # in between: shrunk, same sign
    assert significant(-sigma, sigma) < 0


def test_heading_rate_trend_matches_finite_differences_of_the_heading_rate() -> None:
    # a rolling, pitching body: Euler angles and body rates consistent along t
    def state(t):
        roll, pitch = 0.4 + 0.6 * t - 0.2 * t * t, 0.08 + 0.01 * t
        droll, dpitch, dyaw = 0.6 - 0.4 * t, 0.01, 0.15 + 0.05 * t
        cr, sr, ct, st = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        p = droll - dyaw * st
        q = dpitch * cr + dyaw * ct * sr
        r = -dpitch * sr + dyaw * ct * cr
        return roll, pitch, np.array([p, q, r]), dyaw, droll

    t, dt = 0.3, 1e-5
    roll, pitch, w, dyaw, droll = state(t)
    dw = (state(t + dt)[2] - state(t - dt)[2]) / (2 * dt)
    psi_dd, phi_d, phi_dd = heading_rate_trend(roll, pitch, w, dw)
    assert turn_rate_radps(roll, pitch, w[1], w[2]) == pytest.approx(dyaw, rel=1e-12)
    assert phi_d == pytest.approx(droll, rel=1e-12)
    # psi'' = 0.05 exactly; the formula neglects theta' (0.01 rad/s here): ~ theta' psi' tan theta
    assert psi_dd == pytest.approx(0.05, abs=2e-3)
    assert phi_dd == pytest.approx(dw[0])


def test_carried_rates_are_the_turn_rate_in_a_turn_and_zero_in_a_roll_about_v() -> None:
    # a steady coordinated turn, climbing: the body turns about the vertical at the turn
    # rate, which carries the heading and leaves the flight-path angle alone
    w_turn, speed, gam = 0.2, 120.0, 0.1
    for chi in (0.3, 2.0, -2.8):
        vel = speed * np.array([math.cos(gam) * math.cos(chi), math.cos(gam) * math.sin(chi),
                                -math.sin(gam)])
        chi_b, gam_b = carried_path_rates(vel, (0.0, 0.0, w_turn))
        assert chi_b == pytest.approx(w_turn, rel=1e-12) and abs(gam_b) < 1e-15
    # a 360 deg/s roll about the velocity (at 5 deg angle of attack): omega is along V,
    # which it does not turn; the nose heading rate psi' would be taken for a turn
    rng = np.random.default_rng(2)
    for vel in rng.normal(0.0, 100.0, (20, 3)):
        rates = carried_path_rates(vel, 2 * math.pi * vel / np.linalg.norm(vel))
        assert np.max(np.abs(rates)) < 1e-12
    alpha, rate = math.radians(5.0), 2 * math.pi
    p_roll, r_roll = rate * math.cos(alpha), rate * math.sin(alpha)  # body axes, wings level
    assert turn_rate_radps(0.0, alpha, 0.0, r_roll) == pytest.approx(r_roll / math.cos(alpha))
    assert R_ned_from_body(np.array([0.0, alpha, 0.0])) @ np.array([p_roll, 0.0, r_roll]) \
        == pytest.approx([rate, 0.0, 0.0])  # omega along the (level, north) velocity
    # a vertical path: heading undefined, 0
    assert carried_path_rates((0.0, 0.0, -speed), (0.1, 0.2, 0.3))[0] == 0.0


def test_carried_flight_path_rate_is_the_pitch_rate_of_a_push_over_and_pitch_rate_agrees() -> None:
    """A wings-level push-over at -0.04 rad/s heading east, 10 deg down: the body's pitch
    rotation (about the horizontal axis across the velocity) carries gamma at that rate."""
    q, gam, chi = -0.04, -0.17, math.pi / 2
    vel = 120.0 * np.array([math.cos(gam) * math.cos(chi), math.cos(gam) * math.sin(chi),
                            -math.sin(gam)])
    omega_ned = q * np.array([-math.sin(chi), math.cos(chi), 0.0])  # the body y axis, level
    chi_b, gam_b = carried_path_rates(vel, omega_ned)
    assert gam_b == pytest.approx(q, rel=1e-12) and abs(chi_b) < 1e-15
    assert pitch_rate_radps(0.0, q, 0.0) == q
    # a coordinated level turn at 60 deg bank: the body rates (0, w sin phi, w cos phi)
    # are a rotation about the vertical, no pitch rate
    w, phi = 0.2, math.radians(60.0)
    assert abs(pitch_rate_radps(phi, w * math.sin(phi), w * math.cos(phi))) < 1e-15


def test_steady_average_is_exact_on_constants_lagless_on_drifts_and_restarts_on_jumps() -> None:
    avg = SteadyAverage(jump_accel_mps2=0.5, jump_gyro_radps=0.01)
    a, w, j = (1.0, 28.0, -3.0), (0.01, 0.2, 0.08), (0.1, 0.0, -0.1)
    for _ in range(50):
        out = avg.update(a, w, j)
    assert avg.count == 50
    np.testing.assert_allclose(out[0], a, rtol=1e-14)
    np.testing.assert_allclose(out[1], w, rtol=1e-14)
    np.testing.assert_allclose(out[2], j, rtol=1e-14)
    # a slow linear drift of a_x: Brown's level follows it without lag
    for k in range(1, 200):
        out = avg.update((1.0 + 1e-3 * k, 28.0, -3.0), w, j)
    assert out[0][0] == pytest.approx(1.0 + 1e-3 * 199, abs=1e-9)
    # a jump beyond the threshold restarts the average from the new values
    out = avg.update((1.0, 29.0, -3.0), w, j)
    assert avg.count == 1 and out[0] == (1.0, 29.0, -3.0)
    avg.reset()
    assert avg.count == 0


def test_vertical_axis_weight_is_one_for_a_vertical_axis_and_small_for_a_tilted_one() -> None:
    # level turn to the right, heading north: t = N, n = E, b = t x n = down
    t, b = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)
    assert vertical_axis_weight(t, b, 2e-3, 0.0) == 1.0
    assert vertical_axis_weight(t, b, 0.0, 0.0) == 1.0
    tilt = 0.2
    w = vertical_axis_weight(t, b, 2e-3 * math.cos(tilt), 2e-3 * math.sin(tilt))
    assert w == pytest.approx(math.exp(-((tilt / 0.1) ** 2)), rel=1e-9)


def test_far_path_of_a_steady_turn_is_the_circle_whatever_the_weight() -> None:
    """Averages and instantaneous values of an exact steady level turn agree, so the steady
    and transient models are the same circle."""
    g = GyroIntrinsics(H, 0.027, 5e-4, 0.0166, 3.0)
    w_turn, vh, chi, roll = 0.25, 121.9, 0.3, math.atan(0.25 * 121.9 / 9.80665)
    vel = np.array([vh * math.cos(chi), vh * math.sin(chi), 0.0])
    acc = (-w_turn * vh * math.sin(chi), w_turn * vh * math.cos(chi), 0.0)
    omega = (0.0, w_turn * math.sin(roll), w_turn * math.cos(roll))  # level: pitch 0
    ref = circular_continuation(np.zeros(3), vel, w_turn, H)
    for wf in (1.0, 0.3, 0.0):
        omega_ned = R_ned_from_body(np.array([roll, 0.0, chi])) @ np.array(omega)
        d, tan = settling_path(g.grid, vel, *g.far_turns(
            vel, vh, roll, 0.0, chi, acc, omega_ned, acc, omega, (0.0, 0.0, 0.0), w_turn, wf))
        assert np.max(np.linalg.norm(d - ref, axis=1) / (vh * H)) < 1e-12
        assert np.max(np.abs(np.linalg.norm(tan, axis=1) - 1.0)) < 1e-12


def test_settling_weight_gives_way_to_the_helix_near_a_vertical_path_or_attitude() -> None:
    """1 (the settling turn only) up to 60 degrees of climb or dive, 0 (the Frenet helix
    only) within 5 degrees of the vertical, falling in between; the body's pitch counts
    as much as the path's angle."""
    def w(gamma_deg: float, pitch_deg: float | None = None) -> float:
        g = math.radians(gamma_deg)
        vel = (120.0 * math.cos(g) * 0.6, 120.0 * math.cos(g) * 0.8, -120.0 * math.sin(g))
        return settling_weight(vel, 120.0, math.radians(gamma_deg if pitch_deg is None
                                                        else pitch_deg))

    assert w(0.0) == w(59.9) == w(-59.9) == 1.0
    assert w(85.1) == w(-89.0) == w(90.0) == w(10.0, 86.0) == 0.0
    inside = [w(g) for g in np.linspace(60.5, 84.5, 25)]
    assert all(1.0 > a > b > 0.0 for a, b in itertools.pairwise(inside))
    assert w(70.0, 80.0) == w(80.0) and w(-70.0, -80.0) == w(80.0)


def test_a_tilted_axis_is_one_well_away_from_a_steady_turns_noise() -> None:
    """A steady turn's axis, vertical but for its noise, is not tilted at all (so steady
    turns never pay for the helix); a loop's, horizontal, fully."""
    t, b = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)  # level flight, turning right: axis down
    for tilt, want in ((0.0, 0.0), (0.19, 0.0), (0.5, 1.0), (math.pi / 2, 1.0)):
        k1, k2 = 2e-3 * math.cos(tilt), 2e-3 * math.sin(tilt)
        assert helix_axis_tilt_rad(t, b, k1, k2) == pytest.approx(tilt, abs=1e-12)
        assert tilted_axis_weight(helix_axis_tilt_rad(t, b, k1, k2)) == want
    between = [tilted_axis_weight(x) for x in np.linspace(0.21, 0.49, 15)]
    assert all(0.0 < a < b < 1.0 for a, b in itertools.pairwise(between))
    assert helix_axis_tilt_rad(t, b, 0.0, 0.0) == 0.0


def test_far_turns_are_the_same_for_either_euler_triple_of_the_attitude() -> None:
    """Just past the vertical the body's Euler triple flips to (roll + pi, pi - pitch,
    yaw + pi) while the path's heading has not yet (the nose leads the path by the angle
    of attack): the same attitude and the same body rates, so the same far path. The
    nose's pitch rate theta' changes sign with the triple, and read as it was it put a
    pull-up through the vertical 90 % of its distance off at 5 s."""
    g = GyroIntrinsics(H, 0.027, 5e-4, 0.0166, 3.0)
    gamma, alpha, q = math.radians(88.5), math.radians(3.0), 0.3  # path 88.5, nose 91.5 deg
    vel = (120.0 * math.cos(gamma), 0.0, -120.0 * math.sin(gamma))
    acc = (-120.0 * q * math.sin(gamma), 0.0, -120.0 * q * math.cos(gamma))
    omega = (0.0, q, 0.0)
    nose = gamma + alpha
    triples = [(0.0, nose, 0.0), (math.pi, math.pi - nose, math.pi)]  # the same attitude
    assert np.allclose(R_ned_from_body(np.array(triples[0])),
                       R_ned_from_body(np.array(triples[1])), atol=1e-12)
    omega_ned = tuple(R_ned_from_body(np.array(triples[0])) @ np.array(omega))
    turns = [g.far_turns(vel, 120.0, *e, acc, omega_ned, acc, omega, (0.0, 0.0, 0.0),
                         0.0, 0.0) for e in triples]
    assert turns[0] == turns[1]
    (_, gp, _, _, _, gb), = turns[1][0]
    assert gp == pytest.approx(q) and gb == pytest.approx(q)


def test_constructors_name_the_bad_argument() -> None:
    with pytest.raises(ValueError, match="horizons_s"):
        HorizonGrid(np.array([1.0, np.nan]))
    with pytest.raises(ValueError, match="path_lag_s"):
        HorizonGrid(H, path_lag_s=-1.0)
    with pytest.raises(ValueError, match="panel_s"):
        HorizonGrid(H, panel_s=0.0)
    with pytest.raises(ValueError, match="jump_gyro_radps"):
        SteadyAverage(0.5, 0.0)
    with pytest.raises(ValueError, match="sigma_gyro_rate_radps2"):
        GyroIntrinsics(H, 0.03, 5e-4, math.inf)
    with pytest.raises(ValueError, match="lever_m"):
        GyroIntrinsics(H, 0.03, 5e-4, 0.02, -1.0)
