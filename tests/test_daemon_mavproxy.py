"""A third-party ground station shows what we send: MAVProxy, run headless between the
simulated autopilot and ``companion run``, prints our STATUSTEXT and logs our message
332. MAVProxy is not a dependency of the project: the test runs where ``mavproxy.py``
is on PATH or named by COMPANION_MAVPROXY (``pip install mavproxy`` in any venv)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from robust_helpers import free_port
from test_link_synth import read_tlog_messages, write_turn_tlog

MAVPROXY = os.environ.get("COMPANION_MAVPROXY") or shutil.which("mavproxy.py")
ROOT = Path(__file__).resolve().parents[1]

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not MAVPROXY, reason="mavproxy.py not installed")]


def test_mavproxy_shows_our_statustext_and_logs_our_waypoints(tmp_path: Path) -> None:
    log = tmp_path / "turn.tlog"
    write_turn_tlog(log, duration_s=4.0, seed=31)
    p_companion, p_gcs = free_port(), free_port()
    daemon = subprocess.Popen(
        [sys.executable, "-m", "companion.service.cli", "run", "--config",
         str(ROOT / "config" / "f16.yaml"), "--link", f"udpin:127.0.0.1:{p_companion}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.5)
    # autopilot (sitl-replay send) -> MAVProxy --out -> MAVProxy master -> companion
    mavproxy = subprocess.Popen(
        [MAVPROXY, f"--master=udpout:127.0.0.1:{p_companion}",
         f"--out=udpin:127.0.0.1:{p_gcs}", "--non-interactive", "--nodtr",
         "--source-system=250", f"--state-basedir={tmp_path}", f"--logfile={tmp_path}/mp.tlog"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    try:
        time.sleep(3.0)
        subprocess.run([sys.executable, "-m", "sitl_replay.cli", "send", str(log), "--link",
                        f"udpout:127.0.0.1:{p_gcs}", "--speed", "1", "--no-progress"],
                       capture_output=True, timeout=60, check=True)
        time.sleep(1.0)
    finally:
        mavproxy.terminate()
        out, _ = mavproxy.communicate(timeout=20)
        daemon.terminate()
        daemon.wait(timeout=10)
    assert "companion: predicting" in out, out
    msgs = read_tlog_messages(tmp_path / "mp.tlog")
    ours = Counter(m.get_type() for m in msgs
                   if (m.get_srcSystem(), m.get_srcComponent()) == (1, 191))
    assert ours["TRAJECTORY_REPRESENTATION_WAYPOINTS"] >= 60
    assert ours["HEARTBEAT"] >= 2
