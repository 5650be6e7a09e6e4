"""Instructions per live output step and per message, counted by valgrind.

Wall-clock A/B runs on this shared machine move by 20 % from one minute to the next;
an instruction count does not. The child runs the live path (``Engine`` with a ``send``,
so the trajectory leaves first) over the 60 s synthetic turn with the work after the
send (``Pipeline.finish``) left out, or with the output ticks left out too (ingest
only: decode, time base, smoother). Each is counted for one pass and for two, under
``valgrind --tool=cachegrind --cache-sim=no`` with BLAS on one thread (its idle worker
threads spin under valgrind); the difference is one pass without start-up.
``--before DIR``: the same for an earlier checkout (``git archive REV``), as ratios.
Needs valgrind (apt install valgrind); about a minute per count.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import sys
from pathlib import Path
import companion.pipeline as P
from companion.link.decode import FrameCounters, iter_tlog
from companion.service.config import load_config
from companion.service.engine import Engine

def finish(self, pred):  # the work after the send is not counted
    self._rest = None
    return pred

P.Pipeline.finish = finish
if sys.argv[3] == "ingest":
    P.Pipeline._tick = lambda self, t_us, stepped: None
cfg = load_config(Path(sys.argv[4]))
frames = list(iter_tlog(Path(sys.argv[1]).read_bytes(), FrameCounters()))
import gc
gc.disable()
for _ in range(int(sys.argv[2])):
    sent = []
    engine = Engine(cfg, send=sent.append)
    for stamp, frame in frames:
        engine.handle(frame, stamp)
        engine.drain()
print(len(sent))
"""


def count(tree: Path, tlog: Path, config: Path, passes: int, mode: str) -> tuple[int, int]:
    """(instructions, trajectories sent in the last pass) of the child under valgrind."""
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1")
    # cwd: not a checkout, or "" on sys.path would import its companion whatever the tree
    r = subprocess.run(["valgrind", "--tool=cachegrind", "--cache-sim=no",
                        "--cachegrind-out-file=/dev/null", sys.executable, "-c", CHILD,
                        str(tlog), str(passes), mode, str(config)],
                       env=env, capture_output=True, text=True, check=True, cwd=tlog.parent)
    m = re.search(r"I\s+refs:\s+([\d,]+)", r.stderr)
    return int(m[1].replace(",", "")), int(r.stdout.split()[-1])


def measure(tree: Path, tlog: Path, config: Path, n_messages: int) -> dict:
    out = {"tree": str(tree)}
    per_pass = {}
    check = subprocess.run([sys.executable, "-c", "import companion; print(companion.__file__)"],
                           env=dict(os.environ, PYTHONPATH=str(tree)), capture_output=True,
                           text=True, check=True, cwd=tlog.parent).stdout.strip()
    out["companion"] = str(Path(check).parent)
    for mode in ("ingest", "live"):
        one, sent = count(tree, tlog, config, 1, mode)
        two, _ = count(tree, tlog, config, 2, mode)
        per_pass[mode] = two - one
        if mode == "live":
            out["outputs"] = sent
    out["instructions_per_message_ingest"] = per_pass["ingest"] / n_messages
    out["instructions_per_output_before_send"] = (
        (per_pass["live"] - per_pass["ingest"]) / out["outputs"])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, help="an earlier checkout to compare with")
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "f16.yaml")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" /
                    "bench_instructions.json")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "tests"))
    from test_link_synth import write_turn_tlog

    with tempfile.TemporaryDirectory() as tmp:
        tlog = Path(tmp) / "turn60.tlog"
        write_turn_tlog(tlog, duration_s=60.0)
        from sitl_replay.tlog import read_tlog

        n = len(read_tlog(tlog))
        trees = {"after": ROOT} if args.before is None else {"before": args.before,
                                                               "after": ROOT}
        res = {name: measure(tree, tlog, args.config, n) for name, tree in trees.items()}
    for name, r in res.items():
        print(f"{name}: {r['instructions_per_output_before_send'] / 1e3:.0f} k instructions "
              f"per output before its send ({r['outputs']} outputs), "
              f"{r['instructions_per_message_ingest'] / 1e3:.1f} k per message ingested")
    if "before" in res:
        for key in ("instructions_per_output_before_send", "instructions_per_message_ingest"):
            print(f"  {key}: before / after = {res['before'][key] / res['after'][key]:.2f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
