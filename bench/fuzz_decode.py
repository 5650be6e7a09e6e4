"""Fuzz the decode-and-validate path (bytes -> framer -> decoder -> validation -> engine).

Two engines:

- ``generate`` (default): batches of bad inputs from tests/fuzz_inputs.py (random
  bytes, truncated / corrupted packets, other systems, NaN / Inf / absurd values in
  every field we read, duplicates, late packets) injected into a clean 2 s stream; the
  outputs must equal the clean stream's (any difference is an output computed from bad
  data), every trajectory must be finite, every valid-CRC packet dropped once.
- ``atheris``: coverage-guided (libFuzzer) bytes, cut into datagrams, interleaved with
  a clean stream that loops; each trajectory the engine sends is compared with the
  clean run's for the same t0. A loop in which the fuzzer built a packet the decoder
  accepted (libFuzzer can solve a CRC) is not compared, and counted.

libFuzzer ends the process with _exit, so the atheris engine saves its numbers every
2 s (the last ~2 s are not in the file). Reports inputs tried, inputs/s, crashes
(exceptions), non-finite trajectories and outputs computed from bad data; writes
bench/results/fuzz_decode.json.

    python bench/fuzz_decode.py --inputs 2000000
    python bench/fuzz_decode.py --atheris --seconds 120
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import platform
import random
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from fuzz_inputs import KIND_NAMES, RANDOM, Harness, compare  # noqa: E402

RESULTS = ROOT / "bench" / "results" / "fuzz_decode.json"


def run_generate(n_inputs: int, per_run: int, seed: int) -> dict:
    h = Harness(duration_s=2.0)
    rng = random.Random(seed)
    n = len(h.records)
    tried = crashes = diff = non_finite = count_errors = runs = 0
    mismatches: list[dict] = []
    kinds: dict[str, int] = dict.fromkeys(KIND_NAMES, 0)
    kinds["bad_quaternion_or_origin"] = 0
    t0 = time.perf_counter()
    while tried < n_inputs:
        inj, valid = [], 0
        for _ in range(per_run):
            kind = rng.randrange(len(KIND_NAMES))
            at = rng.randrange(n)
            a, b, x = rng.getrandbits(31), rng.getrandbits(31), rng.uniform(-1e9, 1e9)
            if kind == RANDOM and rng.random() < 0.1:
                data, ok = h.extra(a, b, x), True
                kinds["bad_quaternion_or_origin"] += 1
            else:
                blob = rng.randbytes(rng.randrange(1, 300)) if kind == RANDOM else b""
                data, ok = h.make(kind, at, a, b, x, blob)
                kinds[KIND_NAMES[kind]] += 1
            inj.append((at, data))
            valid += ok
        try:
            out = h.run(inj, datagrams=True)
        except Exception:  # a crash: what the fuzzer is for
            crashes += 1
            traceback.print_exc()
            tried += len(inj)
            runs += 1
            continue
        tried += len(inj)
        runs += 1
        diff += compare(h.clean, out)
        non_finite += out.non_finite_ok
        extra_frames = out.frames - h.clean.frames - valid
        extra_drops = out.drops - h.clean.drops - valid
        if extra_frames or extra_drops:
            # a random blob that forms a frame with a valid CRC (1 in 65536 per candidate
            # header) is a frame nobody injected on purpose: it must still be dropped once
            mismatches.append({"run": runs, "extra_frames": extra_frames,
                               "extra_drops": extra_drops})
            if extra_frames != extra_drops or extra_frames < 0:
                count_errors += 1
        if runs % 200 == 0:
            el = time.perf_counter() - t0
            print(f"{tried} inputs, {tried / el:.0f}/s, crashes {crashes}, diff {diff}",
                  file=sys.stderr)
    wall = time.perf_counter() - t0
    return {"engine": "generate", "inputs": tried, "runs": runs, "inputs_per_run": per_run,
            "wall_s": wall, "inputs_per_s": tried / wall, "crashes": crashes,
            "outputs_from_bad_data": diff, "non_finite_trajectories": non_finite,
            "runs_with_counters_not_adding_up": count_errors,
            "runs_where_random_bytes_formed_a_valid_frame": sum(
                1 for m in mismatches if m["extra_frames"] == m["extra_drops"] > 0),
            "counter_mismatches": mismatches[:20], "kinds": kinds,
            "clean_stream_packets": n, "seed": seed}


def run_atheris(seconds: float) -> dict:
    import atheris
    from pymavlink.dialects.v20 import common as mavlink2

    from companion.link.decode import StreamFramer
    from companion.service.engine import Engine

    atheris.instrument_all()  # companion is imported already: instrument what is loaded

    h = Harness(duration_s=2.0)
    ref: dict[int, tuple] = {}
    reader = mavlink2.MAVLink(None)
    reader.robust_parsing = True

    def traj(pkt: bytes):
        m = reader.decode(bytearray(pkt))
        if m.get_type() != "TRAJECTORY_REPRESENTATION_WAYPOINTS" or not m.valid_points:
            return None
        n = m.valid_points
        return m.time_usec, tuple(v for i in range(n) for v in (m.pos_x[i], m.pos_y[i],
                                                                  m.pos_z[i]))

    h.pipeline.reset()
    st = {"engine": Engine(h.config, pipeline=h.pipeline), "framer": StreamFramer(), "k": 0,
          "loop": 0, "dirty": False, "inputs": 0, "execs": 0, "crashes": 0, "diff": 0,
          "non_finite": 0, "compared": 0, "skipped_loops": 0, "accepted_fuzz_frames": 0}
    # the reference: two clean loops (the second starts after a time-backwards reset)
    for _loop in range(2):
        for stamp, raw in h.records:
            e = st["engine"]
            for fr in st["framer"].feed_datagram(raw):
                e.handle(fr, stamp)
            for pkt in e.drain():
                r = traj(pkt)
                if r is not None:
                    ref[r[0]] = r[1]
    records = h.records
    n = len(records)

    def step_clean() -> None:
        e, fr = st["engine"], st["framer"]
        stamp, raw = records[st["k"]]
        for f in fr.feed_datagram(raw):
            e.handle(f, stamp)
        st["k"] += 1
        if st["k"] == n:
            st["k"] = 0
            st["loop"] += 1
            if st["dirty"]:
                st["skipped_loops"] += 1
            st["dirty"] = False

    def check_out() -> None:
        e = st["engine"]
        for pkt in e.drain():
            r = traj(pkt)
            if r is None:
                continue
            if not all(math.isfinite(v) for v in r[1]):
                st["non_finite"] += 1
            if not st["dirty"]:
                st["compared"] += 1
                if ref.get(r[0]) != r[1]:
                    st["diff"] += 1

    last_report = [time.monotonic()]

    def target(data: bytes) -> None:
        st["execs"] += 1
        now = time.monotonic()
        if now - last_report[0] > 2.0:  # libFuzzer ends with _exit: save as we go
            last_report[0] = now
            save(report())
        fdp = atheris.FuzzedDataProvider(data)
        e, fr = st["engine"], st["framer"]
        try:
            while fdp.remaining_bytes():
                size = fdp.ConsumeIntInRange(1, 300)
                chunk = fdp.ConsumeBytes(size)
                before = sum(e.decoder.accepted.values())
                stamp = records[st["k"]][0]
                for f in fr.feed_datagram(chunk):
                    e.handle(f, stamp)
                if sum(e.decoder.accepted.values()) != before:
                    st["dirty"] = True
                    st["accepted_fuzz_frames"] += 1
                st["inputs"] += 1
                step_clean()
                check_out()
            step_clean()
            check_out()
        except Exception:
            st["crashes"] += 1
            traceback.print_exc()
            raise

    t0 = time.perf_counter()

    def report() -> dict:
        wall = time.perf_counter() - t0
        return {"engine": "atheris", "atheris_version": getattr(atheris, "__version__", "?"),
                "inputs": st["inputs"], "executions": st["execs"], "wall_s": wall,
                "inputs_per_s": st["inputs"] / wall, "crashes": st["crashes"],
                "outputs_from_bad_data": st["diff"], "trajectories_compared": st["compared"],
                "non_finite_trajectories": st["non_finite"],
                "loops_not_compared_fuzzer_built_valid_packet": st["skipped_loops"],
                "fuzz_datagrams_with_an_accepted_packet": st["accepted_fuzz_frames"]}

    atheris.Setup([sys.argv[0], "-max_len=4096", f"-max_total_time={int(seconds)}"], target)
    atheris.Fuzz()
    return report()  # pragma: no cover - Fuzz() does not return


def save(res: dict) -> None:
    res["machine"] = {"python": platform.python_version(), "cpus": os.cpu_count()}
    old = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    old[res["engine"]] = res
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(old, indent=2, sort_keys=True) + "\n")


def finish(res: dict) -> int:
    save(res)
    print(json.dumps(res, indent=2, sort_keys=True))
    return 0 if res["crashes"] == 0 and res["outputs_from_bad_data"] == 0 \
        and res["non_finite_trajectories"] == 0 else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--inputs", type=int, default=2_000_000)
    ap.add_argument("--per-run", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--atheris", action="store_true")
    ap.add_argument("--seconds", type=float, default=120.0)
    args = ap.parse_args()
    logging.getLogger("companion").setLevel(logging.ERROR)
    res = run_atheris(args.seconds) if args.atheris else run_generate(
        args.inputs, args.per_run, args.seed)
    return finish(res)

if __name__ == "__main__":
    sys.exit(main())
