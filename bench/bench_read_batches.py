"""Read batches on and off (``output.read_batch_lead_ms``): live CPU and latency.

Alternating runs of ``bench_daemon.bench_live`` (a ``companion run`` subprocess fed the
60 s synthetic turn over loopback UDP at its own pace, 200 Hz IMU + 50 Hz attitude and
position), one per lead in ``--leads`` (0 = a read per datagram, the reference) in
each of ``--repeat`` rounds, so that the machine's slow and fast phases fall on all
alike. Per lead: the median over rounds of the CPU share of one core and of the
latency p50 / p99 (kernel transmit stamp of the tick's HIGHRES_IMU datagram to the
kernel receive stamp of its trajectory), and the CPU ratio to the reference measured
in the same rounds. JSON to bench/results/bench_read_batches.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests"))

from bench_daemon import bench_live  # noqa: E402
from test_link_synth import write_turn_tlog  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "f16.yaml")
    ap.add_argument("--leads", default="0,3,10", help="ms, comma-separated (0: off)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--live-s", type=float, default=20.0)
    ap.add_argument("--out", type=Path,
                    default=ROOT / "bench" / "results" / "bench_read_batches.json")
    args = ap.parse_args()
    leads = [float(x) for x in args.leads.split(",")]
    base = yaml.safe_load(args.config.read_text())
    runs: dict[float, list[dict]] = {lead: [] for lead in leads}
    with tempfile.TemporaryDirectory() as tmp:
        tlog = Path(tmp) / "turn60.tlog"
        write_turn_tlog(tlog, duration_s=60.0, seed=1)
        configs = {}
        for lead in leads:
            cfg = dict(base, output=dict(base.get("output") or {}, read_batch_lead_ms=lead))
            configs[lead] = Path(tmp) / f"lead{lead:g}.yaml"
            configs[lead].write_text(yaml.safe_dump(cfg))
        for r in range(args.repeat):
            for lead in leads:
                run = bench_live(tlog, configs[lead], args.live_s)
                run.pop("latencies_s")
                runs[lead].append(run)
                print(f"round {r + 1} lead {lead:g} ms: CPU "
                      f"{run['cpu_share_of_one_core'] * 100:.1f} %, latency p50 "
                      f"{run['latency_ms']['p50']:.3f} ms, p99 {run['latency_ms']['p99']:.3f} ms",
                      flush=True)
    ref = leads[0]
    results = {"reference_lead_ms": ref, "live_s": args.live_s, "repeat": args.repeat,
               "leads": {}}
    for lead in leads:
        rs = runs[lead]
        cpu = statistics.median(x["cpu_share_of_one_core"] for x in rs)
        ratio = statistics.median(a["cpu_share_of_one_core"] / b["cpu_share_of_one_core"]
                                  for a, b in zip(rs, runs[ref], strict=True))
        p50 = statistics.median(x["latency_ms"]["p50"] for x in rs)
        p99 = statistics.median(x["latency_ms"]["p99"] for x in rs)
        results["leads"][f"{lead:g}"] = {"cpu_share": cpu, "cpu_over_reference": ratio,
                                         "latency_p50_ms": p50, "latency_p99_ms": p99,
                                         "runs": rs}
        print(f"lead {lead:g} ms: CPU {cpu * 100:.1f} % ({ratio:.2f} x lead {ref:g}), "
              f"latency p50 {p50:.3f} ms, p99 {p99:.3f} ms (medians of {len(rs)} rounds)")
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
