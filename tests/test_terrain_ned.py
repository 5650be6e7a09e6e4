"""Terrain under NED points: the geodetic round trip through pymap3d, clearance, health."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest

from companion.terrain import FlatTerrain, GeodeticGrid, NedTerrain, TerrainHealth

ORIGIN = (46.2, 7.3, 1500.0)


def test_ned_to_geodetic_round_trip_with_down_as_altitude_below_the_origin():
    terrain = NedTerrain(FlatTerrain(0.0), ORIGIN)
    rng = np.random.default_rng(5)
    ned = rng.uniform([-20e3, -20e3, -3000.0], [20e3, 20e3, 1000.0], size=(1000, 3))
    lat, lon, alt = terrain.geodetic(ned)
    assert np.max(np.abs(alt - (ORIGIN[2] - ned[:, 2]))) < 1e-9
    # north/east are the tangent plane's; read back at the origin's altitude they move
    # by under 0.2 m within 20 km of the origin
    back = np.column_stack(pymap3d.geodetic2ned(lat, lon, ORIGIN[2], *ORIGIN))
    assert np.max(np.abs(back[:, :2] - ned[:, :2])) < 0.25


def test_origin_maps_to_itself():
    terrain = NedTerrain(FlatTerrain(0.0), ORIGIN)
    lat, lon, alt = terrain.geodetic(np.zeros((1, 3)))
    assert abs(lat[0] - ORIGIN[0]) < 1e-12 and abs(lon[0] - ORIGIN[1]) < 1e-12
    assert abs(alt[0] - ORIGIN[2]) < 1e-6


def test_clearance_over_flat_ground_is_altitude_minus_elevation():
    terrain = NedTerrain(FlatTerrain(400.0), ORIGIN)
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 300.0], [0.0, 0.0, -250.0], [0.0, 0.0, 1200.0]])
    clr, valid, health = terrain.clearance_m(pts)
    assert health is TerrainHealth.OK and valid.all()
    assert np.max(np.abs(clr - np.array([1100.0, 800.0, 1350.0, -100.0]))) < 1e-6
    down, _, _ = terrain.terrain_down_m(pts)
    assert np.max(np.abs(down - 1100.0)) < 1e-6


def test_clearance_far_from_the_origin_ignores_the_tangent_plane_rise():
    # the tangent plane rises x^2 / 2R (2 m at 5 km) over the ground; autopilots'
    # down is altitude below the origin, so a point at d = 0 is at the origin's altitude
    terrain = NedTerrain(FlatTerrain(0.0), ORIGIN)
    clr, _, _ = terrain.clearance_m(np.array([[5000.0, 0.0, 0.0], [0.0, -20e3, 100.0]]))
    assert np.max(np.abs(clr - np.array([ORIGIN[2], ORIGIN[2] - 100.0]))) < 1e-9


def test_grid_terrain_under_ned_points_matches_the_geodetic_lookup():
    lat = np.linspace(46.0, 46.4, 81)
    lon = np.linspace(7.0, 7.6, 121)
    h = 800.0 + 3000.0 * (lat[:, None] - 46.0) + 400.0 * (lon[None, :] - 7.0)
    grid = GeodeticGrid(lat, lon, h)
    terrain = NedTerrain(grid, ORIGIN)
    rng = np.random.default_rng(6)
    ned = rng.uniform([-10e3, -10e3, -500.0], [10e3, 10e3, 500.0], size=(300, 3))
    height, valid, health = terrain.height_msl_m(ned)
    assert health is TerrainHealth.OK and valid.all()
    glat, glon, _ = pymap3d.ned2geodetic(ned[:, 0], ned[:, 1], 0.0, *ORIGIN)
    galt = ORIGIN[2] - ned[:, 2]
    expected = 800.0 + 3000.0 * (glat - 46.0) + 400.0 * (glon - 7.0)
    assert np.max(np.abs(height - expected)) < 1e-3
    clr, _, _ = terrain.clearance_m(ned)
    assert np.max(np.abs(clr - (galt - expected))) < 1e-3


def test_points_off_the_grid_are_unavailable():
    grid = GeodeticGrid(np.array([46.1, 46.3]), np.array([7.2, 7.4]), np.full((2, 2), 500.0))
    terrain = NedTerrain(grid, ORIGIN)
    # 50 km north is beyond 46.3 N
    clr, valid, health = terrain.clearance_m(np.array([[0.0, 0.0, 0.0], [50e3, 0.0, 0.0]]))
    assert valid.tolist() == [True, False]
    assert health is TerrainHealth.UNAVAILABLE
    assert np.isnan(clr[1]) and abs(clr[0] - 1000.0) < 1e-6


def test_without_origin_nothing_is_available():
    terrain = NedTerrain(FlatTerrain(0.0))
    assert not terrain.has_origin and terrain.geodetic(np.zeros((2, 3))) is None
    clr, valid, health = terrain.clearance_m(np.zeros((2, 3)))
    assert health is TerrainHealth.NO_ORIGIN
    assert not valid.any() and np.isnan(clr).all()
    with_origin = terrain.with_origin(*ORIGIN)
    assert with_origin.origin == ORIGIN
    _, valid, health = with_origin.clearance_m(np.zeros((2, 3)))
    assert health is TerrainHealth.OK and valid.all()


@pytest.mark.parametrize("origin", [(91.0, 0.0, 0.0), (0.0, 0.0, np.nan), (0.0, 500.0, 0.0)])
def test_bad_origin_is_refused(origin):
    with pytest.raises(ValueError, match="origin"):
        NedTerrain(FlatTerrain(0.0), origin)
