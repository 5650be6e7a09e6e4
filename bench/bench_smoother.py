"""Microseconds per 200 Hz IMU sample for the signal smoother (all six channels).

Measures, as the median (and min/max) of repeats:
- ``SensorSmoother.step``: the live path, 3 accelerometers (m = 2) + 3 gyros (m = 3);
- ``SensorSmoother.smooth``: the batch (replay) path over a long array, per sample;
- ``FixedLagSmoother.step`` with 3 channels, m = 3;
- the cost of the copy each step returns (the alternative is a view of a buffer);
- reference: a plain numpy 6-channel filter update x = Phi x + K (y - C Phi x)
  written the obvious way (allocating temporaries), in the same run, as a ratio;
- filterpy's FixedLagSmoother (one channel, m = 3, same lag) for comparison: its
  history grows, so it is timed over a short run only.

Run: python bench/bench_smoother.py  ->  bench/results/bench_smoother.json
"""

from __future__ import annotations

import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np
from filterpy.kalman import FixedLagSmoother as FilterpyFLS

from companion.estimation import FixedLagSmoother, SensorSmoother
from companion.estimation.chain_model import transition_matrix
from companion.params import SmootherParams

REPEATS = 7
STEPS = 20_000
BATCH_N = 120_000  # 10 min at 200 Hz
PARAMS = SmootherParams(accel_q=2.0e5, gyro_q=1.85e5)


def _timed(fn, n: int) -> float:
    t0 = time.perf_counter()
    fn()
    return (time.perf_counter() - t0) / n * 1e6


def _stats(samples: list[float]) -> dict[str, float]:
    return {"median_us": statistics.median(samples), "min_us": min(samples),
            "max_us": max(samples)}


def main() -> dict:
    rng = np.random.default_rng(0)
    acc = rng.normal(0, PARAMS.accel_noise_mps2, (STEPS, 3)) + np.array([0.0, 0.0, -9.81])
    gyr = rng.normal(0, PARAMS.gyro_noise_radps, (STEPS, 3))
    acc_rows = list(acc)
    gyr_rows = list(gyr)
    ss = SensorSmoother(PARAMS)

    def run_sensor() -> None:
        step = ss.step
        for a, g in zip(acc_rows, gyr_rows, strict=True):
            step(a, g)

    fls = FixedLagSmoother(3, 1.0 / PARAMS.imu_rate_hz, PARAMS.gyro_q, PARAMS.gyro_noise_radps,
                           n_channels=3, lag=ss.lag)

    def run_fls() -> None:
        step = fls.step
        for g in gyr_rows:
            step(g)

    big_a = rng.normal(0, PARAMS.accel_noise_mps2, (BATCH_N, 3)) + np.array([0.0, 0.0, -9.81])
    big_g = rng.normal(0, PARAMS.gyro_noise_radps, (BATCH_N, 3))

    # Reference: the naive 6-channel update (m = 3 for all), allocating as it goes.
    PhiT = transition_matrix(3, 1.0 / PARAMS.imu_rate_hz).T.copy()
    K = np.tile(ss.gyro_model.K, (6, 1))
    y6 = list(np.concatenate([acc, gyr], axis=1))

    def run_reference() -> None:
        x = np.zeros((6, 4))
        for y in y6:
            pred = x @ PhiT
            x = pred + (y - pred[:, 0])[:, None] * K

    buf = np.zeros((6, 4))

    def run_copy() -> None:
        for _ in range(STEPS):
            buf.copy()

    fp_steps = 2000
    fp = FilterpyFLS(dim_x=4, dim_z=1, N=ss.lag)
    fp.F = transition_matrix(3, 1.0 / PARAMS.imu_rate_hz)
    fp.H = np.array([[1.0, 0.0, 0.0, 0.0]])
    fp.Q = ss.gyro_model.Q
    fp.R = np.array([[ss.gyro_model.R]])
    fp.P = ss.gyro_model.P.copy()

    def run_filterpy() -> None:
        for g in gyr[:fp_steps, 0]:
            fp.smooth(np.array([g]))

    results: dict[str, list[float]] = {k: [] for k in
                                       ("sensor_step", "sensor_batch", "fls3_step",
                                        "copy", "reference", "filterpy_1ch")}
    for _ in range(REPEATS):
        ss.reset()
        results["sensor_step"].append(_timed(run_sensor, STEPS))
        ss.reset()
        results["sensor_batch"].append(_timed(lambda: ss.smooth(big_a, big_g), BATCH_N))
        fls.reset()
        results["fls3_step"].append(_timed(run_fls, STEPS))
        results["copy"].append(_timed(run_copy, STEPS))
        results["reference"].append(_timed(run_reference, STEPS))
    for _ in range(3):
        fp.__init__(dim_x=4, dim_z=1, N=ss.lag)
        fp.F = transition_matrix(3, 1.0 / PARAMS.imu_rate_hz)
        fp.H = np.array([[1.0, 0.0, 0.0, 0.0]])
        fp.Q = ss.gyro_model.Q
        fp.R = np.array([[ss.gyro_model.R]])
        results["filterpy_1ch"].append(_timed(run_filterpy, fp_steps))

    stats = {k: _stats(v) for k, v in results.items()}
    ref = stats["reference"]["median_us"]
    # Ratios from each repeat's own pair (same run, same conditions), then the median.
    ratios = {
        "sensor_step_over_reference": statistics.median(
            a / b for a, b in zip(results["sensor_step"], results["reference"], strict=True)),
        "sensor_batch_over_sensor_step": statistics.median(
            a / b for a, b in zip(results["sensor_batch"], results["sensor_step"], strict=True)),
        "copy_over_sensor_step": statistics.median(
            a / b for a, b in zip(results["copy"], results["sensor_step"], strict=True)),
    }
    out = {
        "what": "microseconds per 200 Hz sample; median/min/max of repeats",
        "repeats": REPEATS, "steps": STEPS, "batch_samples": BATCH_N,
        "lag": ss.lag, "accel_order": PARAMS.accel_order, "gyro_order": PARAMS.gyro_order,
        "python": platform.python_version(), "numpy": np.__version__,
        "machine": platform.machine(),
        "results": stats, "ratios": ratios,
        "budget_note": "200 Hz: 5000 us per sample; 5 % of one core = 250 us per sample",
    }
    print(f"lag L = {ss.lag}, {REPEATS} repeats")
    print(f"{'path':34s} {'median us':>10s} {'min':>8s} {'max':>8s}")
    labels = {
        "sensor_step": "SensorSmoother.step (6 ch)",
        "sensor_batch": "SensorSmoother.smooth per sample",
        "fls3_step": "FixedLagSmoother.step (3 ch, m=3)",
        "copy": "copy of the (6, 4) result",
        "reference": "naive numpy 6-ch filter update",
        "filterpy_1ch": "filterpy FixedLagSmoother (1 ch)",
    }
    for k, label in labels.items():
        s = stats[k]
        print(f"{label:34s} {s['median_us']:10.2f} {s['min_us']:8.2f} {s['max_us']:8.2f}")
    for k, v in ratios.items():
        print(f"{k:34s} {v:10.3f}")
    print(f"(reference median {ref:.2f} us)")
    path = Path(__file__).resolve().parent / "results" / "bench_smoother.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")
    return out


if __name__ == "__main__":
    main()
