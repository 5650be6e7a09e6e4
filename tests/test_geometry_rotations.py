"""Rotations NED <-> body: 3-2-1 Euler, quaternion (w, x, y, z), Euler rates, wrap."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from companion.geometry.rotations import (
    R_ned_from_body,
    R_ned_from_body_floats,
    R_ned_from_body_quat,
    R_ned_from_body_quat_floats,
    euler_from_quat_floats,
    euler_from_R_ned_from_body,
    euler_rates_from_body_rates,
    interpolate_euler,
    quat_from_euler,
    quat_from_euler_floats,
    turn_rate_radps,
    wrap_pi,
)


def _random_euler(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-math.pi, math.pi, n), rng.uniform(-1.5, 1.5, n),
                            rng.uniform(-math.pi, math.pi, n)])


@pytest.mark.parametrize(("euler", "body", "ned"), [
    ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    ((0.0, 0.0, math.pi / 2), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),  # nose east
    ((0.0, math.pi / 2, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0)),  # nose up
    ((math.pi / 2, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),  # right wing down
    ((0.0, 0.0, math.pi / 2), (0.0, 0.0, 1.0), (0.0, 0.0, 1.0)),
])
def test_R_ned_from_body_maps_known_pairs(euler, body, ned) -> None:
    R = R_ned_from_body(np.array(euler))
    assert np.max(np.abs(R @ np.array(body) - np.array(ned))) < 1e-15


def test_rotations_are_orthonormal_and_proper_over_many_samples() -> None:
    rng = np.random.default_rng(1)
    R = R_ned_from_body(_random_euler(rng, 200))
    eye = np.einsum("nji,njk->nik", R, R)
    assert np.max(np.abs(eye - np.eye(3))) < 1e-14
    assert np.max(np.abs(np.linalg.det(R) - 1.0)) < 1e-14


def test_float_form_equals_array_form() -> None:
    rng = np.random.default_rng(2)
    for e in _random_euler(rng, 20):
        R = np.array(R_ned_from_body_floats(*e)).reshape(3, 3)
        assert np.max(np.abs(R - R_ned_from_body(e))) < 1e-15


def test_quaternion_and_euler_give_the_same_rotation() -> None:
    rng = np.random.default_rng(3)
    e = _random_euler(rng, 100)
    q = quat_from_euler(e)
    assert np.max(np.abs(R_ned_from_body_quat(q) - R_ned_from_body(e))) < 1e-14
    assert np.max(np.abs(R_ned_from_body_quat(-q) - R_ned_from_body(e))) < 1e-14
    assert np.max(np.abs(R_ned_from_body_quat(2.0 * q) - R_ned_from_body(e))) < 1e-14


def test_euler_round_trip() -> None:
    rng = np.random.default_rng(4)
    e = _random_euler(rng, 100)
    back = euler_from_R_ned_from_body(R_ned_from_body(e))
    assert np.max(np.abs(wrap_pi(back - e))) < 1e-12


def test_euler_rates_match_finite_differences_of_the_rotation() -> None:
    rng = np.random.default_rng(5)
    e = _random_euler(rng, 30)
    rates = rng.normal(0.0, 0.5, (30, 3))
    h = 1e-6
    R0 = R_ned_from_body(e)
    dR = (R_ned_from_body(e + h * rates) - R_ned_from_body(e - h * rates)) / (2 * h)
    W = np.einsum("nji,njk->nik", R0, dR)  # R^T dR/dt = [w]x, body rates
    omega = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=-1)
    assert np.max(np.abs(euler_rates_from_body_rates(e, omega) - rates)) < 1e-8
    for i in range(30):
        assert turn_rate_radps(e[i, 0], e[i, 1], omega[i, 1], omega[i, 2]) == pytest.approx(
            rates[i, 2], abs=1e-8)


def test_interpolation_crosses_the_yaw_wrap_the_short_way() -> None:
    e0 = np.array([0.1, 0.05, math.pi - 0.02])
    e1 = np.array([0.1, 0.05, -math.pi + 0.02])
    mid = interpolate_euler(e0, e1, 0.5)
    assert abs(abs(mid[2]) - math.pi) < 1e-12
    quarter = interpolate_euler(e0, e1, 0.25)
    assert quarter[2] == pytest.approx(math.pi - 0.01, abs=1e-12)
    three_q = interpolate_euler(e0, e1, 0.75)
    assert three_q[2] == pytest.approx(-math.pi + 0.01, abs=1e-12)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the rotation between two rotation matrices, from |a - b| = 2 sqrt(2)
    sin(angle / 2) (the trace's acos is 1e-6 degree off for small angles)."""
    return math.degrees(2.0 * math.asin(min(1.0, np.linalg.norm(a - b) / (2.0 * math.sqrt(2.0)))))


def _about_body_y(R: np.ndarray, angle_rad: float) -> np.ndarray:
    return R @ R_ned_from_body(np.array([0.0, angle_rad, 0.0]))


@pytest.mark.parametrize("zenith", [True, False])
def test_interpolation_through_the_vertical_stays_on_the_attitude_path(zenith: bool) -> None:
    """A pull-up (or push-over) through the vertical between two samples, the nose passing
    the zenith (nadir) or within 0.06 degree of it: the Euler triple jumps, roll and yaw by
    about pi, not always the same way round. Every interpolated attitude stays on the
    true path, a pitch rotation at a constant rate, within 0.1 degree (interpolating the
    numbers: up to 180 degrees off)."""
    rng = np.random.default_rng(5)
    for k in range(200):
        step = math.radians(rng.uniform(1.0, 8.0)) * (1.0 if zenith else -1.0)
        roll = 0.0 if k % 2 else rng.uniform(-1e-3, 1e-3)
        start = (roll, math.copysign(math.pi / 2, step) - step / 2,
                 rng.uniform(-math.pi, math.pi))
        Ra = R_ned_from_body(np.array(start))
        e0 = euler_from_R_ned_from_body(Ra)
        e1 = euler_from_R_ned_from_body(_about_body_y(Ra, step))
        assert abs(abs(wrap_pi(e1[0] - e0[0])) - math.pi) < 0.6  # the triple jumped
        for f in np.linspace(0.0, 1.0, 9):
            got = R_ned_from_body(interpolate_euler(e0, e1, f))
            assert _angle_deg(got, _about_body_y(Ra, f * step)) < 0.1
            e = interpolate_euler(e0, e1, f)
            assert abs(e[1]) <= math.pi / 2 and abs(e[0]) <= math.pi and abs(e[2]) <= math.pi


def _expm_body(omega_dt: np.ndarray) -> np.ndarray:
    """The rotation of a body turning by the rotation vector ``omega_dt`` (body axes)."""
    return Rotation.from_rotvec(omega_dt).as_matrix()


@pytest.mark.parametrize("near_vertical", [False, True])
def test_interpolation_follows_a_constant_body_rate_from_any_attitude(
        near_vertical: bool) -> None:
    """Between two samples 20 ms apart a body turning at a constant body rate (up to
    1.5 rad/s about each axis) is where the interpolation puts it, and beyond the newer
    sample too (fractions up to 2, the extrapolation past the newest sample), within
    1e-6 degree: the Euler triples' own rounding near the vertical. Interpolating the
    Euler angles put the attitude up to a degree off near the vertical (a third of the
    step), and about a thousandth of a degree elsewhere."""
    rng = np.random.default_rng(7 + near_vertical)
    for _ in range(400):
        e0 = _random_euler(rng, 1)[0]
        if near_vertical:
            e0[1] = math.copysign(math.pi / 2 - abs(rng.normal(0.0, 0.02)), rng.normal())
        R0 = R_ned_from_body(e0)
        omega_dt = rng.uniform(-1.5, 1.5, 3) * 0.02
        e1 = euler_from_R_ned_from_body(R0 @ _expm_body(omega_dt))
        for f in (0.0, 0.3, 0.5, 1.0, 1.7, 2.0):
            got = R_ned_from_body(interpolate_euler(e0, e1, f))
            assert _angle_deg(got, R0 @ _expm_body(f * omega_dt)) < 1e-6


def test_euler_from_quaternion_round_trips_and_keeps_the_vertical_attitude() -> None:
    rng = np.random.default_rng(8)
    for e in _random_euler(rng, 2000):
        q = quat_from_euler_floats(*e)
        assert np.allclose(euler_from_quat_floats(*q), e, rtol=0.0, atol=1e-12)
        assert np.allclose(R_ned_from_body_quat_floats(*q), R_ned_from_body(e).ravel(),
                           rtol=0.0, atol=1e-15)
    # at and next to the vertical: pitch to the last bits (asin(-R20) is 1e-8 off there),
    # and roll and yaw (only their combination defined at it) give the same attitude
    for pitch in (math.pi / 2, math.pi / 2 - 1e-9, -math.pi / 2, -math.pi / 2 + 1e-13):
        e = np.array([0.7, pitch, -2.0])
        got = np.array(euler_from_quat_floats(*quat_from_euler_floats(*e)))
        assert abs(got[1] - pitch) < 1e-15
        assert _angle_deg(R_ned_from_body(got), R_ned_from_body(e)) < 1e-9


def test_bad_shapes_raise_value_errors_naming_the_argument() -> None:
    with pytest.raises(ValueError, match="euler_rad"):
        R_ned_from_body(np.zeros(4))
    with pytest.raises(ValueError, match="q_wxyz"):
        R_ned_from_body_quat(np.zeros(3))
