"""Nothing lost: the prediction log stays line-complete after SIGTERM, SIGKILL and a full
disk (RLIMIT_FSIZE in the child, SIGXFSZ ignored, so writes fail with EFBIG and a write
crossing the limit goes in part), and rotation never drops or tears a line."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from robust_helpers import ROOT, DaemonProc, UdpFeeder, free_port, read_records, write_config
from test_link_encode import _prediction
from test_link_synth import write_turn_tlog

from companion.service.predlog import PredictionLog

pytestmark = pytest.mark.slow


def _lines(path: Path) -> list[dict]:
    """Every line of ``path`` as JSON; fails on a torn (unterminated or unparsable) line."""
    data = path.read_bytes()
    assert not data or data.endswith(b"\n"), "last line torn"
    return [json.loads(line) for line in data.splitlines()]


CHILD = textwrap.dedent("""
    import dataclasses, json, os, resource, signal, sys
    sys.path.insert(0, {tests!r})
    from test_link_encode import _prediction
    from companion.service.predlog import PredictionLog
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, hard))
    log = PredictionLog({path!r}, flush_bytes=1 << 30, max_pending_bytes=60_000)
    base = _prediction()
    events = []
    for k in range(1500):
        log.write(dataclasses.replace(base, t0_us=k, t_us=k))
        if k % 7 == 6:
            ok = log.flush()
            events.append((k, ok, log.error))
        if k == 1000:  # space returns
            resource.setrlimit(resource.RLIMIT_FSIZE, (hard, hard))
    log.close()
    print(json.dumps({{"written": log.lines_written, "dropped": log.lines_dropped,
                      "errors": log.write_errors, "events": events}}))
""")


def test_a_full_disk_never_tears_a_line_and_logging_resumes(tmp_path: Path) -> None:
    path = tmp_path / "pred.jsonl"
    limit = 50_000  # bytes: a line is ~1.1 kB, so the limit falls inside a line
    script = CHILD.format(tests=str(ROOT / "tests"), limit=limit, path=str(path))
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=60, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    lines = _lines(path)
    t0 = [r["t0_us"] for r in lines]
    assert t0 == sorted(t0) and len(set(t0)) == len(t0)
    assert len(lines) == res["written"]
    assert res["written"] + res["dropped"] == 1500  # every line is written or counted
    assert res["errors"] > 0 and res["dropped"] > 0  # the disk was full for a while
    failing = [e for e in res["events"] if not e[1]]
    assert failing and all("large" in e[2] for e in failing)  # EFBIG: "File too large"
    assert t0[-1] == 1499  # resumed after space returned
    before = [t for t in t0 if t <= 1000]
    assert sum(len(json.dumps(r)) for r in lines[:len(before)]) > 0
    assert path.stat().st_size > limit


def test_rotation_never_drops_or_tears_a_line(tmp_path: Path) -> None:
    path = tmp_path / "pred.jsonl"
    import dataclasses

    base = _prediction()
    log = PredictionLog(path, rotate_bytes=60_000, keep=100, flush_bytes=1 << 30)
    n = 3000
    for k in range(n):
        log.write(dataclasses.replace(base, t0_us=k, t_us=k))
        if k % (1 + k % 13) == 0:  # flushes of 1 to 13 lines
            log.flush()
    log.close()
    files = sorted(tmp_path.glob("pred.jsonl.*"), key=lambda p: -int(p.suffix[1:]))
    assert len(files) > 20  # it rotated many times
    t0 = [r["t0_us"] for f in [*files, path] for r in _lines(f)]
    assert t0 == list(range(n))
    assert log.lines_written == n and log.lines_dropped == 0


def _stream(tmp: Path, duration_s: float) -> list[tuple[int, bytes]]:
    write_turn_tlog(tmp / "turn.tlog", duration_s=duration_s)
    return read_records(tmp / "turn.tlog")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_the_log_is_line_complete_after_a_signal(tmp_path: Path, sig: int) -> None:
    records = _stream(tmp_path, 8.0)
    cfg = write_config(tmp_path / "c.yaml", output={"flush_interval_s": 0.0})
    port = free_port()
    pred = tmp_path / "pred.jsonl"
    d = DaemonProc(tmp_path, cfg, f"udpin:127.0.0.1:{port}", pred)
    feeder = UdpFeeder(port)
    try:
        assert d.wait_for(d.ready, 20)
        t = threading.Thread(target=feeder.play, args=(records, 4.0), daemon=True)
        t.start()
        assert d.wait_for(lambda: pred.exists() and pred.stat().st_size > 50_000, 20)
        os.kill(d.proc.pid, sig)
        rc = d.proc.wait(10)
        lines = _lines(pred)
        assert len(lines) >= 10
        assert rc == (0 if sig == signal.SIGTERM else -signal.SIGKILL)
    finally:
        feeder.close()
        d.stop()


def _limit_fsize(limit: int):
    def preexec() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # ignored signals stay so across exec
        _, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
    return preexec


def test_a_daemon_on_a_full_disk_keeps_sending_says_so_and_resumes(tmp_path: Path) -> None:
    records = _stream(tmp_path, 30.0)
    cfg = write_config(tmp_path / "c.yaml", output={"flush_interval_s": 0.1},
                       link={"status_interval_s": 1.0})
    port = free_port()
    pred = tmp_path / "pred.jsonl"
    d = DaemonProc(tmp_path, cfg, f"udpin:127.0.0.1:{port}", pred,
                   preexec_fn=_limit_fsize(1_000_000))
    feeder = UdpFeeder(port)
    try:
        assert d.wait_for(d.ready, 20)
        t = threading.Thread(target=feeder.play, args=(records, 3.0), daemon=True)
        t.start()
        assert d.wait_for(lambda: d.log_has("File too large"), 20), d.stderr[-20:]
        full_at = time.monotonic()
        assert d.wait_for(lambda: any("prediction log FAILING" in s for s in d.statuses()), 5)

        def sent():
            return [m for m in feeder.of_type("TRAJECTORY_REPRESENTATION_WAYPOINTS", full_at)
                    if m.valid_points]
        assert len(d.wait_for(lambda: len(sent()) > 10 and sent(), 5)) > 10  # outputs go on
        assert d.proc.poll() is None
        assert _lines(pred)  # what is there is whole lines
        os.truncate(pred, 0)  # space returns
        assert d.wait_for(lambda: d.log_has("writing again"), 10), d.stderr[-20:]
        assert d.wait_for(lambda: pred.stat().st_size > 10_000, 10)
        t.join(20)
        assert d.stop() == 0
        lines = _lines(pred)
        assert lines and lines[-1]["t0_us"] > lines[0]["t0_us"]
    finally:
        feeder.close()
        d.stop()
