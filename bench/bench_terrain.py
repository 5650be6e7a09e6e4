"""Terrain look-up throughput and ground-proximity assessment cost.

- bilinear look-up on a 3601 x 3601 grid (one 1 arc-second SRTM tile): points/s;
- the same through NedTerrain (pymap3d ned2geodetic + look-up): points/s;
- GroundProximity.assess with a 100-point predicted path and the 4 escapes: µs per call,
  in a dive that breaches (escape search runs) and in level flight (no breach), over
  flat terrain and over the grid;
- GroundProximity.assess over a sequence of 20 Hz states of a descending turn (clear
  terrain first, then a threat with the escape search every escape_interval_s), over
  flat terrain and over the grid: µs per call, mean and median, for the clear and the
  threat calls. With ``--reference DIR`` (a tree holding an earlier
  ``companion/terrain``, e.g. a checkout before a change) the earlier code runs the same
  sequence in the same process, alternating with the current one, and every result
  field is compared: the speed-up and the largest difference are printed.

Run: python bench/bench_terrain.py [--reference DIR]   (writes bench/results/bench_terrain.json)
"""

from __future__ import annotations

import argparse
import atexit
import importlib
import json
import math
import platform
import re
import shutil
import sys
import tempfile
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
SEQ_RATE_HZ = 20.0
SEQ_CALLS = 600  # 30 s of 20 Hz outputs


def _stats(values: list[float]) -> dict[str, float]:
    v = np.asarray(values)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def _copy_grid(mod, grid: GeodeticGrid):
    """``grid`` as a GeodeticGrid of module ``mod`` (same samples, same steps)."""
    if mod.GeodeticGrid is GeodeticGrid:
        return grid
    g = mod.GeodeticGrid(grid.lat_deg, grid.lon_deg, grid.height_grid_msl_m)
    g.lat0_deg, g.lon0_deg, g.dlat_deg, g.dlon_deg = (grid.lat0_deg, grid.lon0_deg,
                                                      grid.dlat_deg, grid.dlon_deg)
    return g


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


def load_reference(tree: Path):
    """The ``companion.terrain`` package of an earlier tree, imported as ``_ref_terrain``
    (its own modules, the current ``companion.samples``)."""
    src = tree / "companion" / "terrain"
    if not (src / "gpws.py").is_file():
        raise SystemExit(f"--reference: no companion/terrain/gpws.py under {tree}")
    tmp = Path(tempfile.mkdtemp(prefix="bench_terrain_ref_"))
    atexit.register(shutil.rmtree, tmp, True)
    dst = tmp / "_ref_terrain"
    dst.mkdir()
    for f in src.glob("*.py"):
        (dst / f.name).write_text(re.sub(r"\bcompanion\.terrain\b", "_ref_terrain",
                                         f.read_text()))
    sys.path.insert(0, str(tmp))
    return importlib.import_module("_ref_terrain")


def turn_sequence(t_grid: np.ndarray, height0_m: float, terrain_h_m: float
                  ) -> list[tuple]:
    """(t_us, pos, vel, acc, euler, path_t_s, path_ned_m, kw) of SEQ_CALLS 20 Hz states
    of a steady descending turn (120 m/s, 3 deg/s, 6 deg down), each with its exact
    helix as the predicted path, from ``height0_m`` above the terrain under the start:
    clear terrain at first, then a breach ahead."""
    V, rate, gam = 120.0, math.radians(3.0), math.radians(-6.0)
    vh, vd = V * math.cos(gam), -V * math.sin(gam)
    R = vh / rate
    bank = math.atan(vh * rate / 9.80665)
    d0 = ORIGIN[2] - terrain_h_m - height0_m
    out = []
    for k in range(SEQ_CALLS):
        t0 = k / SEQ_RATE_HZ
        tt = t0 + t_grid
        chi = rate * tt
        path = np.column_stack([R * np.sin(chi), R * (1.0 - np.cos(chi)), d0 + vd * tt])
        c = chi[0]
        vel = np.array([vh * math.cos(c), vh * math.sin(c), vd])
        acc = np.array([-vh * rate * math.sin(c), vh * rate * math.cos(c), 0.0])
        euler = np.array([bank, gam, c])
        out.append((round(t0 * 1e6), path[0].copy(), vel, acc, euler, t_grid, path, 1.0))
    return out


def _fields(r) -> dict:
    return {k: (getattr(r, k).value if hasattr(getattr(r, k), "value") else getattr(r, k))
            for k in r.__slots__}


def _max_diff(a: list[dict], b: list[dict]) -> tuple[int, float]:
    """(number of differing non-float fields, largest float difference)."""
    bad, worst = 0, 0.0
    for x, y in zip(a, b, strict=True):
        for k, u in x.items():
            v = y[k]
            if isinstance(u, float) and isinstance(v, float):
                if not (u == v or (math.isnan(u) and math.isnan(v))):
                    worst = max(worst, abs(u - v))
            elif u != v:
                bad += 1
    return bad, worst


def bench_sequence(mods: dict[str, object], terrains: dict[str, object], seq: list[tuple]
                   ) -> dict[str, object]:
    """Per-call µs of each module's GroundProximity.assess over ``seq`` (fresh monitor
    per repeat, modules alternating), split into clear and threat calls."""
    times: dict[str, list[np.ndarray]] = {m: [] for m in mods}
    results: dict[str, list[dict]] = {}
    pc = time.perf_counter
    for _ in range(REPEATS):
        for name, mod in mods.items():
            gp = mod.GroundProximity(mod.GpwsParams())
            terr = terrains[name]
            ts, rs = [], []
            for args in seq:
                t0 = pc()
                r = gp.assess(*args, terr)
                ts.append(pc() - t0)
                rs.append(r)
            times[name].append(np.array(ts) * 1e6)
            results.setdefault(name, [_fields(r) for r in rs])
    threat = np.array([r["time_to_breach_s"] is not None for r in results["current"]])
    out: dict[str, object] = {"calls": len(seq), "threat_calls": int(threat.sum())}
    for name in mods:
        for label, m in (("clear", ~threat), ("threat", threat)):
            if m.any():
                out[f"{name}_{label}_mean_us"] = float(np.median([t[m].mean()
                                                                  for t in times[name]]))
                out[f"{name}_{label}_median_us"] = float(np.median([np.median(t[m])
                                                                    for t in times[name]]))
    if "reference" in mods:
        bad, worst = _max_diff(results["reference"], results["current"])
        out["differing_fields"] = bad
        out["max_abs_float_diff"] = worst
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", type=Path, default=None, metavar="DIR",
                    help="tree with an earlier companion/terrain to compare against")
    args = ap.parse_args()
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

    import companion.terrain as current

    mods: dict[str, object] = {"current": current}
    if args.reference is not None:
        mods["reference"] = load_reference(args.reference)
    t_grid = current.path_time_grid(GpwsParams())
    seqs = {}
    for tname, model_of, height0_m in (("flat", lambda m: m.FlatTerrain(500.0), 500.0),
                                       ("grid", lambda m: _copy_grid(m, grid), 900.0)):
        terrains = {n: m.NedTerrain(model_of(m), ORIGIN) for n, m in mods.items()}
        h, _, _ = terrains["current"].height_msl_m(np.zeros((1, 3)))
        seq = turn_sequence(t_grid, height0_m, float(h[0]))
        seqs[f"turn_{tname}"] = bench_sequence(mods, terrains, seq)
    results["assess_turn_sequence"] = seqs
    results["reference"] = str(args.reference) if args.reference is not None else None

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

    print(f"GroundProximity.assess over a descending turn, {SEQ_CALLS} calls at "
          f"{SEQ_RATE_HZ:g} Hz (µs per call, median of {REPEATS} repeats)")
    for name, s in seqs.items():
        line = f"  {name:<11s}: {s['threat_calls']} threat calls;"
        for label in ("clear", "threat"):
            if f"current_{label}_mean_us" not in s:
                continue
            line += f"  {label} mean {s[f'current_{label}_mean_us']:6.1f} " \
                    f"median {s[f'current_{label}_median_us']:6.1f}"
            if "reference" in mods:
                ref_mean = s[f"reference_{label}_mean_us"]
                line += f" (reference {ref_mean:6.1f}: " \
                        f"{ref_mean / s[f'current_{label}_mean_us']:.2f}x)"
        print(line)
        if "reference" in mods:
            print(f"  {'':<11s}  vs reference: {s['differing_fields']} differing fields, "
                  f"largest float difference {s['max_abs_float_diff']:.3g}")

    out = Path(__file__).parent / "results" / "bench_terrain.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
