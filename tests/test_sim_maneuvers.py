"""The maneuvers are flown as specified: the paper's turn rates, reversals, speed, altitude."""

from __future__ import annotations

import numpy as np
import pytest

from sitl_replay import maneuvers as mv
from sitl_replay.flight import FlightConfig, fly
from sitl_replay.simulate import summarize

FPS = 0.3048
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def flights():
    names = ["A", "B", "C", "climbing_turn", "descending_turn", "straight"]
    out = {}
    for n in names:
        m = mv.get_maneuver(n)
        f = fly(m, FlightConfig())
        out[n] = (m, f, summarize(m, f))
    return out


@pytest.mark.parametrize(("name", "rate_dps"), [("A", 14.5), ("B", 14.5), ("C", 8.0)])
def test_steady_phases_turn_at_the_paper_rate_then_the_opposite_way(flights, name,
                                                                     rate_dps) -> None:
    _, _, s = flights[name]
    first, last = s["steady"]
    assert abs(first["turn_rate_dps"] - rate_dps) < 0.5
    assert abs(last["turn_rate_dps"] + rate_dps) < 0.5
    # truly steady: turn rate constant to a few 0.1 deg/s
    assert first["turn_rate_spread_dps"] < 0.2
    assert last["turn_rate_spread_dps"] < 0.5


@pytest.mark.parametrize(("name", "peak_dps", "tol_dps"), [("A", 83.0, 8.0), ("B", 35.0, 4.0),
                                                           ("C", 30.0, 3.0)])
def test_reversal_roll_rate_peaks_as_in_the_paper(flights, name, peak_dps, tol_dps) -> None:
    _, _, s = flights[name]
    assert abs(s["peak_roll_rate_dps"] - peak_dps) < tol_dps


@pytest.mark.parametrize(("name", "start_s", "done_s"), [("A", 10.0, 14.5), ("B", 10.0, 19.0),
                                                         ("C", 10.0, 20.0)])
def test_bank_reverses_within_the_stated_time(flights, name, start_s, done_s) -> None:
    m, f, _ = flights[name]
    bank = np.degrees(f.euler_rad[:, 0])
    phi0 = np.degrees(m.phi0_rad)
    before = f.t_s < start_s
    assert np.all(np.abs(bank[before] - phi0) < 2.0)
    after = f.t_s >= done_s + 0.5
    assert np.all(np.abs(bank[after] + phi0) < 4.0)


@pytest.mark.parametrize("name", ["A", "B", "C", "climbing_turn", "descending_turn", "straight"])
def test_speed_is_held_near_400_fps(flights, name) -> None:
    _, _, s = flights[name]
    assert s["speed_min_fps"] > 400.0 * 0.97
    assert s["speed_max_fps"] < 400.0 * 1.03


@pytest.mark.parametrize(("name", "max_spread_m"), [("A", 6.0), ("B", 6.0), ("C", 4.0),
                                                    ("straight", 0.5)])
def test_level_maneuvers_hold_altitude(flights, name, max_spread_m) -> None:
    _, _, s = flights[name]
    assert s["alt_spread_m"] < max_spread_m


@pytest.mark.parametrize(("name", "gamma_deg"), [("climbing_turn", 12.0),
                                                 ("descending_turn", -12.0)])
def test_climbing_and_descending_turns_are_helices_with_torsion(flights, name,
                                                                gamma_deg) -> None:
    """A steady climbing turn is a helix: constant k1 and k2, k2 != 0 (Eq. 2)."""
    _, f, s = flights[name]
    assert abs(s["gamma_mean_deg"] - gamma_deg) < 0.5
    assert abs(s["steady"][0]["turn_rate_dps"] - 8.0) < 0.5
    v, a, j = f.vel_ned_mps, f.acc_ned_mps2, f.jerk_ned_mps3
    vxa = np.cross(v, a)
    k1 = np.linalg.norm(vxa, axis=1) / np.linalg.norm(v, axis=1) ** 3
    k2 = np.einsum("ij,ij->i", vxa, j) / np.einsum("ij,ij->i", vxa, vxa)
    sel = (f.t_s > 1.0) & (f.t_s < 29.0)
    # helix of the turn: k1 = w cos(gamma)^2 / V ... constant along the record
    assert np.ptp(k1[sel]) < 0.03 * np.mean(k1[sel])
    assert np.ptp(k2[sel]) < 0.1 * abs(np.mean(k2[sel]))
    # torsion of a helix: k2 = omega sin(gamma) cos(gamma) / V (sign: right turn, NED)
    w = np.radians(s["steady"][0]["turn_rate_dps"])
    g = np.radians(s["gamma_mean_deg"])
    expected = -w * np.sin(g) * np.cos(g) / np.mean(np.linalg.norm(v[sel], axis=1))
    assert abs(np.mean(k2[sel]) - expected) < 0.1 * abs(expected)


def test_straight_flight_is_straight_and_wings_level(flights) -> None:
    _, _, s = flights["straight"]
    assert abs(s["steady"][0]["turn_rate_dps"]) < 0.05
    assert s["max_abs_bank_deg"] < 0.1
    assert abs(s["gamma_mean_deg"]) < 0.1


def test_reversal_profile_peak_rate_is_the_one_asked_for() -> None:
    prof = mv.reversal(8.0, 10.0, 10.0, 30.0)
    t = np.linspace(9.0, 21.0, 12001)
    val, rate = prof.eval_many(t)
    phi0 = np.degrees(np.arctan(np.radians(8.0) * mv.V400_MPS / mv.G_MPS2))
    assert val[0] == 1.0 and val[-1] == -1.0
    np.testing.assert_allclose(np.max(np.abs(rate)) * phi0, 30.0, rtol=1e-3)
    np.testing.assert_allclose(np.gradient(val, t), rate, atol=1e-3)


def test_unknown_maneuver_names_the_known_ones() -> None:
    with pytest.raises(KeyError, match="climbing_turn"):
        mv.get_maneuver("Z")


def test_flat_earth_kinematics_agree_with_jsbsims_own_force_model(flights) -> None:
    """The IMU is built from the truth kinematics in the flat-Earth NED frame; JSBSim's
    aerodynamic + thrust force over mass is the physical accelerometer at the c.g. They
    differ only by what the flat Earth leaves out (Coriolis, true gravity: ~0.003 g)."""
    from sitl_replay.sensors import specific_force_at

    _, f, _ = flights["A"]
    f_ours = specific_force_at(f.acc_ned_mps2, f.euler_rad, f.omega_body_radps,
                               f.omega_dot_body_radps2, np.zeros(3))
    assert np.max(np.abs(f_ours - f.jsbsim_f_cg_body_mps2)) < 0.005 * 9.80665
    dw = np.abs(f.omega_dot_body_radps2 - f.jsbsim_omega_dot_body_radps2)
    # equal in steady flight; in the reversal they differ by half a sim step of
    # JSBSim's Euler rate integration (d2w/dt2 dt / 2), and at the actuator corners
    assert np.median(dw) < 1e-6
    assert np.percentile(dw, 99) < 5e-3
    assert np.max(dw) < 0.05
