"""Replay throughput: `sitl-replay send --speed 0` over UDP loopback, against reading alone.

Measures, on a 30 s maneuver-A tlog (from `sitl-replay simulate`, or a synthetic
stream of the same rates when the simulator is not available):
- read: records/s of ``read_tlog`` (parse the file into (stamp, packet) records);
- send: messages/s of ``send_records(..., speed=0)`` to a receiver in another process
  on 127.0.0.1, with the fraction the receiver got;
- the pacing error at speed 1 over a 5 s slice (p50/p99/max), for reference.
Each figure is the median of REPEATS runs (spread = min..max). Writes
bench/results/bench_replay_send.json.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from sitl_replay.send import send_records
from sitl_replay.tlog import TlogWriter, read_tlog

REPEATS = 5
ROOT = Path(__file__).resolve().parent


def _make_tlog(out_dir: Path) -> tuple[Path, str]:
    proc = subprocess.run([sys.executable, "-m", "sitl_replay.cli", "simulate", "--maneuver",
                           "A", "--out", str(out_dir)], capture_output=True, text=True)
    path = out_dir / "A.tlog"
    if proc.returncode == 0 and path.is_file():
        return path, "sitl-replay simulate --maneuver A"
    from pymavlink.dialects.v20 import common

    m = common.MAVLink(None, srcSystem=1, srcComponent=1)
    path = out_dir / "synthetic.tlog"
    base = 1_765_000_000_000_000
    with TlogWriter(path) as w:
        for k in range(6000):
            t = 60_000_000 + 5000 * k
            if k % 200 == 0:
                w.write(base + t, m.heartbeat_encode(1, 0, 0, 0, 4).pack(m))
            w.write(base + t, m.highres_imu_encode(t, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 1013, 0, 0,
                                                   15, 0x3F, 0).pack(m))
            if k % 4 == 0:
                w.write(base + t, m.attitude_encode(t // 1000, 0, 0, 0, 0, 0, 0).pack(m))
                w.write(base + t, m.local_position_ned_encode(t // 1000, 0, 0, -1000, 120, 0,
                                                              0).pack(m))
    return path, "synthetic (simulator not available)"


def _receiver(port_q: mp.Queue, count_q: mp.Queue, stop: mp.Event) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    port_q.put(s.getsockname()[1])
    n = 0
    while not stop.is_set():
        try:
            while True:
                s.recv(65536)
                n += 1
        except TimeoutError:
            count_q.put(n)
            n = 0


def _spread(v: list[float]) -> dict[str, float]:
    return {"median": statistics.median(v), "min": min(v), "max": max(v)}


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        tlog, source = _make_tlog(Path(tmp))
        size = tlog.stat().st_size
        read_rates, records = [], None
        for _ in range(REPEATS):
            t = time.perf_counter()
            records = read_tlog(tlog)
            read_rates.append(len(records) / (time.perf_counter() - t))
        n = len(records)
        ctx = mp.get_context("spawn")
        port_q, count_q, stop = ctx.Queue(), ctx.Queue(), ctx.Event()
        rx = ctx.Process(target=_receiver, args=(port_q, count_q, stop), daemon=True)
        rx.start()
        port = port_q.get(timeout=20)
        link = f"udpout:127.0.0.1:{port}"
        send_rates, delivered = [], []
        for _ in range(REPEATS):
            while not count_q.empty():
                count_q.get()
            res = send_records(records, link, speed=0, linger_s=0.0, progress=False)
            send_rates.append(res.sent / res.wall_s)
            time.sleep(0.15)
            got = 0
            while not count_q.empty():
                got += count_q.get()
            delivered.append(got / res.sent)
        t_slice = records[0][0] + 5_000_000
        paced = [r for r in records if r[0] < t_slice]
        jit = []
        for _ in range(3):
            res = send_records(paced, link, speed=1.0, linger_s=0.0, progress=False)
            jit.append(res.pacing_stats_ms())
        stop.set()
        rx.join(timeout=5)
    read_med = statistics.median(read_rates)
    send_med = statistics.median(send_rates)
    out = {
        "tlog": {"source": source, "records": n, "bytes": size,
                 "log_span_s": (records[-1][0] - records[0][0]) * 1e-6},
        "repeats": REPEATS,
        "read_records_per_s": _spread(read_rates),
        "send_speed0_msgs_per_s": _spread(send_rates),
        "send_over_read_ratio": send_med / read_med,
        "send_speed0_realtime_factor": send_med * ((records[-1][0] - records[0][0]) * 1e-6) / n,
        "receiver_delivered_fraction": _spread(delivered),
        "pacing_speed1_5s_ms": {k: statistics.median(j[k] for j in jit)
                                for k in ("p50", "p99", "max")},
        "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]},
    }
    print(f"tlog: {source}, {n} records, {size / 1e3:.0f} kB, "
          f"{out['tlog']['log_span_s']:.1f} s of log")
    print(f"{'measure':<34}{'median':>14}{'min':>14}{'max':>14}")
    for key, label in (("read_records_per_s", "read tlog [records/s]"),
                       ("send_speed0_msgs_per_s", "send --speed 0 [msgs/s]"),
                       ("receiver_delivered_fraction", "delivered to receiver [-]")):
        v = out[key]
        print(f"{label:<34}{v['median']:>14.4g}{v['min']:>14.4g}{v['max']:>14.4g}")
    print(f"send / read ratio: {out['send_over_read_ratio']:.3f}; speed 0 runs "
          f"{out['send_speed0_realtime_factor']:.0f}x real time")
    p = out["pacing_speed1_5s_ms"]
    print(f"pacing at speed 1 (5 s slice): p50 {p['p50']:.3f} ms, p99 {p['p99']:.3f} ms, "
          f"max {p['max']:.3f} ms")
    res_dir = ROOT / "results"
    res_dir.mkdir(exist_ok=True)
    (res_dir / "bench_replay_send.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {res_dir / 'bench_replay_send.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
