"""Terrain models: bilinear look-up on a lat/lon grid, voids and edges, SRTM mosaics."""

from __future__ import annotations

import numpy as np
import pytest

from companion.terrain import FlatTerrain, GeodeticGrid, mosaic_tiles


def _plane(lat, lon):
    return 812.5 + 1500.0 * (lat - 46.0) - 730.0 * (lon - 7.0)


def _plane_grid(n=41, m=61, descending_lat=False):
    lat = 46.0 + np.arange(n) * 0.01
    lon = 7.0 + np.arange(m) * 0.005
    if descending_lat:
        lat = lat[::-1]
    h = _plane(lat[:, None], lon[None, :])
    return GeodeticGrid(lat, lon, h), lat, lon


@pytest.mark.parametrize("descending_lat", [False, True])
def test_bilinear_is_exact_on_a_plane(descending_lat):
    grid, lat, lon = _plane_grid(descending_lat=descending_lat)
    rng = np.random.default_rng(1)
    qlat = rng.uniform(lat.min(), lat.max(), 5000)
    qlon = rng.uniform(lon.min(), lon.max(), 5000)
    h, valid = grid.height_msl_m(qlat, qlon)
    assert valid.all()
    # heights are stored as float32: 1e-4 m covers their rounding
    assert np.max(np.abs(h - _plane(qlat, qlon))) < 1e-3


def test_lookup_returns_the_sample_values_at_grid_nodes():
    rng = np.random.default_rng(2)
    lat = 10.0 + 0.1 * np.arange(6)
    lon = -3.0 + 0.2 * np.arange(5)
    vals = rng.integers(-400, 4000, size=(6, 5)).astype(float)
    grid = GeodeticGrid(lat, lon, vals)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    h, valid = grid.height_msl_m(la.ravel(), lo.ravel())
    assert valid.all()
    assert np.max(np.abs(h - vals.ravel())) < 1e-6


def test_bilinear_between_four_known_values():
    grid = GeodeticGrid(np.array([0.0, 1.0]), np.array([0.0, 1.0]),
                        np.array([[0.0, 10.0], [20.0, 40.0]]))
    h, valid = grid.height_msl_m(np.array([0.5, 0.25, 1.0]), np.array([0.5, 0.75, 1.0]))
    # (1-ti)(1-tj) h00 + (1-ti) tj h01 + ti (1-tj) h10 + ti tj h11
    expected = [0.25 * (0 + 10 + 20 + 40), 0.75 * 0.75 * 10 + 0.25 * 0.25 * 20 + 0.25 * 0.75 * 40,
                40.0]
    assert valid.all()
    assert np.max(np.abs(h - expected)) < 1e-9


def test_points_outside_the_grid_are_unavailable_not_zero():
    grid, lat, lon = _plane_grid()
    qlat = np.array([lat.min() - 1e-4, lat.max() + 1e-4, lat.min(), lat.max(), 46.1])
    qlon = np.array([7.1, 7.1, lon.min(), lon.max(), lon.max() + 0.01])
    h, valid = grid.height_msl_m(qlat, qlon)
    assert valid.tolist() == [False, False, True, True, False]
    assert np.isnan(h[~valid]).all()
    assert abs(h[2] - _plane(lat.min(), lon.min())) < 1e-3
    assert abs(h[3] - _plane(lat.max(), lon.max())) < 1e-3


def test_a_void_makes_its_four_cells_unavailable_only():
    lat = np.arange(5.0)
    lon = np.arange(5.0)
    h = np.full((5, 5), 100.0)
    h[2, 2] = np.nan
    grid = GeodeticGrid(lat, lon, h)
    q = np.array([[1.5, 1.5], [2.5, 2.5], [1.5, 2.5], [2.0, 2.0], [0.5, 0.5], [3.5, 1.5],
                  [2.0, 0.5]])
    hh, valid = grid.height_msl_m(q[:, 0], q[:, 1])
    assert valid.tolist() == [False, False, False, False, True, True, True]
    assert np.isnan(hh[:4]).all()
    assert np.max(np.abs(hh[4:] - 100.0)) == 0.0


def test_non_finite_queries_are_unavailable():
    grid, _, _ = _plane_grid()
    h, valid = grid.height_msl_m(np.array([np.nan, 46.1]), np.array([7.1, np.inf]))
    assert not valid.any()
    assert np.isnan(h).all()


def test_flat_terrain_everywhere_valid():
    flat = FlatTerrain(432.0)
    h, valid = flat.height_msl_m(np.array([0.0, 89.0, np.nan]), np.array([0.0, 179.0, 1.0]))
    assert valid.tolist() == [True, True, False]
    assert h[0] == 432.0 and h[1] == 432.0 and np.isnan(h[2])


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"lat_deg": np.array([0.0, 1.0, 3.0])}, "lat_deg"),
    ({"lon_deg": np.array([0.0])}, "lon_deg"),
    ({"height_msl_m": np.zeros((2, 2))}, "height_msl_m"),
])
def test_grid_constructor_names_the_bad_argument(kwargs, name):
    args = {"lat_deg": np.array([0.0, 1.0, 2.0]), "lon_deg": np.array([0.0, 1.0]),
            "height_msl_m": np.zeros((3, 2))}
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        GeodeticGrid(**args)


def test_flat_terrain_rejects_out_of_range_elevation():
    with pytest.raises(ValueError, match="elevation_msl_m"):
        FlatTerrain(1e5)


def _tile(lat_sw, lon_sw, s, base):
    """A tile whose heights are linear in latitude and longitude (row 0 north)."""
    r = np.arange(s)[:, None]
    c = np.arange(s)[None, :]
    lat = lat_sw + (s - 1 - r) / (s - 1)
    lon = lon_sw + c / (s - 1)
    return lat_sw, lon_sw, (base + 100.0 * lat + 10.0 * lon) + 0.0 * r * c


def test_mosaic_joins_tiles_and_leaves_missing_tiles_unavailable():
    s = 11
    tiles = [_tile(46, 7, s, 0.0), _tile(46, 8, s, 0.0), _tile(47, 7, s, 0.0)]  # no N47E008
    grid = mosaic_tiles(tiles)
    assert grid.bounds_deg == (46.0, 48.0, 7.0, 9.0)
    q_lat = np.array([46.5, 46.5, 47.5, 47.5, 47.0, 46.95])
    q_lon = np.array([7.5, 8.0, 7.25, 8.5, 7.999, 8.95])
    h, valid = grid.height_msl_m(q_lat, q_lon)
    assert valid.tolist() == [True, True, True, False, True, True]
    ok = valid
    assert np.max(np.abs(h[ok] - (100.0 * q_lat[ok] + 10.0 * q_lon[ok]))) < 1e-3


def test_mosaic_fills_a_void_on_a_shared_edge_from_the_neighbour():
    s = 5
    a = _tile(46, 7, s, 0.0)
    b = _tile(46, 8, s, 0.0)
    b[2][2, 0] = np.nan  # western edge of N46E008, shared with N46E007's eastern edge
    grid = mosaic_tiles([a, b])
    h, valid = grid.height_msl_m(np.array([46.5]), np.array([8.0]))
    assert valid[0]
    assert abs(h[0] - (100.0 * 46.5 + 80.0)) < 1e-3


def test_mosaic_rejects_mixed_tile_sizes():
    with pytest.raises(ValueError, match="tiles"):
        mosaic_tiles([_tile(46, 7, 5, 0.0), _tile(46, 8, 7, 0.0)])


def test_bilinear_stays_within_the_four_surrounding_samples():
    rng = np.random.default_rng(8)
    for _ in range(20):
        n, m = rng.integers(2, 30, size=2)
        lat = rng.uniform(-60, 60) + rng.uniform(1e-4, 0.1) * np.arange(n)
        lon = rng.uniform(-170, 170) + rng.uniform(1e-4, 0.1) * np.arange(m)
        h = rng.uniform(-400.0, 8000.0, size=(n, m))
        grid = GeodeticGrid(lat, lon, h)
        qlat = rng.uniform(lat[0], lat[-1], 200)
        qlon = rng.uniform(lon[0], lon[-1], 200)
        hh, valid = grid.height_msl_m(qlat, qlon)
        assert valid.all()
        i = np.clip(np.searchsorted(lat, qlat) - 1, 0, n - 2)
        j = np.clip(np.searchsorted(lon, qlon) - 1, 0, m - 2)
        corners = np.stack([h[i, j], h[i, j + 1], h[i + 1, j], h[i + 1, j + 1]])
        h32 = corners.astype(np.float32).astype(np.float64)
        assert np.all(hh >= h32.min(axis=0) - 1e-6) and np.all(hh <= h32.max(axis=0) + 1e-6)
