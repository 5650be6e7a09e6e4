"""The truth CSV: its layout, and that its columns agree with one another (kinematics)."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest
from scipy.integrate import cumulative_trapezoid

from sitl_replay.simulate import SimOptions, simulate
from sitl_replay.truth import COLUMNS, REQUIRED_META, TruthFormatError, read_truth, write_truth

DT = 0.005
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def truth_a(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim_truth")
    res = simulate("A", out, SimOptions(seed=11))
    return read_truth(res.truth_path)


def _steady_mask(t, windows):
    ts = t.time_s - t.time_s[0]
    m = np.zeros(ts.shape, bool)
    for a, b in windows:
        m |= (ts >= a) & (ts <= b)
    return m


def test_write_then_read_gives_back_every_column_and_key(tmp_path) -> None:
    rng = np.random.default_rng(0)
    n = 7
    cols = {c: rng.standard_normal(n) * 1e3 for c in COLUMNS}
    cols["time_us"] = 60_000_000 + 5000 * np.arange(n)
    meta = {"maneuver": "X", "seed": 4, "origin_lat_deg": 36.8, "origin_lon_deg": -121.9,
            "origin_alt_msl_m": 12.5, "imu_offset_body_m": [3.048, 0.0, -0.1], "rate_hz": 200.0,
            "impact_time_us": "none"}
    write_truth(tmp_path / "x.csv", cols, meta)
    t = read_truth(tmp_path / "x.csv")
    for c in COLUMNS:
        np.testing.assert_array_equal(t[c], cols[c])
    assert t.time_us.dtype == np.int64
    assert t.meta["maneuver"] == "X" and t.origin == (36.8, -121.9, 12.5)
    np.testing.assert_array_equal(t.imu_offset_body_m, [3.048, 0.0, -0.1])
    assert t.impact_time_us is None


def test_a_file_with_a_wrong_header_is_a_format_error(tmp_path) -> None:
    p = tmp_path / "bad.csv"
    meta = "".join(f"# {k}: 1\n" for k in REQUIRED_META)
    p.write_text(meta + ",".join(COLUMNS[:-1]) + "\n" + ",".join(["0"] * 29) + "\n")
    with pytest.raises(TruthFormatError, match="missing"):
        read_truth(p)


def test_a_file_without_required_metadata_is_a_format_error(tmp_path) -> None:
    p = tmp_path / "bad.csv"
    p.write_text("# maneuver: A\n" + ",".join(COLUMNS) + "\n" + ",".join(["0"] * 30) + "\n")
    with pytest.raises(TruthFormatError, match="metadata"):
        read_truth(p)


def test_rows_are_on_the_200_hz_imu_time_base_from_boot_60_s(truth_a) -> None:
    assert set(REQUIRED_META) <= set(truth_a.meta)
    assert truth_a.time_us[0] == 60_000_000
    assert np.all(np.diff(truth_a.time_us) == 5000)
    assert len(truth_a) == 6001
    assert truth_a.rate_hz == 200.0


def test_integrated_velocity_matches_position(truth_a) -> None:
    p = truth_a.pos_ned_m
    p_int = p[0] + cumulative_trapezoid(truth_a.vel_ned_mps, truth_a.time_s, axis=0, initial=0)
    assert np.max(np.abs(p_int - p)) < 0.01  # m, over 30 s and 3.6 km


def test_differentiated_velocity_matches_acceleration(truth_a) -> None:
    err = np.abs(np.gradient(truth_a.vel_ned_mps, DT, axis=0) - truth_a.acc_ned_mps2)[1:-1]
    steady = _steady_mask(truth_a, [(0.5, 9.5), (20.0, 29.5)])[1:-1]
    assert np.max(err[steady]) < 2e-3
    assert np.percentile(err, 99) < 0.02
    assert np.max(err) < 0.1


@pytest.mark.parametrize(("signal", "derivative", "steady_tol", "p99_tol"), [
    ("acc_ned_mps2", "jerk_ned_mps3", 0.05, 0.5),
    ("omega_body_radps", "omega_dot_body_radps2", 1e-4, 2e-3),
    ("omega_dot_body_radps2", "omega_ddot_body_radps3", 0.01, 0.5),
])
def test_derivative_columns_match_finite_differences_of_their_signal(
        truth_a, signal, derivative, steady_tol, p99_tol) -> None:
    """Derivatives are taken at the 800 Hz sim rate; the 200 Hz columns must agree with
    centred differences of the 200 Hz columns (except at the few actuator rate-limit
    corners of the reversal, where the higher derivative steps)."""
    x = getattr(truth_a, signal)
    dx = getattr(truth_a, derivative)
    err = np.abs(np.gradient(x, DT, axis=0) - dx)[1:-1]
    steady = _steady_mask(truth_a, [(0.5, 9.5), (20.0, 29.5)])[1:-1]
    assert np.max(err[steady]) < steady_tol
    assert np.percentile(err, 99) < p99_tol


def test_body_rates_match_the_euler_angle_kinematics(truth_a) -> None:
    e = truth_a.euler_rad
    de = np.gradient(np.unwrap(e, axis=0), DT, axis=0)
    phi, th = e[:, 0], e[:, 1]
    p = de[:, 0] - np.sin(th) * de[:, 2]
    q = np.cos(phi) * de[:, 1] + np.sin(phi) * np.cos(th) * de[:, 2]
    r = -np.sin(phi) * de[:, 1] + np.cos(phi) * np.cos(th) * de[:, 2]
    err = np.abs(np.column_stack([p, q, r]) - truth_a.omega_body_radps)[1:-1]
    assert np.max(err) < 5e-3


def test_imu_specific_force_is_the_rigid_body_transfer_of_the_cg_motion(truth_a) -> None:
    """f_A = L_BI (a_G - g) + dw x R_A + w x (w x R_A), written out here independently."""
    r = truth_a.imu_offset_body_m
    np.testing.assert_allclose(r, [3.048, 0.0, 0.0])
    phi, th, psi = truth_a.euler_rad.T
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), \
        np.sin(psi)
    a = truth_a.acc_ned_mps2 - np.array([0.0, 0.0, 9.80665])
    # L_BI rows (body x, y, z axes expressed in NED)
    fx = ct * cp * a[:, 0] + ct * sp * a[:, 1] - st * a[:, 2]
    fy = ((sf * st * cp - cf * sp) * a[:, 0] + (sf * st * sp + cf * cp) * a[:, 1]
          + sf * ct * a[:, 2])
    fz = ((cf * st * cp + sf * sp) * a[:, 0] + (cf * st * sp - sf * cp) * a[:, 1]
          + cf * ct * a[:, 2])
    p, q, rr = truth_a.omega_body_radps.T
    _, qd, rd = truth_a.omega_dot_body_radps2.T
    x = r[0]
    # R_A = (x, 0, 0): dw x R = (0, rd x, -qd x); w x (w x R) = (-(q^2 + r^2) x, p q x, p r x)
    fx = fx - (q * q + rr * rr) * x
    fy = fy + rd * x + p * q * x
    fz = fz - qd * x + p * rr * x
    f = truth_a.f_imu_body_mps2
    assert np.max(np.abs(f - np.column_stack([fx, fy, fz]))) < 1e-9
    # and the magnitudes are the ones of a 3.3 g turn: |f| about 3.3 g in the steady turn
    steady = _steady_mask(truth_a, [(0.5, 9.5)])
    n = np.linalg.norm(f[steady], axis=1) / 9.80665
    assert 3.1 < n.mean() < 3.5


def test_altitude_and_terrain_columns_agree_with_the_geodetic_position(truth_a) -> None:
    lat0, lon0, alt0 = truth_a.origin
    p = truth_a.pos_ned_m[::100]
    _, _, alt = pymap3d.ned2geodetic(p[:, 0], p[:, 1], p[:, 2], lat0, lon0, alt0)
    np.testing.assert_allclose(alt, truth_a.alt_msl_m[::100], atol=1e-3)
    assert np.all(truth_a.terrain_msl_m == 0.0)  # sea below the F-16 maneuvers
