"""Frenet frame and intrinsic variables (Eqs. 1, 2, 4) on exact helices, degenerate
cases and arbitrary inputs (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.geometry.frenet import (
    FrenetStatus,
    frenet_frames,
    frenet_state,
    straight_normal,
    torsion_from_rotation,
)


def helix_state(radius_m: float, turn_rate_radps: float, climb_mps: float, theta: float = 0.4
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V, a, A of a helix about a vertical (NED down) axis: right turn for turn_rate > 0."""
    r, w = radius_m, turn_rate_radps
    s, c = math.sin(theta), math.cos(theta)
    V = np.array([-r * w * s, r * w * c, -climb_mps])
    a = np.array([-r * w * w * c, -r * w * w * s, 0.0])
    A = np.array([r * w ** 3 * s, -r * w ** 3 * c, 0.0])
    return V, a, A


# radius, turn rate (signed), climb rate: climbing, level, descending, both directions
HELICES = [(r, w, hd) for r, w in ((480.0, 0.25), (480.0, -0.25), (2000.0, 0.06), (60.0, -1.0))
           for hd in (20.0, 0.0, -15.0)]


@pytest.mark.parametrize(("radius", "rate", "climb"), HELICES)
def test_k1_k2_match_eq4_and_the_helix_formula(radius: float, rate: float, climb: float) -> None:
    V, a, A = helix_state(radius, rate, climb)
    fs = frenet_state(tuple(V), tuple(a), tuple(A), 1.0, 1e-6)
    assert fs.status is FrenetStatus.OK
    speed = float(np.linalg.norm(V))
    # Eq. 4 (paper), signed for the turn direction
    k1_eq4 = (1.0 - (climb / speed) ** 2) / radius
    k2_eq4 = -math.copysign(1.0, rate) * climb * math.sqrt(speed ** 2 - climb ** 2) / (
        radius * speed ** 2)
    # STYLE: helix of radius r and pitch 2 pi c, c = dz/dtheta (z down, right-handed NED)
    c = -climb / rate
    assert fs.k1_per_m == pytest.approx(radius / (radius ** 2 + c ** 2), rel=1e-12)
    assert fs.k2_per_m == pytest.approx(c / (radius ** 2 + c ** 2), rel=1e-12, abs=1e-18)
    assert fs.k1_per_m == pytest.approx(k1_eq4, rel=1e-12)
    assert fs.k2_per_m == pytest.approx(k2_eq4, rel=1e-12, abs=1e-18)
    assert abs(fs.dk1_ds_per_m2) < 1e-15
    # sign: a climbing right turn is a left-handed helix in NED (k2 < 0)
    if climb != 0.0:
        assert math.copysign(1.0, fs.k2_per_m) == -math.copysign(1.0, climb * rate)
    # the gyro torsion: the body turning with the path at (0, 0, psi')
    assert torsion_from_rotation(tuple(V), (0.0, 0.0, rate)) == pytest.approx(
        fs.k2_per_m, rel=1e-12, abs=1e-18)


def test_frame_of_a_right_turn_points_to_the_centre_and_binormal_down() -> None:
    V, a, A = helix_state(500.0, 0.2, 0.0, theta=0.0)  # flying east, centre to the south
    fs = frenet_state(tuple(V), tuple(a), tuple(A), 1.0, 1e-3)
    assert np.allclose(fs.t, (0.0, 1.0, 0.0), atol=1e-15)
    assert np.allclose(fs.n, (-1.0, 0.0, 0.0), atol=1e-15)
    assert np.allclose(fs.b, (0.0, 0.0, 1.0), atol=1e-15)  # t x n = down: rotation about +D


def test_dk1_ds_matches_a_finite_difference_along_a_varying_curve() -> None:
    """k1 along R(t) = (100 t, 3 t^2 + 0.1 t^3, 2 t^2) at non-constant speed."""
    def vaA(t: float):
        return ((100.0, 6 * t + 0.3 * t * t, 4 * t), (0.0, 6 + 0.6 * t, 4.0), (0.0, 0.6, 0.0))

    t0, h = 1.3, 1e-5
    fs = frenet_state(*vaA(t0), 1.0, 1e-6)
    k_plus = frenet_state(*vaA(t0 + h), 1.0, 1e-6).k1_per_m
    k_minus = frenet_state(*vaA(t0 - h), 1.0, 1e-6).k1_per_m
    dk1_dt = (k_plus - k_minus) / (2 * h)
    assert fs.dk1_ds_per_m2 == pytest.approx(dk1_dt / fs.speed_mps, rel=1e-6)
    assert abs(fs.dk1_ds_per_m2 - dk1_dt * fs.speed_mps) > 1e-3 * abs(fs.dk1_ds_per_m2)


@pytest.mark.parametrize("vel", [(100.0, 0.0, -10.0), (0.0, -80.0, 30.0), (60.0, 60.0, 0.0)])
def test_straight_flight_uses_the_vertical_plane_frame(vel: tuple[float, ...]) -> None:
    fs = frenet_state(vel, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 5.0, 0.05)
    assert fs.status is FrenetStatus.STRAIGHT
    assert fs.k2_per_m == 0.0 and fs.dk1_ds_per_m2 == 0.0 and fs.k1_per_m == 0.0
    t, n, b = (np.array(x) for x in (fs.t, fs.n, fs.b))
    v = np.array(vel)
    assert np.allclose(t, v / np.linalg.norm(v), atol=1e-15)
    assert n[2] > 0  # points down
    assert abs(np.dot(np.cross(t, [0.0, 0.0, 1.0]), n)) < 1e-15  # in the vertical plane
    assert abs(b[2]) < 1e-15  # b̃ horizontal
    assert np.allclose(np.cross(t, n), b, atol=1e-15)


def test_vertical_flight_still_gives_an_orthonormal_straight_frame() -> None:
    n, b = straight_normal((0.0, 0.0, -1.0))
    t = np.array([0.0, 0.0, -1.0])
    M = np.column_stack([t, n, b])
    assert np.max(np.abs(M.T @ M - np.eye(3))) < 1e-15
    assert np.linalg.det(M) == pytest.approx(1.0)


def test_low_speed_is_a_status_with_finite_values() -> None:
    fs = frenet_state((1.0, 0.5, 0.0), (3.0, 0.0, 0.0), (1.0, 1.0, 1.0), 5.0, 0.05)
    assert fs.status is FrenetStatus.LOW_SPEED
    assert all(math.isfinite(x) for x in (fs.k1_per_m, fs.k2_per_m, fs.dk1_ds_per_m2))
    fs0 = frenet_state((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    assert fs0.status is FrenetStatus.LOW_SPEED


finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)
vec = st.tuples(finite, finite, finite)


@settings(max_examples=300, deadline=None)
@given(vel=vec, acc=vec, agil=vec, min_speed=st.sampled_from([0.0, 5.0]),
       straight=st.sampled_from([0.0, 0.05, 1.0]))
def test_frames_are_orthonormal_right_handed_and_finite_for_any_input(vel, acc, agil, min_speed,
                                                                      straight) -> None:
    fs = frenet_state(vel, acc, agil, min_speed, straight)
    M = np.column_stack([fs.t, fs.n, fs.b])
    assert np.all(np.isfinite(M))
    assert np.max(np.abs(M.T @ M - np.eye(3))) < 1e-9
    assert np.linalg.det(M) == pytest.approx(1.0, abs=1e-9)
    for x in (fs.speed_mps, fs.k1_per_m, fs.k2_per_m, fs.dk1_ds_per_m2, fs.a_n_mps2):
        assert math.isfinite(x)
    if fs.status is not FrenetStatus.LOW_SPEED:
        v = np.array(vel)
        assert np.dot(fs.t, v) == pytest.approx(np.linalg.norm(v), rel=1e-9)
    if fs.status is FrenetStatus.OK:
        assert np.dot(fs.n, acc) >= -1e-9 * (1.0 + np.linalg.norm(acc))
        assert fs.k1_per_m >= 0.0
    ff = frenet_frames(np.array([vel]), np.array([acc]), np.array([agil]), min_speed, straight)
    assert int(ff.status[0]) == int(fs.status)
    assert np.max(np.abs(ff.t[0] - fs.t)) < 1e-12 and np.max(np.abs(ff.b[0] - fs.b)) < 1e-12
    c = np.linalg.norm(np.cross(vel, acc))
    tol = 1e-12 * np.linalg.norm(agil) / c if c > 0 else 0.0
    assert ff.k2_per_m[0] == pytest.approx(fs.k2_per_m, rel=1e-9, abs=tol + 1e-300)


def test_vectorised_frames_equal_per_sample_frames() -> None:
    rng = np.random.default_rng(7)
    V = rng.normal(0, 80, (200, 3))
    a = rng.normal(0, 5, (200, 3))
    A = rng.normal(0, 2, (200, 3))
    a[:20] = 1e-4 * V[:20]  # parallel: straight
    V[20:30] *= 1e-3  # slow
    ff = frenet_frames(V, a, A, 5.0, 0.05)
    assert set(ff.status[:20].tolist()) == {int(FrenetStatus.STRAIGHT)}
    for i in range(200):
        fs = frenet_state(tuple(V[i]), tuple(a[i]), tuple(A[i]), 5.0, 0.05)
        assert int(ff.status[i]) == int(fs.status)
        for got, want in ((ff.t[i], fs.t), (ff.n[i], fs.n), (ff.b[i], fs.b)):
            assert np.max(np.abs(got - np.array(want))) < 1e-12
        assert ff.k1_per_m[i] == pytest.approx(fs.k1_per_m, rel=1e-12, abs=1e-300)
        assert ff.k2_per_m[i] == pytest.approx(fs.k2_per_m, rel=1e-10, abs=1e-14)
        assert ff.dk1_ds_per_m2[i] == pytest.approx(fs.dk1_ds_per_m2, rel=1e-10, abs=1e-14)
