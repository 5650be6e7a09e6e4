"""Framing cost of garbage and of normal input, before/after in the same run.

- ``StreamFramer.feed_datagram`` µs per datagram: 65,507 bytes (the largest UDP datagram)
  of 0xFD, of 0xFE and of random bytes, one HIGHRES_IMU frame (the normal datagram), one
  datagram of five frames, and the worst cases of frame-by-frame reading: a datagram
  full of the shortest frames, of an id the dialect does not know (stepped over) or
  valid HEARTBEATs;
- ``iter_tlog`` µs per record: the 60 s synthetic turn (only messages the service reads)
  and the same with a VFR_HUD and a SYS_STATUS after every HIGHRES_IMU (messages it does
  not read, whose CRC the walk now checks too).

``--before DIR``: a directory holding an earlier checkout (``git archive REV | tar -x -C
DIR``); each repeat runs one child process per tree, interleaved. Medians over
``--repeat`` children (each child itself takes the median of its runs). Writes
bench/results/bench_datagram_garbage.json.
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
import json, os, random, statistics, sys, time
tree, tlog = sys.argv[1], sys.argv[2]
sys.path.insert(0, tree)
os.environ["MAVLINK20"] = "1"
from companion.link.decode import FrameCounters, StreamFramer, iter_tlog
from companion.link.mav import mavlink

mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
imu = mavlink.MAVLink_highres_imu_message(61_000_000, 0.1, -0.2, -9.8, 0.01, 0.02, -0.03,
                                          0, 0, 0, 1013, 0, 0, 20, 0x3F, 0).pack(mav)
att = mavlink.MAVLink_attitude_message(77, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03).pack(mav)
pos = mavlink.MAVLink_local_position_ned_message(77, 1, 2, -3, 4, 5, 6).pack(mav)
hud = mavlink.MAVLink_vfr_hud_message(21.5, 22.0, 90, 40, 120.0, 1.5).pack(mav)
sys_status = mavlink.MAVLink_sys_status_message(1, 1, 1, 500, 12000, 100, 80, 0, 0, 0, 0,
                                                0, 0).pack(mav)
heartbeat = mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3).pack(mav)
datagrams = {
    "fd_65507": b"\xfd" * 65507,
    "fe_65507": b"\xfe" * 65507,
    "random_65507": random.Random(3).randbytes(65507),
    "highres_imu": imu,
    "five_frames": imu + att + pos + hud + imu,
    # the worst case now: the shortest frames a datagram can hold, each a candidate
    "unknown_id_frames_65507": b"\xfd\x00\x00\x00\x00\x01\x01\xff\xff\xff\x00\x00" * 5459,
    "heartbeat_frames_65500": heartbeat * (65507 // len(heartbeat)),
}


def per_call_us(fn, arg, target_s=0.2, runs=7):
    t = time.perf_counter()
    fn(arg)
    once = time.perf_counter() - t
    reps = max(1, int(target_s / max(once, 1e-7) / runs))
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        for _ in range(reps):
            fn(arg)
        out.append((time.perf_counter() - t) / reps * 1e6)
    return statistics.median(out)


res = {}
for name, d in datagrams.items():
    res["feed_datagram_us." + name] = per_call_us(StreamFramer().feed_datagram, d)

data = open(tlog, "rb").read()
stamp_len = 8
extra = []
i = 0
while i < len(data):  # the turn's records, and two unread messages after each IMU one
    plen = data[i + 9]
    total = 8 + plen + (25 if data[i + 10] & 1 else 12)
    extra.append(data[i:i + total])
    if data[i + 8 + 7] == mavlink.MAVLINK_MSG_ID_HIGHRES_IMU and data[i + 8 + 8] == 0:
        extra.append(data[i:i + 8] + hud)
        extra.append(data[i:i + 8] + sys_status)
    i += total
mixed = b"".join(extra)
for name, blob in (("turn", data), ("turn_with_unread", mixed)):
    n = sum(1 for _ in iter_tlog(blob, FrameCounters()))
    us = per_call_us(lambda b: sum(1 for _ in iter_tlog(b, FrameCounters())), blob,
                     target_s=1.0, runs=5)
    res["iter_tlog_us_per_record." + name] = us / n
    res["iter_tlog_records." + name] = n
print(json.dumps(res))
'''


def child(tree: Path, tlog: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), MAVLINK20="1")
    out = subprocess.run([sys.executable, "-c", CHILD, str(tree), str(tlog)], env=env,
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, default=None,
                    help="directory holding an earlier checkout to compare with")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", type=Path,
                    default=ROOT / "bench" / "results" / "bench_datagram_garbage.json")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "tests"))
    from test_link_synth import write_turn_tlog

    trees = {"after": ROOT}
    if args.before is not None:
        trees = {"before": args.before.resolve(), "after": ROOT}
    runs: dict[str, list[dict]] = {k: [] for k in trees}
    with tempfile.TemporaryDirectory() as tmp:
        tlog = Path(tmp) / "turn60.tlog"
        write_turn_tlog(tlog, duration_s=60.0, seed=1)
        for _ in range(args.repeat):
            for name, tree in trees.items():
                runs[name].append(child(tree, tlog))
    result: dict = {"repeat": args.repeat, "before": str(args.before) if args.before else None}
    keys = list(runs["after"][0])
    print(f"{'measure':48s}" + "".join(f"{k:>14s}" for k in trees)
          + ("    ratio" if len(trees) == 2 else ""))
    for key in keys:
        med = {name: statistics.median(r[key] for r in rs) for name, rs in runs.items()}
        spread = {name: [min(r[key] for r in rs), max(r[key] for r in rs)]
                  for name, rs in runs.items()}
        result[key] = {"median": med, "min_max": spread}
        line = f"{key:48s}" + "".join(f"{med[k]:14.3f}" for k in trees)
        if len(trees) == 2 and med["after"]:
            line += f"  {med['before'] / med['after']:7.1f}x"
        print(line)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
