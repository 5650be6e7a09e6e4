"""Before/after of the core's optimisations, measured in the same run.

``--before DIR`` is a directory holding a copy of the ``companion`` package as it was
before (the tree under test is this checkout). Each repeat runs, interleaved, one child
process per tree (``PYTHONPATH=DIR`` for the old one) that measures:

- predict_us: one Prediction from a settled state (bench_predict.bench_predict), per mode
  ("gyro", "paper", "gyro+gpws_clear", "gyro+gpws_threat");
- push_imu_us: Pipeline.push_imu per IMU sample over the 20 s stream (bench_predict);
- replay_s: ``replay_file`` over the 60 s synthetic turn (bench_daemon's tlog), with and
  without ground proximity (best of 2 inside the child);
- output_step_us: engine.handle of the IMU frame that emits, to its trajectory packet
  (in-process, no sockets; p50 and p99), busy and after a 4 ms sleep before each IMU
  frame (the idle between 200 Hz samples live);
- send_us: the same with ``Engine(send=...)`` as live: handle() of the IMU frame that
  emits, to the trajectory packet handed to send() (before the ground-proximity check).

Medians over ``--repeat`` children per tree, ratio before/after. Writes
bench/results/bench_ab.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r'''
import json, sys, time
sys.path.insert(0, sys.argv[1] + "/bench")
sys.path.insert(0, sys.argv[1] + "/tests")
from pathlib import Path
import bench_predict as bp
from companion.service.config import load_config
from companion.service.replay import replay_file
from companion.link.decode import FrameCounters, iter_tlog, MSG_HIGHRES_IMU
from companion.service.engine import Engine
import companion
out = {"companion": str(Path(companion.__file__).parent)}
for mode in bp.MODES:
    stream = bp._stream(bp._turn(mode))
    out["predict_us " + mode] = bp.bench_predict(stream, mode)
    out["push_imu_us " + mode] = bp.bench_stream(stream, mode)[0]
tlog, cfg_path = Path(sys.argv[2]), sys.argv[3]
for name, ov in (("gpws", None), ("no_gpws", {"gpws": {"enabled": False}})):
    cfg = load_config(cfg_path, overrides=ov)
    ts = []
    for _ in range(2):
        t = time.perf_counter()
        replay_file(tlog, cfg, sys.argv[4])
        ts.append(time.perf_counter() - t)
    out["replay_s " + name] = min(ts)
cfg = load_config(cfg_path)
data = tlog.read_bytes()
for idle in (0.0, 0.004):
    eng = Engine(cfg)
    lat = []
    frames = list(iter_tlog(data, FrameCounters()))[: 18061 // 3]
    for stamp, frame in frames:
        if idle and frame.msgid == MSG_HIGHRES_IMU:
            time.sleep(idle)
        t = time.perf_counter()
        eng.handle(frame, stamp)
        if eng.out:
            eng.drain()
            lat.append(time.perf_counter() - t)
    lat.sort()
    key = "busy" if idle == 0 else "after_4ms_idle"
    out["output_step_us p50 " + key] = 1e6 * lat[len(lat) // 2]
    out["output_step_us p99 " + key] = 1e6 * lat[int(0.99 * len(lat))]
for idle in (0.0, 0.004):  # live: handle() sends the trajectory before the GPWS check
    first = []
    def send(pkt):
        if not first:
            first.append(time.perf_counter())
    eng = Engine(cfg, send=send)
    lat = []
    for stamp, frame in frames:
        if idle and frame.msgid == MSG_HIGHRES_IMU:
            time.sleep(idle)
        first.clear()
        t = time.perf_counter()
        eng.handle(frame, stamp)
        if first:
            lat.append(first[0] - t)
        eng.drain()
    lat.sort()
    key = "busy" if idle == 0 else "after_4ms_idle"
    out["send_us p50 " + key] = 1e6 * lat[len(lat) // 2]
    out["send_us p99 " + key] = 1e6 * lat[int(0.99 * len(lat))]
print(json.dumps(out))
'''


def run_child(tree: Path | None, tlog: Path, config: Path, tmp: Path) -> dict:
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    # cwd: not this checkout, or "" on sys.path would import its companion for both trees
    r = subprocess.run([sys.executable, "-c", CHILD, str(ROOT), str(tlog), str(config),
                        str(tmp / "p.jsonl")], capture_output=True, text=True, env=env,
                       check=True, cwd=tmp)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    where = Path(out.pop("companion")).resolve()
    expected = (tree or ROOT).resolve() / "companion"
    if where != expected:
        raise RuntimeError(f"child imported {where}, expected {expected}")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, required=True,
                    help="directory with the old companion package")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "f16.yaml")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "bench_ab.json")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "tests"))
    from test_link_synth import write_turn_tlog

    runs: dict[str, list[dict]] = {"before": [], "after": []}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        tlog = tmp / "turn60.tlog"
        write_turn_tlog(tlog, duration_s=60.0, seed=1)
        for i in range(args.repeat):
            for name, tree in (("before", args.before), ("after", None)):
                runs[name].append(run_child(tree, tlog, args.config, tmp))
                print(f"repeat {i + 1}/{args.repeat} {name} done", flush=True)
    keys = list(runs["after"][0])
    result: dict = {"repeat": args.repeat, "load_avg_at_end": os.getloadavg(), "quantities": {}}
    print(f"{'quantity':44s} {'before':>10s} {'after':>10s} {'ratio':>7s}")
    for k in keys:
        b = [r[k] for r in runs["before"]]
        a = [r[k] for r in runs["after"]]
        mb, ma = statistics.median(b), statistics.median(a)
        result["quantities"][k] = {"before": {"median": mb, "min": min(b), "max": max(b)},
                                   "after": {"median": ma, "min": min(a), "max": max(a)},
                                   "before_over_after": mb / ma}
        print(f"{k:44s} {mb:10.3f} {ma:10.3f} {mb / ma:7.2f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
