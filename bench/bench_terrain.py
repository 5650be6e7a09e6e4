"""Terrain look-up throughput and ground-proximity assessment cost.

- bilinear look-up on a 3601 x 3601 grid (one 1 arc-second SRTM tile): points/s;
- the same through NedTerrain (pymap3d ned2geodetic + look-up): points/s;
- GroundProximity.assess with a 100-point predicted path and the 4 escapes: µs per call,
  in a dive that breaches (escape search runs) and in level flight (no breach), over
  flat terrain and over the grid.

Run: python bench/bench_terrain.py   (writes bench/results/bench_terrain.json)
"""

from __future__ import annotations

import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from companion.terrain import (
    ESCAPE_NAMES,
    FlatTerrain,
    GeodeticGrid,
    GpwsParams,
    GroundProximity,
    NedTerrain,
    straight_line_path,
)

REPEATS = 7
ORIGIN = (46.5, 7.5, 2500.0)


def _stats(values: list[float]) -> dict[str, float]:
    v = np.asarray(values)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def bench_lookup(grid: GeodeticGrid, n: int, rng: np.random.Generator) -> dict[str, float]:
    lat = rng.uniform(46.0, 47.0, n)
    lon = rng.uniform(7.0, 8.0, n)
    rates = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        grid.height_msl_m(lat, lon)
        rates.append(n / (time.perf_counter() - t0))
    return _stats(rates)


def bench_ned(terrain: NedTerrain, n: int, rng: np.random.Generator) -> dict[str, float]:
    ned = rng.uniform([-20e3, -20e3, -1000.0], [20e3, 20e3, 1000.0], size=(n, 3))
    rates = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        terrain.clearance_m(ned)
        rates.append(n / (time.perf_counter() - t0))
    return _stats(rates)


def bench_assess(terrain: NedTerrain, dive: bool, calls: int = 100) -> dict[str, float]:
    params = GpwsParams()
    gp = GroundProximity(params)
    t = params.path_dt_s * np.arange(100)  # 100-point path, 0 .. 24.75 s
    V = 120.0
    gam = math.radians(-20.0) if dive else 0.0
    vel = np.array([V * math.cos(gam), 0.0, -V * math.sin(gam)])
    height = 600.0 if dive else 300.0  # dive: breach in ~13 s, escapes still open
    terr_h, _, _ = terrain.height_msl_m(np.zeros((1, 3)))
    pos = np.array([0.0, 0.0, ORIGIN[2] - terr_h[0] - height])
    path = straight_line_path(pos, vel, t)
    euler = np.array([0.0, gam, 0.0])
    acc = np.zeros(3)
    r = gp.assess(0, pos, vel, acc, euler, t, path, 1.0, terrain)
    per_call = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for k in range(calls):
            gp.assess(50_000 * k, pos, vel, acc, euler, t, path, 1.0, terrain)
        per_call.append((time.perf_counter() - t0) / calls * 1e6)
    out = _stats(per_call)
    out["escape_search_ran"] = r.time_to_breach_s is not None
    out["alert"] = r.alert.value
    return out


def main() -> None:
    rng = np.random.default_rng(0)
    side = 3601
    lat = np.linspace(46.0, 47.0, side)
    lon = np.linspace(7.0, 8.0, side)
    heights = (1500.0 + 800.0 * np.sin(lat[:, None] * 40.0) * np.cos(lon[None, :] * 30.0)
               ).astype(np.float32)
    grid = GeodeticGrid(lat, lon, heights)
    ned_grid = NedTerrain(grid, ORIGIN)
    ned_flat = NedTerrain(FlatTerrain(500.0), ORIGIN)

    results: dict[str, object] = {
        "machine": platform.platform(), "python": platform.python_version(),
        "numpy": np.__version__, "repeats": REPEATS, "escapes": len(ESCAPE_NAMES),
        "path_points": 100,
    }
    results["lookup_points_per_s"] = {str(n): bench_lookup(grid, n, rng)
                                      for n in (1_000, 100_000, 1_000_000)}
    results["ned_clearance_points_per_s"] = {str(n): bench_ned(ned_grid, n, rng)
                                             for n in (100, 10_000, 100_000)}
    results["assess_us_per_call"] = {
        "flat_dive": bench_assess(ned_flat, dive=True),
        "flat_level": bench_assess(ned_flat, dive=False),
        "grid_dive": bench_assess(ned_grid, dive=True),
        "grid_level": bench_assess(ned_grid, dive=False),
    }

    print("bilinear look-up, 3601 x 3601 grid (points/s, median [min, max])")
    for n, s in results["lookup_points_per_s"].items():
        print(f"  {int(n):>9d} points: {s['median']:12.3e}  [{s['min']:.3e}, {s['max']:.3e}]")
    print("NedTerrain.clearance_m through pymap3d (points/s)")
    for n, s in results["ned_clearance_points_per_s"].items():
        print(f"  {int(n):>9d} points: {s['median']:12.3e}  [{s['min']:.3e}, {s['max']:.3e}]")
    print("GroundProximity.assess, 100-point path, 4 escapes (µs per call)")
    for name, s in results["assess_us_per_call"].items():
        print(f"  {name:<11s}: {s['median']:8.0f}  [{s['min']:.0f}, {s['max']:.0f}]  "
              f"escape search: {s['escape_search_ran']}, alert: {s['alert']}")

    out = Path(__file__).parent / "results" / "bench_terrain.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
