"""Benchmarks of the service shell: replay throughput, live latency, CPU, RSS, start-up.

- replay: ``companion replay`` (in-process, ``replay_file``) over a 60 s 200 Hz stream,
  as a real-time factor and as a ratio to the time pymavlink alone needs to decode the
  same tlog (``mavutil`` ``recv_msg`` loop: the floor of a pymavlink-based service);
- latency: a HIGHRES_IMU datagram in -> the TRAJECTORY_REPRESENTATION_WAYPOINTS it
  triggers out, over loopback UDP to a ``companion run`` subprocess, p50 / p99: from
  the kernel's transmit stamp of the datagram (SO_TIMESTAMPING; on loopback the moment
  it reaches the daemon's socket) to the kernel's receive stamp of the reply on the
  harness's socket (SO_TIMESTAMPNS). So the daemon's wake-up is counted and the
  harness's own sendto and wake-up are not; the round trip to the harness reading the
  reply is reported too;
- CPU share of one core and RSS of that subprocess while it runs live at 200 Hz IMU +
  50 Hz ATTITUDE + 50 Hz LOCAL_POSITION_NED (real time);
- start-up: process start to the first HEARTBEAT (``udpout`` link, so it need not wait
  for a peer);
- output step: in-process, the IMU frame of an output tick to its trajectory handed to
  ``send``, with warm caches and after evicting them (the live regime, reproducibly).

The stream is the synthetic F-16-like steady turn of tests/test_link_synth.py (or
``--tlog``). Medians and spread of ``--repeat`` runs (``--live-repeat`` for the live
runs); JSON to bench/results/bench_daemon.json.
Targets (issue 5): replay >= 100x real time and <= 1.5x the decode-only floor; p99
latency < 1 ms; live CPU < 10 % of one core; RSS < 120 MB.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import psutil  # noqa: E402
from robust_helpers import free_port  # noqa: E402
from test_link_synth import write_turn_tlog  # noqa: E402

from companion.link.decode import MSG_HIGHRES_IMU, FrameCounters, StreamFramer, iter_tlog  # noqa: E402
from companion.link.mav import mavlink  # noqa: E402
from sitl_replay.tlog import packet_msgid, read_tlog  # noqa: E402

# Linux socket options the socket module lacks: receive stamps (SO_TIMESTAMPNS = its cmsg
# type) and software transmit stamps, which come back on the error queue (SO_TIMESTAMPING,
# SOF_TIMESTAMPING_TX_SOFTWARE | SOFTWARE | OPT_TSONLY)
SO_TIMESTAMPNS = 35
SO_TIMESTAMPING = 37
TX_STAMP_FLAGS = (1 << 1) | (1 << 4) | (1 << 11)


def _spread(xs: list[float]) -> dict:
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def pymavlink_decode_s(path: Path) -> tuple[float, int]:
    from pymavlink import mavutil

    t = time.perf_counter()
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    n = 0
    while conn.recv_msg() is not None:
        n += 1
    conn.close()
    return time.perf_counter() - t, n


def ours_decode_s(data: bytes) -> float:
    from companion.link.decode import Decoder

    t = time.perf_counter()
    d = Decoder(1, 1)
    for _, frame in iter_tlog(data, FrameCounters()):
        d.decode(frame)
    return time.perf_counter() - t


class _TimedPipeline:
    """The real pipeline with the time spent inside its calls added up (each call costs
    two perf_counter reads here, which count as shell time)."""

    def __init__(self, config) -> None:
        from companion.service.engine import make_pipeline

        self._p = make_pipeline(config)
        self._imu, self._att, self._pos = (self._p.push_imu, self._p.push_attitude,
                                           self._p.push_position)
        self.seconds = 0.0

    def push_imu(self, s):
        t = time.perf_counter()
        r = self._imu(s)
        self.seconds += time.perf_counter() - t
        return r

    def push_attitude(self, s):
        t = time.perf_counter()
        self._att(s)
        self.seconds += time.perf_counter() - t

    def push_position(self, s):
        t = time.perf_counter()
        self._pos(s)
        self.seconds += time.perf_counter() - t

    def reset(self):
        return self._p.reset()

    def shift_state_times(self, delta_us):
        return self._p.shift_state_times(delta_us)

    def push_origin(self, *origin):
        return self._p.push_origin(*origin)


def core_share(path: Path, config) -> dict:
    """Replay once with the pipeline calls timed: how much is the core, how much the shell."""
    from companion.link.decode import FrameCounters
    from companion.service.engine import Engine
    from companion.service.predlog import PredictionLog

    data = path.read_bytes()
    with tempfile.TemporaryDirectory() as tmp:
        pipe = _TimedPipeline(config)
        log = PredictionLog(Path(tmp) / "p.jsonl", flush_bytes=1 << 20, append=False)
        engine = Engine(config, predlog=log, pipeline=pipe)
        t = time.perf_counter()
        for stamp, frame in iter_tlog(data, FrameCounters()):
            engine.handle(frame, stamp)
            engine.write_log()
            engine.out.clear()
        log.close()
        total = time.perf_counter() - t
    return {"total_s": total, "pipeline_s": pipe.seconds, "shell_s": total - pipe.seconds}


def bench_replay(path: Path, config, repeat: int) -> dict:
    from companion.service.replay import replay_file

    data = path.read_bytes()
    floors, ours_dec, replays, rtf = [], [], [], []
    n_msgs = 0
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "p.jsonl"
        for _ in range(repeat):  # interleaved, so load changes hit all three alike
            f, n_msgs = pymavlink_decode_s(path)
            floors.append(f)
            ours_dec.append(ours_decode_s(data))
            t = time.perf_counter()
            s = replay_file(path, config, out)
            replays.append(time.perf_counter() - t)
            rtf.append(s["log_span_s"] / replays[-1])
    ratio = [r / f for r, f in zip(replays, floors, strict=True)]
    shares = [core_share(path, config) for _ in range(repeat)]
    shell = [s["shell_s"] for s in shares]
    core = [s["pipeline_s"] for s in shares]
    try:
        import fastcrc  # noqa: F401

        crc = "fastcrc (pymavlink and ours)"
    except ImportError:
        crc = "pure Python (pymavlink and ours)"
    try:
        import orjson  # noqa: F401

        log_json = "orjson (extra fast)"
    except ImportError:
        log_json = "standard library json (no extra fast)"
    return {
        "tlog_messages": n_msgs,
        "log_span_s": s["log_span_s"],
        "pymavlink_decode_s": _spread(floors),
        "pymavlink_msgs_per_s": n_msgs / statistics.median(floors),
        "our_decode_s": _spread(ours_dec),
        "replay_s": _spread(replays),
        "replay_msgs_per_s": n_msgs / statistics.median(replays),
        "replay_realtime_factor": _spread(rtf),
        "replay_over_pymavlink_decode": _spread(ratio),
        "replay_pipeline_s": _spread(core),
        "replay_shell_s": _spread(shell),
        "shell_over_pymavlink_decode": statistics.median(shell) / statistics.median(floors),
        "crc": crc,
        "log_json": log_json,
    }


def bench_jitter(config_path: Path, duration_s: float = 20.0) -> list[dict]:
    """Accuracy with HIGHRES_IMU stamped at send time (delay jitter |N(0, j)|), with the
    regularised clock and with the raw stamps: resets, usable outputs, mean position
    error at 1 s and 5 s, k1 rms error (steady turn: k1 = w / V exactly)."""
    import numpy as np
    from test_link_synth import SteadyTurn

    from companion.service.config import load_config
    from companion.service.replay import replay_file

    turn = SteadyTurn()
    k1_true = turn.turn_rate_radps / turn.speed_mps
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for jitter_us in (0.0, 250.0, 500.0, 1000.0, 1500.0):
            log = Path(tmp) / f"j{int(jitter_us)}.tlog"
            truth = write_turn_tlog(log, duration_s=duration_s, jitter_us=jitter_us, seed=5)
            for regularise in (True, False):
                cfg = load_config(config_path, overrides={"link": {
                    "regularise_imu_clock": regularise, "max_jitter_s": 0.006}})
                out = Path(tmp) / "p.jsonl"
                s = replay_file(log, cfg, out)
                e1, e5, dk = [], [], []
                for line in out.read_text().splitlines():
                    r = json.loads(line)
                    if r["status"] != "ok":
                        continue
                    t = r["t0_us"] + (np.asarray(r["horizons_s"]) * 1e6).astype(np.int64)
                    err = np.linalg.norm(np.asarray(r["pred_ned_m"]) - truth.position_at(t),
                                         axis=1)
                    e1.append(err[0])
                    e5.append(err[-1])
                    dk.append(r["k1_per_m"] - k1_true)
                rows.append({
                    "jitter_std_us": jitter_us, "regularised": regularise,
                    "resets": sum(s["resets"].values()), "ok": s["status"].get("ok", 0),
                    "outputs": s["predictions"],
                    "err_1s_m": float(np.mean(e1)) if e1 else None,
                    "err_5s_m": float(np.mean(e5)) if e5 else None,
                    "k1_rms_per_m": float(np.sqrt(np.mean(np.square(dk)))) if dk else None})
    return rows


def _records(path: Path) -> list[tuple[int, bytes, int]]:
    """(unix µs, packet, msgid) of every tlog record, by sitl_replay's reader."""
    return [(stamp, bytes(pkt), packet_msgid(pkt)) for stamp, pkt in read_tlog(path)]


# The machine's floor for bench_live: a Python process that only answers every 10th
# HIGHRES_IMU datagram with a message 332 (no decoding, no prediction).
_RESPONDER = r"""
import socket, sys
from pymavlink.dialects.v20 import common as mavlink
mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
nan5 = [float("nan")] * 5
reply = mavlink.MAVLink_trajectory_representation_waypoints_message(
    0, 0, *([nan5] * 11), [0xFFFF] * 5).pack(mav)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", int(sys.argv[1])))
n = 0
while True:
    data, peer = s.recvfrom(65536)
    if len(data) > 9 and data[7] == 105 and data[8] == 0:
        n += 1
        if n % 10 == 0:
            s.sendto(reply, peer)
"""


def bench_live(path: Path, config_path: Path | None, duration_s: float) -> dict:
    """Real-time stream to a daemon subprocess; latency IMU in -> waypoints out.
    ``config_path`` None: the trivial responder instead (the floor of this harness)."""
    port = free_port()
    cmd = [sys.executable, "-c", _RESPONDER, str(port)] if config_path is None else [
        sys.executable, "-m", "companion.service.cli", "run", "--config", str(config_path),
        "--link", f"udpin:127.0.0.1:{port}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ps = psutil.Process(proc.pid)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPING, TX_STAMP_FLAGS)
    time.sleep(1.5)  # imports
    records = _records(path)
    s0 = records[0][0]
    # from the kernel's transmit stamp of the IMU datagram (on loopback, when it reaches the
    # daemon's socket) to the kernel's receive stamp of the reply on ours
    latencies: list[float] = []
    round_trips: list[float] = []  # the same, to this process reading the reply
    framer = StreamFramer()
    last_imu_send_ns = None
    cpu0 = None
    rss_max = 0
    t_start = time.perf_counter()
    warm_s = 2.0
    for stamp, pkt, msgid in records:
        if (stamp - s0) * 1e-6 > duration_s + warm_s:
            break
        due = t_start + (stamp - s0) * 1e-6
        while True:  # wait for the schedule, reading replies meanwhile
            now = time.perf_counter()
            if now >= due:
                break
            r, _, _ = select.select([sock], [], [], max(0.0, min(due - now - 0.0003, 0.002)))
            if r:
                t_read_ns = time.time_ns()
                try:
                    while True:
                        data, anc, _, _ = sock.recvmsg(65536, 64)
                        for f in framer.feed(data):
                            if f.msgid == 332 and last_imu_send_ns is not None and cpu0 is not None:
                                latencies.append((_kernel_rx_ns(anc) - last_imu_send_ns) * 1e-9)
                                round_trips.append((t_read_ns - last_imu_send_ns) * 1e-9)
                except BlockingIOError:
                    pass
        t_send_ns = time.time_ns()
        sock.sendto(pkt, ("127.0.0.1", port))
        t_tx_ns = _tx_stamp_ns(sock)
        if msgid == MSG_HIGHRES_IMU:
            last_imu_send_ns = t_send_ns if t_tx_ns is None else t_tx_ns
        if cpu0 is None and (stamp - s0) * 1e-6 >= warm_s:
            c = ps.cpu_times()
            cpu0 = (c.user + c.system, time.perf_counter())
        if cpu0 is not None and len(latencies) % 50 == 0:
            rss_max = max(rss_max, ps.memory_info().rss)
    c = ps.cpu_times()
    cpu1 = (c.user + c.system, time.perf_counter())
    rss = ps.memory_info().rss
    rss_max = max(rss_max, rss)
    proc.terminate()
    proc.wait(timeout=5)
    sock.close()
    return {
        "duration_s": duration_s,
        "outputs_timed": len(latencies),
        "latencies_s": latencies,  # for the pooled percentiles; not written out
        "latency_ms": _percentiles(latencies, 1e3),
        "round_trip_ms": _percentiles(round_trips, 1e3),
        "cpu_share_of_one_core": (cpu1[0] - cpu0[0]) / (cpu1[1] - cpu0[1]),
        "rss_mb": rss / 1e6,
        "rss_max_mb": rss_max / 1e6,
    }


def _tx_stamp_ns(sock: socket.socket) -> int | None:
    """The transmit stamp of the datagram just sent (wall clock, ns), from the socket's
    error queue (drained); None if the kernel gave none."""
    stamp = None
    while True:
        try:
            _, anc, _, _ = sock.recvmsg(1, 256, socket.MSG_ERRQUEUE)
        except (BlockingIOError, InterruptedError):
            return stamp
        for level, kind, data in anc:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPING:
                stamp = _timespec_ns(data)


def bench_live_repeated(path: Path, config_path: Path, duration_s: float, repeat: int) -> dict:
    """``bench_live`` of the daemon and of the floor, alternating, ``repeat`` times each:
    {"live": ..., "live_floor": ...}, each the median of every number over its runs,
    with the runs under "runs" and the latency percentiles of all runs' outputs together
    under "latency_ms_pooled" (one 30 s run's p99 is its 6th-worst output)."""
    runs: dict[str, list[dict]] = {"live": [], "live_floor": []}
    for _ in range(max(1, repeat)):
        runs["live"].append(bench_live(path, config_path, duration_s))
        runs["live_floor"].append(bench_live(path, None, duration_s))
    out = {}
    for name, rs in runs.items():
        pooled = [x for r in rs for x in r.pop("latencies_s")]
        out[name] = {**_median_of(rs), "latency_ms_pooled": _percentiles(pooled, 1e3),
                     "runs": rs}
    return out


def _median_of(runs: list[dict]) -> dict:
    """The runs' numbers, key by key (nested one level), as medians."""
    out: dict = {}
    for key, value in runs[0].items():
        if isinstance(value, dict):
            out[key] = {k: statistics.median(r[key][k] for r in runs) for k in value}
        else:
            out[key] = statistics.median(r[key] for r in runs)
    return out


def _kernel_rx_ns(ancillary) -> int:
    """The SCM_TIMESTAMPNS of a recvmsg: when the kernel queued the datagram (wall clock)."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            return _timespec_ns(data)
    raise RuntimeError("no SCM_TIMESTAMPNS on a datagram")


def _timespec_ns(data: bytes) -> int:
    """The first struct timespec of a timestamp control message, in ns."""
    sec, nsec = struct.unpack_from("qq", data)
    return sec * 1_000_000_000 + nsec


def _percentiles(xs: list[float], scale: float = 1.0) -> dict:
    """p50, p90, p99 and max of ``xs`` times ``scale`` (nearest rank, no interpolation)."""
    v = sorted(x * scale for x in xs)

    def pct(p: float) -> float:
        return v[min(len(v) - 1, int(p / 100 * len(v)))]

    return {"p50": pct(50), "p90": pct(90), "p99": pct(99), "max": v[-1]}


def bench_output_step(path: Path, config, evict_mb: int = 64) -> dict:
    """In-process, no sockets: ``Engine.handle`` of the HIGHRES_IMU frame of an output tick
    to its trajectory handed to ``send`` (as live), p50/p99 in us; "warm" back to back,
    "cold" after ``evict_mb`` MB were touched just before that frame (what other
    processes do to the caches in the 50 ms between outputs live, reproducibly)."""
    import numpy as np

    from companion.service.engine import Engine

    data = path.read_bytes()
    frames = list(iter_tlog(data, FrameCounters()))
    junk = np.ones(evict_mb * (1 << 20) // 8)
    out = {}
    sent: list[float] = []
    for mode in ("warm", "cold"):
        engine = Engine(config, send=lambda pkt: sent.append(time.perf_counter()))
        steps, imu_since = [], 0
        for stamp, frame in frames:
            if frame.msgid == MSG_HIGHRES_IMU:
                imu_since += 1
                if mode == "cold" and imu_since == 10:  # the next output's frame
                    junk += 1.0
            sent.clear()
            t = time.perf_counter()
            engine.handle(frame, stamp)
            if sent:
                steps.append((sent[0] - t) * 1e6)  # us
                imu_since = 0
            engine.drain()
            engine.write_log()
        q = _percentiles(steps)
        out[mode] = {"p50_us": q["p50"], "p99_us": q["p99"], "n": len(steps)}
    return {"evict_mb": evict_mb, **out}


def bench_startup(config_path: Path, repeat: int) -> dict:
    times = []
    for _ in range(repeat):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        sock.settimeout(20)
        t = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "companion.service.cli", "run", "--config",
             str(config_path), "--link", f"udpout:127.0.0.1:{port}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        framer = StreamFramer()
        got = None
        while got is None:
            data = sock.recv(65536)
            for f in framer.feed(data):
                if f.msgid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                    got = time.perf_counter() - t
        times.append(got)
        proc.terminate()
        proc.wait(timeout=5)
        sock.close()
    return {"start_to_first_heartbeat_s": _spread(times)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tlog", type=Path, help="a tlog to use instead of the synthetic one")
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "f16.yaml")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--live-s", type=float, default=30.0)
    ap.add_argument("--live-repeat", type=int, default=3,
                    help="live runs, each followed by one of the floor's (medians reported)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "bench_daemon.json")
    args = ap.parse_args()
    from companion.service.config import load_config

    config = load_config(args.config)
    with tempfile.TemporaryDirectory() as tmp:
        path = args.tlog
        if path is None:
            path = Path(tmp) / "turn60.tlog"
            write_turn_tlog(path, duration_s=60.0, seed=1)
        results = {
            "tlog": str(args.tlog or "synthetic 60 s steady turn, 200 Hz IMU + 50 Hz att/pos"),
            "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0],
                        "load_avg_at_start": os.getloadavg()},
            "replay": bench_replay(path, config, args.repeat),
            "replay_no_gpws": bench_replay(
                path, load_config(args.config, overrides={"gpws": {"enabled": False}}),
                args.repeat),
            "output_step": bench_output_step(path, config),
            "startup": bench_startup(args.config, max(3, args.repeat // 2)),
            **bench_live_repeated(path, args.config, args.live_s, args.live_repeat),
            "jitter": bench_jitter(args.config),
        }
    results["targets"] = {
        "replay_realtime_factor_min": 100, "replay_over_pymavlink_decode_max": 1.5,
        "latency_p99_ms_max": 1.0, "cpu_share_max": 0.10, "rss_mb_max": 120}
    lv = results["live"]
    for name in ("replay", "replay_no_gpws"):
        _print_replay(name, results[name])
    rt = lv["round_trip_ms"]
    p99s = ", ".join(f"{r['latency_ms']['p99']:.3f}" for r in lv["runs"])
    pooled = lv["latency_ms_pooled"]
    print(f"live (median of {len(lv['runs'])} runs of {args.live_s:g} s): latency p50 "
          f"{lv['latency_ms']['p50']:.3f} ms, p99 {lv['latency_ms']['p99']:.3f} ms (runs: {p99s}; "
          f"all {sum(r['outputs_timed'] for r in lv['runs'])} outputs together: p50 "
          f"{pooled['p50']:.3f} ms, p99 {pooled['p99']:.3f} ms; "
          f"to the harness reading it: p50 {rt['p50']:.3f} ms, p99 {rt['p99']:.3f} ms); CPU "
          f"{100 * lv['cpu_share_of_one_core']:.1f} % of one core; RSS {lv['rss_mb']:.1f} MB "
          f"(max {lv['rss_max_mb']:.1f})")
    fl, flr = results["live_floor"]["latency_ms"], results["live_floor"]["round_trip_ms"]
    print(f"  floor (a Python responder answering every 10th IMU datagram): p50 "
          f"{fl['p50']:.3f} ms, p99 {fl['p99']:.3f} ms (round trip p50 {flr['p50']:.3f} ms, "
          f"p99 {flr['p99']:.3f} ms)")
    os_ = results["output_step"]
    print(f"output step in-process (IMU frame in -> trajectory to send): warm p50 "
          f"{os_['warm']['p50_us']:.0f} us, p99 {os_['warm']['p99_us']:.0f} us; after "
          f"evicting {os_['evict_mb']} MB: p50 {os_['cold']['p50_us']:.0f} us, p99 "
          f"{os_['cold']['p99_us']:.0f} us")
    su = results["startup"]["start_to_first_heartbeat_s"]
    print(f"start-up to first HEARTBEAT: {su['median']:.3f} s [{su['min']:.3f}, {su['max']:.3f}]")
    print("stamp jitter (send-time stamps, |N(0, j)|): j_us regularised resets ok/outputs "
          "err@1s err@5s k1_rms")
    for row in results["jitter"]:
        print(f"  {row['jitter_std_us']:6.0f} {row['regularised']!s:5} {row['resets']:4d} "
              f"{row['ok']:4d}/{row['outputs']:4d} {row['err_1s_m']:.3f} m {row['err_5s_m']:.3f} m"
              f" {row['k1_rms_per_m']:.2e}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


def _print_replay(name: str, r: dict) -> None:
    print(f"{name}: {r['replay_s']['median']:.3f} s for {r['tlog_messages']} msgs "
          f"({r['replay_realtime_factor']['median']:.0f}x real time, "
          f"{r['replay_msgs_per_s']:.0f} msg/s); pymavlink decode-only "
          f"{r['pymavlink_decode_s']['median']:.3f} s ({r['pymavlink_msgs_per_s']:.0f} msg/s); "
          f"ratio {r['replay_over_pymavlink_decode']['median']:.2f} "
          f"[{r['replay_over_pymavlink_decode']['min']:.2f}, "
          f"{r['replay_over_pymavlink_decode']['max']:.2f}]; our decode "
          f"{r['our_decode_s']['median']:.3f} s; CRC {r['crc']}, log {r['log_json']}")
    print(f"  breakdown: core pipeline {r['replay_pipeline_s']['median']:.3f} s, shell "
          f"(decode, time base, samples, log, outputs) {r['replay_shell_s']['median']:.3f} s = "
          f"{r['shell_over_pymavlink_decode']:.2f} x the pymavlink decode-only time")


if __name__ == "__main__":
    sys.exit(main())
