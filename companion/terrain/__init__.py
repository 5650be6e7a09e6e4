"""Terrain models, height look-up in NED, and ground-proximity alerting (pure numeric core).

Models: ``FlatTerrain(elevation_msl_m)`` and ``GeodeticGrid(lat_deg, lon_deg, height_msl_m)``
(``mosaic_tiles`` builds one from SRTM-layout tiles); both answer
``height_msl_m(lat_deg, lon_deg) -> (heights, valid)``. ``NedTerrain(model, origin)`` answers
for NED points through pymap3d. ``GroundProximity(GpwsParams())`` turns a state and its
predicted path into a ``GpwsResult`` (alert level, time to breach, minimum clearance, time
to the last escape). File loaders live in ``companion.service.terrain_files``.

Usage (one assessment per prediction; times in s after the state's time t0)::

    from companion.terrain import GpwsParams, GroundProximity, NedTerrain, FlatTerrain
    from companion.service.terrain_files import load_terrain_model   # shell side only

    model = load_terrain_model("srtm", srtm_dir="/var/lib/companion/srtm")  # or FlatTerrain(0.0)
    terrain = NedTerrain(model).with_origin(lat_deg, lon_deg, alt_msl_m)  # GPS_GLOBAL_ORIGIN
    gp = GroundProximity(GpwsParams())
    path_t_s = gp.path_time_grid()           # (M,) 0 .. path_horizon_s every path_dt_s
    path_ned_m = ...                          # (M, 3) the blended prediction on that grid
    r = gp.assess(t0_us, pos_ned_m, vel_ned_mps, acc_ned_mps2, euler_rad,
                  path_t_s, path_ned_m, kw, terrain)
    r.alert, r.time_to_breach_s, r.min_clearance_m, r.time_to_last_escape_s, r.escape
    r.log_fields()        # the prediction log's "gpws" object
    r.statustext, r.collision_fields()       # for STATUSTEXT and COLLISION
    gp.reset()            # with the pipeline's reset

Look-ups over many points: ``model.height_msl_m(lat_deg (N,), lon_deg (N,)) -> (h (N,),
valid (N,))`` and ``terrain.clearance_m(pos_ned_m (N, 3)) -> (clearance (N,), valid (N,),
TerrainHealth)``; invalid points are NaN with ``valid`` False, never zero.
"""

from companion.terrain.envelopes import mode1_level, mode2_inside, mode2_top_m
from companion.terrain.escape import ESCAPE_NAMES, bank_and_load_factor, escape_paths
from companion.terrain.gpws import (
    AlertLatch,
    EnvelopeBaseline,
    GpwsResult,
    GroundProximity,
    StraightLineBaseline,
    assess_path,
    envelope_alert,
    first_breach_s,
    path_time_grid,
    straight_line_alert,
    straight_line_path,
)
from companion.terrain.grid import FlatTerrain, GeodeticGrid, TerrainHealth, mosaic_tiles
from companion.terrain.ned import NedTerrain, TerrainModel
from companion.terrain.params import GpwsParams

__all__ = [
    "ESCAPE_NAMES",
    "AlertLatch",
    "EnvelopeBaseline",
    "FlatTerrain",
    "GeodeticGrid",
    "GpwsParams",
    "GpwsResult",
    "GroundProximity",
    "NedTerrain",
    "StraightLineBaseline",
    "TerrainHealth",
    "TerrainModel",
    "assess_path",
    "bank_and_load_factor",
    "envelope_alert",
    "escape_paths",
    "first_breach_s",
    "mode1_level",
    "mode2_inside",
    "mode2_top_m",
    "mosaic_tiles",
    "path_time_grid",
    "straight_line_alert",
    "straight_line_path",
]
