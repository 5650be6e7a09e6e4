"""Cost of the core: one prediction (5 horizons + cones) and Pipeline.push_imu at 200 Hz in,
20 Hz out, with the share of one core it implies.

Stream: the exact steady climbing turn of tests/test_pipeline_flight.py (3 m IMU offset,
attitude and position at 50 Hz) with the paper's sensor noise added, 20 s of IMU time.
Measured, each the median of REPEATS runs (spread min..max), in this one process:
- predict_us: one Prediction from a settled smoother state (Pipeline._predict: state
  interpolation, Eqs. 9-11, Frenet, helix, series, blend, Eq. 7, body view, baselines,
  cones), per intrinsics mode;
- push_imu_us: push_imu averaged over every IMU sample of the stream (19 of 20 only step
  the smoother; one in 10 emits a Prediction), and all_calls_us: the same plus the
  push_attitude / push_position calls, per IMU sample;
- core_share: all_calls_us * 200 Hz / 1e6 (target < 5 % of one core);
- with ground proximity (Pipeline(params, terrain), flat terrain, default GpwsParams: the
  blend on the 0..30 s path grid every 0.25 s plus GroundProximity.assess each output):
  "gyro+gpws_clear", the same climbing turn 1000 m above the terrain (no breach on the
  path: no escape search), and "gyro+gpws_threat", the turn descending at 10 m/s 200 m
  above the terrain (the path breaches the buffer about 17 s out: the escape search, the
  worst case; it runs every gpws.escape_interval_s = 0.25 s, every 5th output, and is
  carried forward between, so predict_us, which repeats one state, measures mostly the
  carried case and push_imu_us the real mix);
- for reference: SensorSmoother.step alone, the cones alone, np.cross on two 3-vectors.
Writes bench/results/bench_predict.json.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent / "tests"))

from test_pipeline_flight import SteadyTurn, samples  # noqa: E402

from companion.estimation import SensorSmoother  # noqa: E402
from companion.params import PipelineParams, PredictionParams, SmootherParams  # noqa: E402
from companion.pipeline import Pipeline  # noqa: E402
from companion.prediction.cones import cone_edges  # noqa: E402
from companion.samples import ImuSample  # noqa: E402
from companion.terrain import FlatTerrain, NedTerrain  # noqa: E402

REPEATS = 7
DURATION_S = 20.0


ORIGIN = (47.25, 8.5, 500.0)
MODES = ("gyro", "paper", "gyro+gpws_clear", "gyro+gpws_threat")


def _turn(mode: str) -> SteadyTurn:
    if mode == "gyro+gpws_threat":
        return SteadyTurn(climb_mps=-10.0, pos0_ned_m=(100.0, -50.0, -200.0))
    return SteadyTurn()


def _terrain(mode: str) -> NedTerrain | None:
    if "gpws" not in mode:
        return None
    return NedTerrain(FlatTerrain(ORIGIN[2])).with_origin(*ORIGIN)


def _stream(turn: SteadyTurn) -> list:
    rng = np.random.default_rng(0)
    out = []
    for kind, s in samples(turn, 60.0, DURATION_S):
        if kind == "imu":
            s = ImuSample(s.time_us, s.accel_body_mps2 + rng.normal(0, 0.0981, 3),
                          s.gyro_body_radps + rng.normal(0, 0.001745, 3))
        out.append((kind, s))
    return out


def _params(mode: str) -> PipelineParams:
    return PipelineParams(imu_offset_body_m=SteadyTurn().imu_offset_body_m,
                          prediction=PredictionParams(intrinsics=mode.split("+")[0]))


def _stats(xs: list[float]) -> dict[str, float]:
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs)}


def bench_stream(stream: list, mode: str) -> tuple[float, float, int]:
    """(µs per push_imu, µs per IMU sample for all calls, outputs) over the whole stream."""
    imu = [s for k, s in stream if k == "imu"]
    p = Pipeline(_params(mode), _terrain(mode))
    push_imu, push_att, push_pos = p.push_imu, p.push_attitude, p.push_position
    n_out = 0
    t_imu = 0.0
    t_start = time.perf_counter()
    for kind, s in stream:
        if kind == "imu":
            t = time.perf_counter()
            r = push_imu(s)
            t_imu += time.perf_counter() - t
            n_out += r is not None
        elif kind == "att":
            push_att(s)
        else:
            push_pos(s)
    total = time.perf_counter() - t_start
    return 1e6 * t_imu / len(imu), 1e6 * total / len(imu), n_out


def bench_predict(stream: list, mode: str, n: int = 400) -> float:
    """µs per Prediction from a settled state (the tick's work without the smoother step)."""
    p = Pipeline(_params(mode), _terrain(mode))
    last = None
    for kind, s in stream[: len(stream) // 4]:
        if kind == "imu":
            last = s
            p.push_imu(s)
        elif kind == "att":
            p.push_attitude(s)
        else:
            p.push_position(s)
    sm = p._smoother
    sm.update(last.accel_body_mps2, last.gyro_body_radps)
    # what _tick hands _predict (the estimate's rows; arrays in a tree from before them)
    est = sm.estimate_rows() if hasattr(sm, "estimate_rows") else sm.estimate()
    t_us = int(last.time_us) + 5000
    t0_us = t_us - p.lag_samples * 5000
    pred = p._predict(t0_us, t_us, est)
    assert pred.status.value == "ok", pred.status
    t = time.perf_counter()
    for _ in range(n):
        p._predict(t0_us, t_us, est)
    return 1e6 * (time.perf_counter() - t) / n


def bench_smoother(n: int = 4000) -> float:
    ss = SensorSmoother(SmootherParams())
    rng = np.random.default_rng(1)
    a = rng.normal(0, 1, (n, 3))
    g = rng.normal(0, 0.01, (n, 3))
    t = time.perf_counter()
    for i in range(n):
        ss.step(a[i], g[i])
    return 1e6 * (time.perf_counter() - t) / n


def bench_cones(n: int = 2000) -> float:
    pos, vel, acc = np.zeros(3), np.array([120.0, 10.0, -5.0]), np.array([1.0, 20.0, -3.0])
    h = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    t = time.perf_counter()
    for _ in range(n):
        cone_edges(pos, vel, acc, h, (1.0, 2.0), 4.0)
    return 1e6 * (time.perf_counter() - t) / n


def bench_np_cross(n: int = 20000) -> float:
    a, b = np.array([1.0, 2.0, 3.0]), np.array([0.3, -0.2, 0.1])
    t = time.perf_counter()
    for _ in range(n):
        np.cross(a, b)
    return 1e6 * (time.perf_counter() - t) / n


def main() -> int:
    streams = {mode: _stream(_turn(mode)) for mode in MODES}
    results: dict = {"stream": {"imu_rate_hz": 200.0, "output_rate_hz": 20.0,
                                "state_rate_hz": 50.0, "duration_s": DURATION_S,
                                "horizons": 5, "cones": "2 steps x 4 edges"},
                     "repeats": REPEATS}
    for mode in MODES:
        stream = streams[mode]
        runs = [bench_stream(stream, mode) for _ in range(REPEATS)]
        preds = [bench_predict(stream, mode) for _ in range(REPEATS)]
        push = _stats([r[0] for r in runs])
        allc = _stats([r[1] for r in runs])
        results[mode] = {
            "predict_us": _stats(preds),
            "push_imu_us": push,
            "all_calls_us_per_imu_sample": allc,
            "core_share": allc["median"] * 200.0 / 1e6,
            "outputs": runs[0][2],
        }
    results["smoother_step_us"] = _stats([bench_smoother() for _ in range(REPEATS)])
    results["cones_us"] = _stats([bench_cones() for _ in range(REPEATS)])
    results["np_cross_3vec_us"] = _stats([bench_np_cross() for _ in range(REPEATS)])
    results["predict_over_smoother_ratio"] = (results["gyro"]["predict_us"]["median"]
                                              / results["smoother_step_us"]["median"])
    results["gpws_predict_over_predict_ratio"] = (
        results["gyro+gpws_threat"]["predict_us"]["median"]
        / results["gyro"]["predict_us"]["median"])
    print(f"{'quantity':52s} {'median':>9s} {'min':>9s} {'max':>9s}")
    for mode in MODES:
        for key in ("predict_us", "push_imu_us", "all_calls_us_per_imu_sample"):
            st = results[mode][key]
            print(f"{mode + ' ' + key:52s} {st['median']:9.1f} {st['min']:9.1f} {st['max']:9.1f}")
        print(f"{mode + ' core share at 200 Hz in / 20 Hz out':52s} "
              f"{100 * results[mode]['core_share']:8.2f}%")
    for key in ("smoother_step_us", "cones_us", "np_cross_3vec_us"):
        st = results[key]
        print(f"{key:52s} {st['median']:9.1f} {st['min']:9.1f} {st['max']:9.1f}")
    out = ROOT / "results" / "bench_predict.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
