"""Terrain seen from the local NED frame.

The NED frame is the autopilot's LOCAL_POSITION_NED frame, tied to a geodetic origin
(latitude, longitude in degrees, altitude in metres MSL) from GPS_GLOBAL_ORIGIN or the
config. As autopilots define LOCAL_POSITION_NED, the down coordinate is the altitude
below the origin's (alt_msl = alt0_msl - d), not a depth below the tangent plane: the
tangent plane rises d^2 / 2R above the ground (8 m at 10 km, 31 m at 20 km), which
would read as clearance the vehicle does not have. North and east go to latitude and
longitude through ``pymap3d.ned2geodetic`` on the WGS-84 ellipsoid.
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

    __slots__ = ("_h0", "_lat0", "_lon0", "model")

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
        lat, lon, _ = pymap3d.ned2geodetic(p[:, 0], p[:, 1], 0.0,
                                           self._lat0, self._lon0, self._h0)
        return (np.atleast_1d(np.asarray(lat, dtype=np.float64)),
                np.atleast_1d(np.asarray(lon, dtype=np.float64)),
                self._h0 - p[:, 2])

    def clearance_m(self, pos_ned_m: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, TerrainHealth]:
        """Height above the terrain (N,) of NED points (N, 3), validity (N,), health.

        clearance = altitude MSL of the point - terrain height MSL under it (along the
        local vertical). Negative means below the terrain surface.
        """
        p = np.asarray(pos_ned_m, dtype=np.float64).reshape(-1, 3)
        if self._lat0 is not None and type(self.model) is FlatTerrain and p.shape[0] and \
                float(np.abs(p[:, :2]).max()) < _FLAT_DIRECT_M:
            alt = self._h0 - p[:, 2]
            valid = np.isfinite(alt)
            clearance = np.where(valid, alt - self.model.elevation_msl_m, np.nan)
            return clearance, valid, _health(valid)
        geo = self.geodetic(p)
        if geo is None:
            return _no_origin(p.shape[0])
        lat, lon, alt = geo
        terrain, valid = self.model.height_msl_m(lat, lon)
        valid = valid & np.isfinite(alt)
        clearance = np.where(valid, alt - terrain, np.nan)
        return clearance, valid, _health(valid)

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
