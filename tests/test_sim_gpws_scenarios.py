"""GPWS scenarios: terrain files beside the tlog, truth terrain column, impact metadata."""

from __future__ import annotations

import os

import numpy as np
import pymap3d
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from sitl_replay import maneuvers as mv
from sitl_replay.simulate import SimOptions, bilinear, simulate
from sitl_replay.truth import read_truth

pytestmark = pytest.mark.slow

NAMES = ["gpws_dive_10deg", "gpws_reversal_ridge", "gpws_low_pass", "gpws_climb_over_ridge",
         "uav_dive_5deg"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("gpws")
    res = {}
    for name in NAMES:
        r = simulate(name, out, SimOptions(seed=1))
        res[name] = (r, read_truth(r.truth_path), np.load(r.terrain_path))
    return res


def test_every_gpws_scenario_has_terrain_and_an_expectation() -> None:
    gp = [m for m in mv.MANEUVERS.values() if m.gpws_expect]
    assert len(gp) >= 12
    assert {m.gpws_expect for m in gp} == {"impact", "safe"}
    assert any(m.aircraft != "f16" and m.gpws_expect == "impact" for m in gp)
    assert any(m.aircraft != "f16" and m.gpws_expect == "safe" for m in gp)
    assert all(m.terrain is not None for m in gp)
    assert mv.gpws_scenario_names() == [m.name for m in gp]
    assert set(mv.gpws_scenario_names("c172x")) == {m.name for m in gp if m.aircraft == "c172x"}


@pytest.mark.parametrize("name", NAMES)
def test_terrain_file_is_a_regular_grid_and_the_truth_column_is_its_lookup(runs, name) -> None:
    _, truth, z = runs[name]
    lat, lon, h = z["lat_deg"], z["lon_deg"], z["height_msl_m"]
    assert h.shape == (lat.size, lon.size)
    for axis in (lat, lon):
        d = np.diff(axis)
        assert np.all(d > 0) and np.ptp(d) < 1e-9 * np.mean(np.abs(axis))
    p = truth.pos_ned_m
    la, lo, _ = pymap3d.ned2geodetic(p[:, 0], p[:, 1], p[:, 2], *truth.origin)
    assert lat[0] < la.min() and la.max() < lat[-1] and lon[0] < lo.min() and lo.max() < lon[-1]
    np.testing.assert_allclose(truth.terrain_msl_m, bilinear(lat, lon, h, la, lo), atol=1e-3)
    assert truth.meta["terrain_file"] == f"{name}.terrain.npz"
    # the NED origin is on the ground below the start
    assert truth.origin[2] == pytest.approx(truth.terrain_msl_m[0], abs=1e-3)


@pytest.mark.parametrize("name", ["gpws_dive_10deg", "gpws_reversal_ridge", "uav_dive_5deg"])
def test_impact_scenarios_stop_at_the_first_sample_below_the_terrain(runs, name) -> None:
    res, truth, _ = runs[name]
    clearance = truth.alt_msl_m - truth.terrain_msl_m
    assert truth.meta["gpws_expect"] == "impact"
    assert truth.impact_time_us == truth.time_us[-1]
    assert clearance[-1] < 0.0 and np.all(clearance[:-1] >= 0.0)
    assert res.summary["impact_time_s"] == pytest.approx((truth.time_us[-1] - 60e6) * 1e-6)
    # the tlog stops there as well
    conn = mavutil.mavlink_connection(str(res.tlog_path))
    last = None
    while (m := conn.recv_match(type="HIGHRES_IMU")) is not None:
        last = m.time_usec
    assert last == truth.time_us[-1]


@pytest.mark.parametrize("name", ["gpws_low_pass", "gpws_climb_over_ridge"])
def test_safe_scenarios_never_come_near_the_ground(runs, name) -> None:
    _, truth, _ = runs[name]
    assert truth.meta["gpws_expect"] == "safe"
    assert truth.impact_time_us is None
    assert np.min(truth.alt_msl_m - truth.terrain_msl_m) > 100.0
    assert len(truth) == 6001


def test_the_reversal_ridge_is_only_reached_after_the_reversal(runs) -> None:
    _, truth, _ = runs["gpws_reversal_ridge"]
    t = truth.time_s - 60.0
    roll = truth.euler_rad[:, 0]
    assert np.all(roll[t < 8.0] < 0.0)       # left turn first
    assert np.all(roll[(t > 14.0)] > 0.0)    # then right
    assert 18.0 < t[-1] < 30.0               # impact well after the reversal


def test_dive_holds_its_flight_path_angle_and_speed(runs) -> None:
    res, truth, _ = runs["gpws_dive_10deg"]
    v = truth.vel_ned_mps
    gamma = np.degrees(np.arcsin(-v[:, 2] / np.linalg.norm(v, axis=1)))
    assert np.max(np.abs(gamma[200:] + 10.0)) < 0.3
    assert res.summary["speed_spread_fps"] < 15.0
