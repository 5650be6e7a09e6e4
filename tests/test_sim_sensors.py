"""IMU model: rigid-body transfer to the sensor, noise statistics, biases, stamp jitter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_replay.sensors import G0, ImuConfig, measure, specific_force_at


def _one(acc_ned, euler, w, wdot, r):
    return specific_force_at(np.array([acc_ned], float), np.array([euler], float),
                             np.array([w], float), np.array([wdot], float),
                             np.array(r, float))[0]


def test_level_unaccelerated_flight_reads_minus_g_on_z() -> None:
    f = _one([0, 0, 0], [0, 0, 0.7], [0, 0, 0], [0, 0, 0], [3.048, 0, 0])
    np.testing.assert_allclose(f, [0.0, 0.0, -G0], atol=1e-12)


def test_inverted_flight_reads_plus_g_on_z() -> None:
    f = _one([0, 0, 0], [math.pi, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0])
    np.testing.assert_allclose(f, [0.0, 0.0, G0], atol=1e-12)


@pytest.mark.parametrize(("w", "wdot", "expected"), [
    # yaw rate r about z: centripetal -r^2 x on the forward sensor
    ([0, 0, 0.5], [0, 0, 0], [-0.25 * 3.048, 0, -G0]),
    # pitch acceleration qdot: dw x R = (0, 0, -qdot x)
    ([0, 0, 0], [0, 2.0, 0], [0, 0, -G0 - 2.0 * 3.048]),
    # yaw acceleration rdot: (0, rdot x, 0)
    ([0, 0, 0], [0, 0, 1.5], [0, 1.5 * 3.048, -G0]),
])
def test_sensor_ahead_of_the_cg_feels_the_rotation(w, wdot, expected) -> None:
    f = _one([0, 0, 0], [0, 0, 0], w, wdot, [3.048, 0, 0])
    np.testing.assert_allclose(f, expected, atol=1e-12)


def test_a_pitched_body_sees_gravity_along_x() -> None:
    th = math.radians(10.0)
    f = _one([0, 0, 0], [0, th, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0])
    np.testing.assert_allclose(f, [G0 * math.sin(th), 0.0, -G0 * math.cos(th)], atol=1e-12)


def test_noise_has_the_configured_sigma_and_biases_add() -> None:
    n = 40_000
    t = 60_000_000 + 5000 * np.arange(n)
    f = np.tile([1.0, -2.0, -9.8], (n, 1))
    w = np.tile([0.1, 0.2, -0.3], (n, 1))
    cfg = ImuConfig(accel_noise_mps2=0.05, gyro_noise_radps=0.002,
                    accel_bias_mps2=(0.1, 0.0, -0.2), gyro_bias_radps=(0.0, 0.01, 0.0))
    s = measure(t, f, w, cfg, np.random.default_rng(9))
    da = s.accel_body_mps2 - f
    dg = s.gyro_body_radps - w
    np.testing.assert_allclose(da.std(axis=0), 0.05, rtol=0.02)
    np.testing.assert_allclose(dg.std(axis=0), 0.002, rtol=0.02)
    np.testing.assert_allclose(da.mean(axis=0), [0.1, 0.0, -0.2], atol=4 * 0.05 / math.sqrt(n))
    np.testing.assert_allclose(dg.mean(axis=0), [0.0, 0.01, 0.0], atol=4 * 0.002 / math.sqrt(n))
    np.testing.assert_array_equal(s.stamp_us, t)


def test_same_seed_same_readings() -> None:
    t = 5000 * np.arange(100)
    f = np.zeros((100, 3))
    a = measure(t, f, f, ImuConfig(stamp_jitter_us=300), np.random.default_rng(1))
    b = measure(t, f, f, ImuConfig(stamp_jitter_us=300), np.random.default_rng(1))
    np.testing.assert_array_equal(a.accel_body_mps2, b.accel_body_mps2)
    np.testing.assert_array_equal(a.stamp_us, b.stamp_us)


@pytest.mark.parametrize("jitter_us", [1000, 12_000])
def test_jittered_stamps_are_late_bounded_and_strictly_increasing(jitter_us) -> None:
    n = 5000
    t = 60_000_000 + 5000 * np.arange(n)
    f = np.zeros((n, 3))
    s = measure(t, f, f, ImuConfig(stamp_jitter_us=jitter_us), np.random.default_rng(2))
    late = s.stamp_us - t
    assert late.min() >= 0
    assert np.all(np.diff(s.stamp_us) > 0)
    if jitter_us < 5000:
        assert late.max() <= jitter_us


def test_negative_noise_is_rejected() -> None:
    with pytest.raises(ValueError, match="noise"):
        ImuConfig(accel_noise_mps2=-1.0)
