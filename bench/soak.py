"""Soak: ``companion run`` over an hour of simulated flight, sent over UDP at high speed.

The stream: 12 segments of 5 min (steady turns at 14.5, -8, 3 deg/s and straight flight,
tests/test_link_synth.py), boot time increasing throughout: 3600 s of 200 Hz HIGHRES_IMU
plus 50 Hz ATTITUDE / LOCAL_POSITION_NED. ``sitl-replay send`` plays it at ``--speed``
(default 50x: ~72 s). Every second the daemon's RSS and CPU time are sampled (psutil);
the daemon's counters come from its sd_notify STATUS and its log. RSS growth is the
slope of a least-squares line through the samples after the first 10 % (warm-up).
Writes bench/results/soak.json.

    python bench/soak.py [--speed 50] [--minutes 60]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from robust_helpers import DaemonProc, free_port, write_config  # noqa: E402
from test_link_synth import SteadyTurn, write_turn_tlog  # noqa: E402

RESULTS = ROOT / "bench" / "results" / "soak.json"
SEGMENT_S = 300.0
TURNS_DPS = (14.5, -8.0, 3.0, 0.0)


def make_stream(path: Path, minutes: float) -> int:
    """Concatenated segments; returns the number of packets."""
    n_seg = max(1, round(minutes * 60 / SEGMENT_S))
    seg_s = minutes * 60 / n_seg
    n = 0
    with path.open("wb") as out, tempfile.TemporaryDirectory() as tmp:
        for k in range(n_seg):
            turn = SteadyTurn(turn_rate_radps=math.radians(TURNS_DPS[k % len(TURNS_DPS)]),
                              start_us=60_000_000 + round(k * seg_s * 1e6))
            seg = Path(tmp) / f"seg{k}.tlog"
            write_turn_tlog(seg, duration_s=seg_s, turn=turn, seed=k + 1)
            data = seg.read_bytes()
            out.write(data)
            n += _count(data)
            seg.unlink()
    return n


def _count(data: bytes) -> int:
    i = n = 0
    while i < len(data):
        i += 8 + 12 + data[i + 9] + (13 if data[i + 10] & 1 else 0)
        n += 1
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speed", type=float, default=50.0)
    ap.add_argument("--minutes", type=float, default=60.0, help="minutes of flight")
    ap.add_argument("--sample-s", type=float, default=1.0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="soak-"))
    t_gen = time.perf_counter()
    tlog = tmp / "soak.tlog"
    packets = make_stream(tlog, args.minutes)
    gen_s = time.perf_counter() - t_gen
    print(f"stream: {packets} packets, {tlog.stat().st_size / 1e6:.0f} MB, "
          f"made in {gen_s:.0f} s", file=sys.stderr)
    port = free_port()
    cfg = write_config(tmp / "soak.yaml", link={"status_interval_s": 10.0},
                       output={"rotate_mib": 20, "rotate_keep": 2, "flush_interval_s": 1.0})
    d = DaemonProc(tmp, cfg, f"udpin:127.0.0.1:{port}", tmp / "pred.jsonl")
    samples: list[tuple[float, float, float]] = []  # (wall s, RSS MiB, CPU s)
    stop = threading.Event()
    proc = psutil.Process(d.proc.pid)
    try:
        if not d.wait_for(d.ready, 30):
            print("\n".join(d.stderr[-20:]), file=sys.stderr)
            return 1
        t0 = time.monotonic()

        def sample() -> None:
            while not stop.is_set():
                try:
                    ct = proc.cpu_times()
                    samples.append((time.monotonic() - t0, proc.memory_info().rss / 2**20,
                                    ct.user + ct.system))
                except psutil.Error:
                    return
                stop.wait(args.sample_s)

        th = threading.Thread(target=sample, daemon=True)
        th.start()
        send = subprocess.run(
            [sys.executable, "-m", "sitl_replay.cli", "send", str(tlog), "--link",
             f"udpout:127.0.0.1:{port}", "--speed", str(args.speed), "--no-progress",
             "--linger-s", "1.0"], capture_output=True, text=True)
        send_wall = time.monotonic() - t0
        time.sleep(2.5)  # one more STATUS
        stop.set()
        th.join(5)
        statuses = d.statuses()
        os.kill(d.proc.pid, signal.SIGTERM)
        rc = d.proc.wait(15)
    finally:
        stop.set()
        d.stop()
    t = np.array([s[0] for s in samples])
    rss = np.array([s[1] for s in samples])
    cpu = np.array([s[2] for s in samples])
    warm = t >= 0.1 * t[-1]
    slope_mib_per_s = float(np.polyfit(t[warm], rss[warm], 1)[0]) if warm.sum() > 2 else 0.0
    flight_s = args.minutes * 60
    last_status = statuses[-1] if statuses else ""
    stopping = next((line for line in reversed(d.stderr) if "stopping:" in line), "")
    rejected = next((line for line in reversed(d.stderr)
                     if " dropped messages by reason: " in line), "")
    reset_lines = [line.split("reset: ", 1)[1] for line in d.stderr if "reset: " in line]
    reasons: dict[str, int] = {}
    for line in reset_lines:
        key = line.split(" (")[0]
        reasons[key] = reasons.get(key, 0) + 1

    def grab(name: str, text: str) -> int | None:
        m = re.search(name + r" (\d+)", text)
        return int(m.group(1)) if m else None

    res = {
        "flight_s": flight_s, "speed": args.speed, "packets": packets,
        "stream_generation_s": gen_s, "send_wall_s": send_wall,
        "send_exit": send.returncode, "send_summary": send.stdout.strip()[-800:],
        "daemon_exit": rc,
        "rss_mib": {"start": float(rss[0]), "after_warmup": float(rss[warm][0]),
                    "end": float(rss[-1]), "max": float(rss.max()),
                    "slope_mib_per_wall_min": slope_mib_per_s * 60,
                    "slope_mib_per_flight_hour": slope_mib_per_s * send_wall / flight_s * 3600},
        "cpu": {"total_s": float(cpu[-1] - cpu[0]),
                "mean_cores": float((cpu[-1] - cpu[0]) / (t[-1] - t[0])),
                "us_per_packet": float((cpu[-1] - cpu[0]) / packets * 1e6)},
        "rss_series": [[round(a, 1), round(b, 2)] for a, b in zip(t, rss, strict=True)][::5],
        "counters": {"predictions": grab("predictions", stopping),
                     "resets": grab("resets", stopping),
                     "rejected": grab("rejected", stopping),
                     "ignored": grab("ignored", stopping),
                     "bad_frames": grab("bad frames", stopping)},
        "final_status": last_status[-400:], "stopping_line": stopping[-400:],
        "rejected_line": rejected[-400:], "reset_reasons": reasons,
        "first_resets": reset_lines[:5],
        "expected_predictions": int(flight_s * 20),
        "machine": {"cpus": os.cpu_count(), "load_avg_at_end": os.getloadavg()},
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps({k: v for k, v in res.items() if k != "rss_series"}, indent=2))
    for p in tmp.glob("*"):
        p.unlink()
    tmp.rmdir()
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
