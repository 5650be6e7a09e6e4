"""Terrain seen from the local NED frame.

The NED frame is the autopilot's LOCAL_POSITION_NED frame, tied to a geodetic origin
(latitude, longitude in degrees, altitude in metres MSL) from GPS_GLOBAL_ORIGIN or the
config. As autopilots define LOCAL_POSITION_NED, the down coordinate is the altitude
below the origin's (alt_msl = alt0_msl - d), not a depth below the tangent plane: the
tangent plane rises d^2 / 2R above the ground (8 m at 10 km, 31 m at 20 km), which
would read as clearance the vehicle does not have. North and east go to latitude and
longitude through pymap3d on the WGS-84 ellipsoid (``ned2geodetic``'s two steps,
``enu2uvw`` and ``ecef2geodetic``, with the origin's ECEF position computed once).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import pymap3d

from companion.terrain.grid import FlatTerrain, TerrainHealth

# flat terrain: points within this far of the origin (north and east) skip the geodetic
# conversion (their latitude and longitude are surely finite, the height is the same)
_FLAT_DIRECT_M = 1.0e7


def _health(valid: np.ndarray) -> TerrainHealth:
    """OK when every point has terrain under it, else UNAVAILABLE."""
    return TerrainHealth.OK if bool(valid.all()) else TerrainHealth.UNAVAILABLE


def _no_origin(n: int) -> tuple[np.ndarray, np.ndarray, TerrainHealth]:
    """The answer for n points before the NED frame has a geodetic origin."""
    return np.full(n, np.nan), np.zeros(n, dtype=bool), TerrainHealth.NO_ORIGIN


class TerrainModel(Protocol):
    """Anything that gives heights MSL and a validity at latitude/longitude (degrees)."""

    def height_msl_m(self, lat_deg: np.ndarray, lon_deg: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]: ...


class NedTerrain:
    """A terrain model plus the geodetic origin of the NED frame (or none yet).

    Immutable: ``with_origin`` returns a new view when GPS_GLOBAL_ORIGIN arrives or
    changes. Every query takes NED points ``(N, 3)`` and returns per-point arrays and
    a ``TerrainHealth``; invalid points carry NaN and ``valid = False``.
    """

    __slots__ = ("_ecef0", "_ell", "_h0", "_lat0", "_lon0", "model")

    def __init__(self, model: TerrainModel,
                 origin: tuple[float, float, float] | None = None) -> None:
        if not callable(getattr(model, "height_msl_m", None)):
            raise ValueError("model: must provide height_msl_m(lat_deg, lon_deg)")
        self.model = model
        if origin is None:
            self._lat0 = self._lon0 = self._h0 = None
        else:
            lat0, lon0, h0 = (float(v) for v in origin)
            if not (np.isfinite(lat0) and -90.0 <= lat0 <= 90.0):
                raise ValueError(f"origin: latitude must be within [-90, 90] deg, got {lat0}")
            if not (np.isfinite(lon0) and -180.0 <= lon0 <= 360.0):
                raise ValueError(f"origin: longitude must be within [-180, 360] deg, got {lon0}")
            if not (np.isfinite(h0) and -1000.0 <= h0 <= 50000.0):
                raise ValueError(f"origin: altitude must be within [-1000, 50000] m MSL, got {h0}")
            self._lat0, self._lon0, self._h0 = lat0, lon0, h0
        # per origin, once: the WGS-84 ellipsoid and the origin's ECEF position, which
        # pymap3d.ned2geodetic would work out again at every query
        self._ell = pymap3d.Ellipsoid.from_name("wgs84")
        self._ecef0 = (None if origin is None
                       else pymap3d.geodetic2ecef(self._lat0, self._lon0, self._h0, self._ell))

    def with_origin(self, lat_deg: float, lon_deg: float, alt_msl_m: float) -> NedTerrain:
        """The same terrain seen from a new NED origin."""
        return NedTerrain(self.model, (lat_deg, lon_deg, alt_msl_m))

    @property
    def origin(self) -> tuple[float, float, float] | None:
        """(lat_deg, lon_deg, alt_msl_m) of the NED origin, or None."""
        if self._lat0 is None:
            return None
        return (self._lat0, self._lon0, self._h0)

    @property
    def has_origin(self) -> bool:
        return self._lat0 is not None

    def geodetic(self, pos_ned_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(lat_deg, lon_deg, alt_msl_m), each (N,), of NED points (N, 3); None without origin."""
        if self._lat0 is None:
            return None
        p = np.asarray(pos_ned_m, dtype=np.float64).reshape(-1, 3)
        lat, lon = self._lat_lon(p[:, 0], p[:, 1])
        return lat, lon, self._h0 - p[:, 2]

    def _lat_lon(self, n: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latitude and longitude (deg) of north and east coordinates (N,): the steps of
        pymap3d.ned2geodetic(n, e, 0, lat0, lon0, h0), ENU -> ECEF with the origin's ECEF
        position kept from the constructor, then ECEF -> geodetic."""
        x0, y0, z0 = self._ecef0
        u, v, w = pymap3d.enu2uvw(e, n, -0.0, self._lat0, self._lon0)
        lat, lon, _ = pymap3d.ecef2geodetic(x0 + u, y0 + v, z0 + w, self._ell)
        return (np.atleast_1d(np.asarray(lat, dtype=np.float64)),
                np.atleast_1d(np.asarray(lon, dtype=np.float64)))

    def clearance_m(self, pos_ned_m: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, TerrainHealth]:
        """Height above the terrain (N,) of NED points (N, 3), validity (N,), health.

        clearance = altitude MSL of the point - terrain height MSL under it (along the
        local vertical). Negative means below the terrain surface.
        """
        p = np.asarray(pos_ned_m, dtype=np.float64).reshape(-1, 3)
        # (all of p within the limit, one contiguous pass, implies north and east are)
        if self._lat0 is not None and type(self.model) is FlatTerrain and p.shape[0] and \
                (float(np.abs(p).max()) < _FLAT_DIRECT_M
                 or float(np.abs(p[:, :2]).max()) < _FLAT_DIRECT_M):
            return self._flat_clearance(p[:, 2])
        return self._clearance(p[:, 0], p[:, 1], p[:, 2])

    def clearance_ned_m(self, north_m: np.ndarray, east_m: np.ndarray, down_m: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, TerrainHealth]:
        """``clearance_m`` of points given by their coordinates, three (N,) arrays (for
        callers that hold the coordinates apart: no (N, 3) array to build)."""
        n = np.asarray(north_m, dtype=np.float64).reshape(-1)
        e = np.asarray(east_m, dtype=np.float64).reshape(-1)
        d = np.asarray(down_m, dtype=np.float64).reshape(-1)
        if self._lat0 is not None and type(self.model) is FlatTerrain and n.size and \
                float(np.abs(n).max()) < _FLAT_DIRECT_M and float(np.abs(e).max()) < _FLAT_DIRECT_M:
            return self._flat_clearance(d)
        return self._clearance(n, e, d)

    def flat_within(self, reach_m: float) -> bool:
        """True when, for points whose north and east lie within ``reach_m`` of the origin,
        the down coordinate alone gives the clearance (flat terrain, an origin known):
        then ``flat_clearance_m`` answers as ``clearance_ned_m`` would."""
        return self._lat0 is not None and type(self.model) is FlatTerrain \
            and reach_m < _FLAT_DIRECT_M

    def flat_clearance_m(self, down_m: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, TerrainHealth]:
        """``clearance_ned_m`` of points (N,) given by their down coordinates alone, for
        points that ``flat_within`` covers (the caller's bound on north and east)."""
        return self._flat_clearance(np.asarray(down_m, dtype=np.float64).reshape(-1))

    def _flat_clearance(self, down_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, TerrainHealth]:
        """Flat terrain near the origin: the clearance is the altitude less the elevation."""
        alt = self._h0 - down_m
        valid = np.isfinite(alt)
        if valid.all():  # the common case: no NaN to put in
            alt -= self.model.elevation_msl_m
            return alt, valid, TerrainHealth.OK
        return np.where(valid, alt - self.model.elevation_msl_m, np.nan), valid, \
            TerrainHealth.UNAVAILABLE

    def _clearance(self, n: np.ndarray, e: np.ndarray, d: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, TerrainHealth]:
        """The general look-up: geodetic position, the model's height under it."""
        if self._lat0 is None:
            return _no_origin(n.size)
        lat, lon = self._lat_lon(n, e)
        alt = self._h0 - d
        terrain, valid = self.model.height_msl_m(lat, lon)
        valid = valid & np.isfinite(alt)
        if valid.all():
            alt -= terrain
            return alt, valid, TerrainHealth.OK
        return np.where(valid, alt - terrain, np.nan), valid, TerrainHealth.UNAVAILABLE

    def height_msl_m(self, pos_ned_m: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, TerrainHealth]:
        """Terrain height MSL (N,) under NED points (N, 3), validity (N,), health."""
        p = np.asarray(pos_ned_m, dtype=np.float64).reshape(-1, 3)
        geo = self.geodetic(p)
        if geo is None:
            return _no_origin(p.shape[0])
        lat, lon, _ = geo
        terrain, valid = self.model.height_msl_m(lat, lon)
        return np.where(valid, terrain, np.nan), valid, _health(valid)

    def terrain_down_m(self, pos_ned_m: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, TerrainHealth]:
        """NED down coordinate (N,) of the terrain surface under NED points (N, 3).

        d_terrain = d + clearance: the point on the local vertical where the altitude
        equals the terrain height (the tangent plane's tilt from the local vertical,
        under 0.1 deg within 10 km of the origin, is neglected).
        """
        p = np.asarray(pos_ned_m, dtype=np.float64).reshape(-1, 3)
        clearance, valid, health = self.clearance_m(p)
        return np.where(valid, p[:, 2] + clearance, np.nan), valid, health

    def __repr__(self) -> str:
        return f"NedTerrain({self.model!r}, origin={self.origin})"
