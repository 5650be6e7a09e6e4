"""`sitl-replay demo` end to end: JSBSim flight, the daemon on UDP 127.0.0.1, the score."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sitl_replay.tlog import iter_tlog, msg_name, packet_msgid


@pytest.mark.slow
def test_demo_streams_a_flight_through_the_daemon_and_scores_it(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "sitl_replay.cli", "demo", "--maneuver",
                           "straight", "--speed", "6", "--out", str(out), "--no-report"],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    ev = json.loads((out / "straight.eval.json").read_text())
    assert ev["lines"]["used"] > 0.9 * ev["lines"]["total"]
    assert set(ev["predictors"]) >= {"blend", "helix", "series"}
    replies = {msg_name(packet_msgid(p)) for _, p in iter_tlog(out / "straight.replies.tlog")}
    assert "TRAJECTORY_REPRESENTATION_WAYPOINTS" in replies
    assert "HEARTBEAT" in replies
    assert "[steady]" in proc.stdout
    # straight and level far above flat ground: no terrain warning
    assert "no warning, as it should be" in proc.stdout
    assert "same status" in proc.stdout  # compared with `companion replay`


def test_demo_names_the_missing_part_and_exits_1(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "sitl_replay.cli", "demo", "--config",
                           str(tmp_path / "absent.yaml"), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert "missing: the service config" in proc.stderr and "absent.yaml" in proc.stderr
    assert not (tmp_path / "o").exists()
