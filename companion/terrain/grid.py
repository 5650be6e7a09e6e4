"""Terrain height models over latitude and longitude, heights in metres above mean sea level.

Conventions, stated once (as AP_Terrain does): latitude and longitude in degrees (WGS-84),
rows of a grid run along latitude (south to north once built), columns along longitude
(west to east). A look-up returns a height and a validity: a void, a missing tile or a
point outside the grid is ``valid = False`` with the height NaN, never a silent zero.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence

import numpy as np


class TerrainHealth(enum.Enum):
    """State of the terrain under a set of queried points."""

    OK = "ok"  # every queried point has a terrain height
    UNAVAILABLE = "unavailable"  # some points fall on a void, a missing tile or off the grid
    NO_ORIGIN = "no_origin"  # no geodetic origin for the NED frame yet: nothing can be looked up


class FlatTerrain:
    """Flat ground at ``elevation_msl_m`` everywhere (the embedded default)."""

    def __init__(self, elevation_msl_m: float) -> None:
        if not np.isfinite(elevation_msl_m) or not -500.0 <= elevation_msl_m <= 9000.0:
            raise ValueError(
                f"elevation_msl_m: must be within [-500, 9000] m, got {elevation_msl_m}")
        self.elevation_msl_m = float(elevation_msl_m)

    def height_msl_m(self, lat_deg: np.ndarray, lon_deg: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Heights (N,) and validity (N,): the elevation wherever the position is finite."""
        lat = np.asarray(lat_deg, dtype=np.float64)
        lon = np.asarray(lon_deg, dtype=np.float64)
        valid = np.isfinite(lat) & np.isfinite(lon)
        h = np.where(valid, self.elevation_msl_m, np.nan)
        return h, valid

    def __repr__(self) -> str:
        return f"FlatTerrain(elevation_msl_m={self.elevation_msl_m})"


def _uniform_step(axis: np.ndarray, name: str) -> float:
    if axis.ndim != 1 or axis.size < 2:
        raise ValueError(f"{name}: must be a 1-D array of at least 2 values, "
                         f"got shape {axis.shape}")
    if not np.all(np.isfinite(axis)):
        raise ValueError(f"{name}: must be finite")
    d = np.diff(axis)
    step = float(axis[-1] - axis[0]) / (axis.size - 1)
    if step == 0.0 or not np.allclose(d, step, rtol=1e-6, atol=1e-12):
        raise ValueError(f"{name}: must be strictly monotonic with a uniform step")
    return step


class GeodeticGrid:
    """A regular latitude/longitude grid of heights MSL with bilinear look-up.

    ``lat_deg`` (n,) and ``lon_deg`` (m,) are the sample positions (uniform steps, either
    order; stored south-to-north and west-to-east), ``height_msl_m`` (n, m) the heights
    with NaN for voids. Heights are kept as float32 (a 1 arc-second SRTM tile is
    3601 x 3601) and interpolated in float64.
    """

    def __init__(self, lat_deg: np.ndarray, lon_deg: np.ndarray, height_msl_m: np.ndarray) -> None:
        lat = np.asarray(lat_deg, dtype=np.float64)
        lon = np.asarray(lon_deg, dtype=np.float64)
        h = np.asarray(height_msl_m)
        dlat = _uniform_step(lat, "lat_deg")
        dlon = _uniform_step(lon, "lon_deg")
        if h.shape != (lat.size, lon.size):
            raise ValueError(
                f"height_msl_m: expected shape ({lat.size}, {lon.size}) from lat_deg and "
                f"lon_deg, got {h.shape}")
        if dlat < 0:
            lat, h, dlat = lat[::-1], h[::-1, :], -dlat
        if dlon < 0:
            lon, h, dlon = lon[::-1], h[:, ::-1], -dlon
        if lat[0] < -90.0 or lat[-1] > 90.0:
            raise ValueError("lat_deg: must be within [-90, 90]")
        self.lat0_deg = float(lat[0])
        self.lon0_deg = float(lon[0])
        self._lat1_deg = float(lat[-1])
        self._lon1_deg = float(lon[-1])
        self.dlat_deg = float(dlat)
        self.dlon_deg = float(dlon)
        self.n_lat = lat.size
        self.n_lon = lon.size
        self._h = np.ascontiguousarray(h, dtype=np.float32)
        self._flat = self._h.ravel()
        self._corner_offsets = np.array([0, 1, self.n_lon, self.n_lon + 1], dtype=np.intp)

    @property
    def lat_deg(self) -> np.ndarray:
        return self.lat0_deg + self.dlat_deg * np.arange(self.n_lat)

    @property
    def lon_deg(self) -> np.ndarray:
        return self.lon0_deg + self.dlon_deg * np.arange(self.n_lon)

    @property
    def height_grid_msl_m(self) -> np.ndarray:
        """The stored (n, m) heights, south-to-north rows (read-only view)."""
        v = self._h.view()
        v.flags.writeable = False
        return v

    @property
    def bounds_deg(self) -> tuple[float, float, float, float]:
        """(lat_min, lat_max, lon_min, lon_max) of the sample positions."""
        return (self.lat0_deg, self._lat1_deg, self.lon0_deg, self._lon1_deg)

    def height_msl_m(self, lat_deg: np.ndarray, lon_deg: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear heights (N,) and validity (N,) at the given positions.

        A point is valid when it lies inside the grid (edges included) and the four
        surrounding samples are not voids. Invalid points get NaN.
        """
        lat = np.asarray(lat_deg, dtype=np.float64).ravel()
        lon = np.asarray(lon_deg, dtype=np.float64).ravel()
        fi = (lat - self.lat0_deg) / self.dlat_deg
        fj = (lon - self.lon0_deg) / self.dlon_deg
        eps = 1e-9
        lo, hi_i, hi_j = -eps, self.n_lat - 1 + eps, self.n_lon - 1 + eps
        # all points inside (the usual case) shown by the extremes; a NaN fails it too
        if fi.size and fi.min() >= lo and fi.max() <= hi_i and fj.min() >= lo \
                and fj.max() <= hi_j:
            inside = None
        else:
            inside = (fi >= lo) & (fi <= hi_i) & (fj >= lo) & (fj <= hi_j)
            fi = np.where(inside, fi, 0.0)
            fj = np.where(inside, fj, 0.0)
        i0 = np.floor(fi).astype(np.intp)
        j0 = np.floor(fj).astype(np.intp)
        np.maximum(i0, 0, out=i0)  # the clip of integers, as two ufuncs
        np.minimum(i0, self.n_lat - 2, out=i0)
        np.maximum(j0, 0, out=j0)
        np.minimum(j0, self.n_lon - 2, out=j0)
        ti = (fi - i0).clip(0.0, 1.0)
        tj = (fj - j0).clip(0.0, 1.0)
        k = i0 * self.n_lon + j0
        # the four corners in one gather: (N, 4) of h00, h01, h10, h11
        corners = self._flat[k[:, None] + self._corner_offsets].astype(np.float64)
        h00, h01, h10, h11 = corners.T
        rj = 1.0 - tj
        h = (h00 * rj + h01 * tj) * (1.0 - ti) + (h10 * rj + h11 * tj) * ti
        valid = np.isfinite(h)
        if inside is not None:
            valid &= inside
        if not valid.all():
            h[~valid] = np.nan
        return h, valid

    def __repr__(self) -> str:
        b = self.bounds_deg
        return (f"GeodeticGrid(lat [{b[0]:.4f}, {b[1]:.4f}] deg, lon [{b[2]:.4f}, {b[3]:.4f}] "
                f"deg, {self.n_lat} x {self.n_lon})")


def mosaic_tiles(tiles: Sequence[tuple[int, int, np.ndarray]]) -> GeodeticGrid:
    """One grid from square one-degree tiles in the SRTM layout.

    Each tile is ``(lat_sw_deg, lon_sw_deg, heights)``, ``heights`` (s, s) with row 0 the
    northern edge and column 0 the western edge, both edges included (s = 1201 for
    3 arc-second, 3601 for 1 arc-second SRTM), voids NaN. Neighbouring tiles share
    their edge rows/columns (a void on a shared edge takes the neighbour's value).
    Tiles missing inside the bounding box stay NaN (unavailable).
    """
    if len(tiles) == 0:
        raise ValueError("tiles: need at least one tile")
    sizes = {np.asarray(t[2]).shape for t in tiles}
    if len(sizes) != 1:
        raise ValueError(f"tiles: all tiles must have the same shape, got {sorted(sizes)}")
    (s, s2), = sizes
    if s != s2 or s < 2:
        raise ValueError(f"tiles: tiles must be square with at least 2 samples, got ({s}, {s2})")
    lats = [int(t[0]) for t in tiles]
    lons = [int(t[1]) for t in tiles]
    if len(set(zip(lats, lons, strict=True))) != len(tiles):
        raise ValueError("tiles: the same tile appears twice")
    lat_min, lat_max = min(lats), max(lats)
    lon_min, lon_max = min(lons), max(lons)
    n = (lat_max - lat_min + 1) * (s - 1) + 1
    m = (lon_max - lon_min + 1) * (s - 1) + 1
    h = np.full((n, m), np.nan, dtype=np.float32)
    for lat_sw, lon_sw, heights in tiles:
        r0 = (int(lat_sw) - lat_min) * (s - 1)
        c0 = (int(lon_sw) - lon_min) * (s - 1)
        tile = np.asarray(heights, dtype=np.float32)[::-1, :]
        np.copyto(h[r0:r0 + s, c0:c0 + s], tile, where=np.isfinite(tile))
    lat = lat_min + np.arange(n) / (s - 1)
    lon = lon_min + np.arange(m) / (s - 1)
    return GeodeticGrid(lat, lon, h)
