"""Helix (Eq. 5), series (Eq. 6), straight line and projection (Eq. 7) against exact paths."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from companion.geometry.frenet import FrenetStatus, frenet_state
from companion.prediction.blend import blend_weight, blend_weights
from companion.prediction.helix import helix_frenet, helix_frenet_tangent, helix_functions
from companion.prediction.projection import frame_matrix, frenet_to_body, frenet_to_ned
from companion.prediction.series import (
    arc_length_coefficients,
    second_order_frenet,
    series_frenet,
    series_frenet_tangent,
    straight_frenet,
)


def _tilt(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _helix(radius: float, rate: float, climb: float, Q: np.ndarray, p0: np.ndarray):
    """Position at times t of a helix about the axis Q e_z (vertical when Q = I), and V, a, A
    at t = 0. Right-handed about +z (NED down) for rate > 0."""
    th0 = 0.7

    def pos(t):
        th = th0 + rate * t
        local = np.stack([radius * np.cos(th), radius * np.sin(th), -climb * t], axis=-1)
        return p0 + local @ Q.T

    s, c = math.sin(th0), math.cos(th0)
    V = Q @ np.array([-radius * rate * s, radius * rate * c, -climb])
    a = Q @ np.array([-radius * rate ** 2 * c, -radius * rate ** 2 * s, 0.0])
    A = Q @ np.array([radius * rate ** 3 * s, -radius * rate ** 3 * c, 0.0])
    return pos, V, a, A


CASES = [(r, w, hd, tilt) for r, w in ((480.0, 0.25), (480.0, -0.25), (3000.0, 0.04),
                                       (50.0, -1.3))
         for hd in (25.0, 0.0, -12.0) for tilt in (0.0, 0.8)]


@pytest.mark.parametrize(("radius", "rate", "climb", "tilt"), CASES)
def test_helix_reproduces_the_true_helix_up_to_a_full_turn(radius, rate, climb, tilt) -> None:
    Q = _tilt(np.array([1.0, 2.0, 0.5]), tilt)
    p0 = np.array([1200.0, -300.0, -2500.0])
    pos, V, a, A = _helix(radius, rate, climb, Q, p0)
    fs = frenet_state(tuple(V), tuple(a), tuple(A), 1.0, 1e-6)
    assert fs.status is FrenetStatus.OK
    period = 2 * math.pi / abs(rate)
    h = np.linspace(0.01, 1.0, 25) * period
    s = fs.speed_mps * h
    F = frame_matrix(fs.t, fs.n, fs.b)
    pred = frenet_to_ned(pos(0.0), F, helix_frenet(fs.k1_per_m, fs.k2_per_m, s))
    err = np.linalg.norm(pred - pos(h), axis=1)
    assert np.max(err / s) < 1e-9
    # velocity along the helix
    dpos = (pos(h + 1e-6) - pos(h - 1e-6)) / 2e-6
    vel = fs.speed_mps * helix_frenet_tangent(fs.k1_per_m, fs.k2_per_m, s) @ F.T
    assert np.max(np.abs(vel - dpos)) < 1e-5 * fs.speed_mps


def _exact_helix_functions(u: float) -> tuple[float, float, float]:
    """(1 - cos u)/u^2, (u - sin u)/u^3, sin(u)/u by their Taylor series in exact rationals."""
    x = Fraction(u)
    x2 = x * x
    f2, f3, sinc = Fraction(0), Fraction(0), Fraction(0)
    term = Fraction(1)  # (-1)^k x^(2k)
    for k in range(60):
        f2 += term / math.factorial(2 * k + 2)
        f3 += term / math.factorial(2 * k + 3)
        sinc += term / math.factorial(2 * k + 1)
        term = -term * x2
    return float(f2), float(f3), float(sinc)


def test_helix_functions_are_exact_across_the_series_switch() -> None:
    u = np.concatenate([np.geomspace(1e-8, 0.2499, 50), np.linspace(0.2501, 7.0, 50)])
    f2, f3, sinc = helix_functions(u)
    for ui, a, b, c in zip(u, f2, f3, sinc, strict=True):
        want = _exact_helix_functions(float(ui))
        assert a == pytest.approx(want[0], rel=1e-13)
        assert b == pytest.approx(want[1], rel=1e-12)
        assert c == pytest.approx(want[2], rel=1e-14)
    f2, f3, sinc = helix_functions(np.array([0.0, -0.1, -3.0]))
    assert f2[0] == 0.5 and f3[0] == pytest.approx(1 / 6) and sinc[0] == 1.0
    assert f2[2] == pytest.approx((1 - math.cos(3.0)) / 9.0, rel=1e-14)


def test_helix_with_zero_curvature_is_a_straight_line() -> None:
    s = np.array([0.0, 10.0, 1000.0, 1e5])
    assert np.array_equal(helix_frenet(0.0, 0.0, s), straight_frenet(s))
    assert np.array_equal(helix_frenet(0.0, 0.003, s), straight_frenet(s))


def test_nearly_straight_flight_gives_a_finite_exact_prediction() -> None:
    """a_n = 1e-9 m/s^2 at 120 m/s: a circle of radius 1.4e13 m, predicted to 1e-9 of s."""
    V = np.array([120.0, 0.0, 0.0])
    a = np.array([0.0, 1e-9, 0.0])
    A = np.array([-120.0 * 1e-9 ** 2 / 120.0 ** 2 * 120.0, 0.0, 0.0])
    fs = frenet_state(tuple(V), tuple(a), tuple(A), 5.0, 0.0)
    assert fs.status is FrenetStatus.OK
    radius = 120.0 ** 2 / 1e-9
    h = np.array([1.0, 10.0, 100.0])
    s = 120.0 * h
    d = helix_frenet(fs.k1_per_m, fs.k2_per_m, s) @ frame_matrix(fs.t, fs.n, fs.b).T
    truth = np.stack([radius * np.sin(s / radius), 2 * radius * np.sin(s / (2 * radius)) ** 2,
                      np.zeros(3)], axis=-1)
    assert np.all(np.isfinite(d))
    assert np.max(np.linalg.norm(d - truth, axis=1) / s) < 1e-12
    # and the same state flagged straight at the default threshold: along t exactly
    fs2 = frenet_state(tuple(V), tuple(a), tuple(A), 5.0, 0.05)
    assert fs2.status is FrenetStatus.STRAIGHT
    d2 = straight_frenet(s) @ frame_matrix(fs2.t, fs2.n, fs2.b).T
    assert np.max(np.abs(d2 - np.outer(h, V))) < 1e-12


def _frenet_serret(k1, dk1, k2, s_max: float, s_eval: np.ndarray) -> np.ndarray:
    """Unit-speed curve with k1(s) = k1 + dk1 s + 1e-7 s^2 (non-helical) and constant k2."""
    def rhs(s, y):
        t, n, b = y[3:6], y[6:9], y[9:12]
        kap = k1 + dk1 * s + 1e-7 * s * s
        return np.concatenate([t, kap * n, -kap * t + k2 * b, -k2 * n])

    y0 = np.concatenate([np.zeros(3), [1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    sol = solve_ivp(rhs, (0.0, s_max), y0, method="DOP853", rtol=1e-13, atol=1e-14,
                    t_eval=s_eval)
    return sol.y[:3].T


def test_series_error_shrinks_as_s_to_the_fourth_on_a_non_helical_curve() -> None:
    k1, dk1, k2 = 4e-3, 2e-5, 1.5e-3
    speed = 120.0
    # V, a, A at s = 0 of the unit-speed curve flown at constant speed
    V = (speed, 0.0, 0.0)
    a = (0.0, speed ** 2 * k1, 0.0)
    A = (-speed ** 3 * k1 * k1, speed ** 3 * dk1, speed ** 3 * k1 * k2)
    fs = frenet_state(V, a, A, 1.0, 1e-6)
    assert fs.k1_per_m == pytest.approx(k1, rel=1e-12)
    assert fs.k2_per_m == pytest.approx(k2, rel=1e-12)
    assert fs.dk1_ds_per_m2 == pytest.approx(dk1, rel=1e-12)
    s = np.geomspace(5.0, 80.0, 9)
    truth = _frenet_serret(k1, dk1, k2, 80.0, s)
    err_series = np.linalg.norm(series_frenet(fs.k1_per_m, fs.k2_per_m, fs.dk1_ds_per_m2, s)
                                - truth, axis=1)
    slope = np.polyfit(np.log(s), np.log(err_series), 1)[0]
    assert 3.8 < slope < 4.2
    # the helix ignores dk1/ds: its error grows as s^3 and is larger
    err_helix = np.linalg.norm(helix_frenet(k1, k2, s) - truth, axis=1)
    assert 2.8 < np.polyfit(np.log(s), np.log(err_helix), 1)[0] < 3.2
    assert np.all(err_series < err_helix)


def test_series_is_exact_to_third_order_terms_and_its_tangent_is_its_derivative() -> None:
    s = np.linspace(0.0, 300.0, 7)
    d = series_frenet(3e-3, -1e-3, 2e-6, s)
    assert np.allclose(d[:, 0], s - 9e-6 * s ** 3 / 6, rtol=0, atol=1e-12)
    assert np.allclose(d[:, 1], 1.5e-3 * s ** 2 + 2e-6 * s ** 3 / 6, rtol=0, atol=1e-12)
    assert np.allclose(d[:, 2], -3e-6 * s ** 3 / 6, rtol=0, atol=1e-12)
    assert np.array_equal(second_order_frenet(3e-3, s)[:, 1], 1.5e-3 * s ** 2)
    num = (series_frenet(3e-3, -1e-3, 2e-6, s + 1e-4)
           - series_frenet(3e-3, -1e-3, 2e-6, s - 1e-4)) / 2e-4
    assert np.max(np.abs(series_frenet_tangent(3e-3, -1e-3, 2e-6, s) - num)) < 1e-8


def test_body_view_is_the_frenet_increment_in_body_axes() -> None:
    rng = np.random.default_rng(11)
    Q = _tilt(rng.normal(size=3), 1.1)  # some L_IB
    F_ned = _tilt(rng.normal(size=3), 0.6)  # [t n b] in NED
    dR_F = rng.normal(0, 100, (5, 3))
    body = frenet_to_body(Q.T @ F_ned, dR_F)  # L_BF = L_BI [t n b]_ned
    ned = frenet_to_ned(np.zeros(3), F_ned, dR_F)
    assert np.max(np.abs(body @ Q.T - ned)) < 1e-11


@pytest.mark.parametrize(("jerk", "kw"), [(0.0, 1.0), (0.9, 1.0), (0.9144, 1.0), (6.096, 0.0),
                                          (100.0, 0.0), (3.5052, 0.5), (math.nan, 0.0)])
def test_blend_weight_follows_the_paper_thresholds(jerk: float, kw: float) -> None:
    # the paper: K_W = (20 - j)/17 for j in ft/s^3 between 3 and 20
    assert blend_weight(jerk, 0.9144, 6.096) == pytest.approx(kw, abs=1e-12)
    j_ft = 10.0
    assert blend_weight(j_ft * 0.3048, 3 * 0.3048, 20 * 0.3048) == pytest.approx(10 / 17)
    assert blend_weights(np.array([jerk]), 0.9144, 6.096)[0] == pytest.approx(kw, abs=1e-12)


def test_series_in_floats_is_both_series_functions_rotated_into_the_frame() -> None:
    from companion.prediction.series import series_ned_floats

    s = [120.0, 240.0, 360.5, 480.0, 600.25]
    c, d = math.cos(0.7), math.sin(0.7)
    t, n, b = (c, d, 0.0), (-d * 0.8, c * 0.8, 0.6), (d * 0.6, -c * 0.6, 0.8)
    F = np.array((t, n, b))
    pos, tan = series_ned_floats(2e-3, -4e-4, 1.5e-6, s, t, n, b)
    ref_pos = series_frenet(2e-3, -4e-4, 1.5e-6, np.array(s)) @ F
    ref_tan = series_frenet_tangent(2e-3, -4e-4, 1.5e-6, np.array(s)) @ F
    np.testing.assert_allclose(np.reshape(pos, (5, 3)), ref_pos, rtol=0, atol=1e-12 * 600)
    np.testing.assert_allclose(np.reshape(tan, (5, 3)), ref_tan, rtol=0, atol=1e-15)


def test_series_on_a_long_grid_is_the_series_along_the_arc_length_rotated_and_weighted() -> None:
    from companion.prediction.series import arc_length_m, series_ned_on_grid

    h = 0.25 * np.arange(89)  # the ground-proximity grid: 0 to 22 s
    arc = (240.0, 2.5, -0.4)
    c, d = math.cos(0.7), math.sin(0.7)
    t, n, b = (c, d, 0.0), (-d * 0.8, c * 0.8, 0.6), (d * 0.6, -c * 0.6, 0.8)
    F = np.array((t, n, b))
    weight = 1.0 / (1.0 + (h / 3.0) ** 4)
    ref = series_frenet(2e-3, -4e-4, 1.5e-6, arc_length_m(arc, h)) @ F
    powers = h ** np.arange(1, 4)[:, None]
    scale = np.abs(ref).max()
    got = series_ned_on_grid(2e-3, -4e-4, 1.5e-6, arc, (t, n, b), powers)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14 * scale)
    got = series_ned_on_grid(2e-3, -4e-4, 1.5e-6, arc, (t, n, b), powers, weight)
    np.testing.assert_allclose(got, ref * weight[:, None], rtol=0, atol=1e-14 * scale)


def test_the_arc_length_is_v_h_at_constant_speed() -> None:
    """No tangential acceleration, and the agility of a constant speed (A . t =
    -k1^2 V^3): s(h) = V h, Eq. 6 at s = V h as before."""
    V, k1 = 180.0, 4e-3
    c1, c2, c3 = arc_length_coefficients(V, 0.0, -k1 * k1 * V ** 3, k1)
    assert c1 == V and c2 == 0.0 and abs(c3) < 1e-12 * V


def test_the_arc_length_follows_a_changing_speed_to_third_order() -> None:
    """On a path speeding up and turning, s(h) from V, a . t and A . t at t0 is the arc
    length flown (the integral of |v|) to O(h^4), and Eq. 6 along it with the intrinsics
    of V, a, A (Eq. 2) is the kinematic expansion V h + a h^2/2 + A h^3/6 to O(h^4): with
    s = V h, both were O(h^2) off (a_t h^2 / 2)."""
    def v(t):
        return np.stack([150.0 + 3.0 * t + 0.4 * t * t, 120.0 * np.sin(0.2 * t),
                         -(5.0 + 12.0 * np.cos(0.3 * t))], axis=-1)

    def r(t):
        return np.stack([150.0 * t + 1.5 * t * t + 0.4 * t ** 3 / 3.0,
                         600.0 * (1.0 - np.cos(0.2 * t)), -(5.0 * t + 40.0 * np.sin(0.3 * t))],
                        axis=-1)

    vel, acc, agi = v(0.0), np.array([3.0, 24.0, 0.0]), np.array([0.8, 0.0, 1.08])
    fs = frenet_state(tuple(vel), tuple(acc), tuple(agi), 1.0, 1e-6)
    t = np.array(fs.t)
    c1, c2, c3 = arc_length_coefficients(fs.speed_mps, acc @ t, agi @ t, fs.k1_per_m)
    h = np.geomspace(0.05, 0.8, 7)
    s = h * (c1 + h * (c2 + h * c3))
    flown = np.array([solve_ivp(lambda tau, _: [np.linalg.norm(v(tau))], (0.0, x), [0.0],
                                rtol=1e-12, atol=1e-12).y[0, -1] for x in h])
    F = np.array((fs.t, fs.n, fs.b))
    pos = series_frenet(fs.k1_per_m, fs.k2_per_m, fs.dk1_ds_per_m2, s) @ F
    kinematic = np.outer(h, vel) + np.outer(h * h / 2, acc) + np.outer(h ** 3 / 6, agi)
    for err in (np.abs(s - flown), np.linalg.norm(pos - kinematic, axis=1),
                np.linalg.norm(pos - r(h), axis=1)):
        assert 3.7 < np.polyfit(np.log(h), np.log(err), 1)[0] < 4.3
    old = np.linalg.norm(series_frenet(fs.k1_per_m, fs.k2_per_m, fs.dk1_ds_per_m2,
                                       fs.speed_mps * h) @ F - r(h), axis=1)
    assert 1.8 < np.polyfit(np.log(h), np.log(old), 1)[0] < 2.2
