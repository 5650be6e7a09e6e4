"""Simulation wall time of a 30 s maneuver (JSBSim F-16, 25 s settling + 30 s record).

Split into:
- flight: JSBSim stepping plus the closed-loop controller at the sim rate (800 Hz);
- jsbsim_bare: JSBSim alone for the same number of steps (no controller, no logging);
- derive: frames, differentiation and downsampling of the logged state;
- write: truth columns, IMU model, MAVLink encoding, tlog and truth CSV files.

Run: python bench/bench_simulate.py   (writes bench/results/bench_simulate.json)
"""

from __future__ import annotations

import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from sitl_replay.flight import _make_fdm
from sitl_replay.simulate import SimOptions, simulate

REPEATS = 5
MANEUVERS = ("A", "C")


def _stats(values: list[float]) -> dict[str, float]:
    v = np.asarray(values)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def bench_maneuver(name: str, out: Path) -> dict:
    total, flight, derive, write = [], [], [], []
    for i in range(REPEATS):
        t0 = time.perf_counter()
        res = simulate(name, out, SimOptions(seed=i))
        t = time.perf_counter() - t0
        total.append(t)
        flight.append(res.jsbsim_s)
        write.append(res.write_s)
        derive.append(t - res.jsbsim_s - res.write_s)
    steps = round((res.maneuver.settle_s + res.maneuver.duration_s) * 800.0)
    return {"total_s": _stats(total), "flight_s": _stats(flight), "derive_s": _stats(derive),
            "write_s": _stats(write), "sim_steps": steps,
            "tlog_bytes": res.tlog_path.stat().st_size,
            "truth_bytes": res.truth_path.stat().st_size}


def bench_bare_jsbsim(steps: int) -> dict[str, float]:
    times = []
    for _ in range(REPEATS):
        fdm = _make_fdm("f16", 1.0 / 800.0)
        fdm["ic/h-sl-ft"] = 3280.0
        fdm["ic/vt-fps"] = 400.0
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        t0 = time.perf_counter()
        for _ in range(steps):
            fdm.run()
        times.append(time.perf_counter() - t0)
    return _stats(times)


def main() -> None:
    results: dict = {"platform": platform.platform(), "python": platform.python_version(),
                     "repeats": REPEATS, "sim_rate_hz": 800.0, "record_s": 30.0,
                     "settle_s": 25.0, "maneuvers": {}}
    with tempfile.TemporaryDirectory() as d:
        for name in MANEUVERS:
            results["maneuvers"][name] = bench_maneuver(name, Path(d))
    steps = results["maneuvers"]["A"]["sim_steps"]
    results["jsbsim_bare_s"] = bench_bare_jsbsim(steps)
    print(f"simulate, median of {REPEATS} (min-max), 25 s settle + 30 s record at 800 Hz:")
    print(f"{'maneuver':>9} {'total s':>16} {'flight s':>16} {'derive s':>16} {'write s':>16}")
    for name, r in results["maneuvers"].items():
        cells = [f"{r[k]['median']:.3f} ({r[k]['min']:.2f}-{r[k]['max']:.2f})"
                 for k in ("total_s", "flight_s", "derive_s", "write_s")]
        print(f"{name:>9} " + " ".join(f"{c:>16}" for c in cells))
    bare = results["jsbsim_bare_s"]
    fl = results["maneuvers"]["A"]["flight_s"]["median"]
    results["flight_over_bare_ratio"] = fl / bare["median"]
    print(f"JSBSim alone, {steps} steps: {bare['median']:.3f} s "
          f"(controller + logging make the flight {fl / bare['median']:.2f} x that)")
    out = Path(__file__).parent / "results" / "bench_simulate.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
