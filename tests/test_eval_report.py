"""`sitl-replay evaluate --report`: the figures and the summary are written (smoke test)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mav2
from test_eval_metric import (
    HORIZONS_S,
    output_times_us,
    prediction_line,
    write_helix_truth,
    write_log,
)

from sitl_replay.tlog import TlogWriter
from sitl_replay.truth import read_truth


def _imu_tlog(path: Path, truth_path: Path) -> None:
    truth = read_truth(truth_path)
    rng = np.random.default_rng(3)
    m = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    f = truth.f_imu_body_mps2 + rng.normal(0, 0.1, (len(truth), 3))
    w = truth.omega_body_radps
    with TlogWriter(path) as out:
        for k, t_us in enumerate(truth.time_us):
            msg = m.highres_imu_encode(int(t_us), *f[k], *w[k], 0, 0, 0, 1013.0, 0, 0, 15.0,
                                       0x3F, 0)
            out.write(1_765_000_000_000_000 + int(t_us), msg.pack(m))


def test_report_writes_four_figures_and_a_summary(tmp_path: Path) -> None:
    truth = tmp_path / "t.truth.csv"
    write_helix_truth(truth, duration_s=8.0)
    lines = []
    for t in output_times_us(8.0):
        line = prediction_line(t, np.array([0.5, -0.5, 0.2]))
        p0 = np.array(line["pos_ned_m"])
        pred = np.array(line["pred_ned_m"])
        line["cones_ned_m"] = [[(p0 + (pred - p0) * (1 + 0.05 * (c + 1) * s)).tolist()
                                for s in (-1, 1, -1, 1)] for c in range(2)]
        line["pred_body_m"] = [[121.9 * h, 2.0 * h**2, -1.0 * h**2] for h in HORIZONS_S]
        lines.append(line)
    write_log(tmp_path / "p.jsonl", lines)
    tlog = tmp_path / "t.tlog"
    _imu_tlog(tlog, truth)
    rep = tmp_path / "report"
    proc = subprocess.run([sys.executable, "-m", "sitl_replay.cli", "evaluate", "--truth",
                           str(truth), "--predictions", str(tmp_path / "p.jsonl"), "--report",
                           str(rep), "--tlog", str(tlog)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    for name in ("fig2_signals.png", "fig3_error_vs_s0.png", "fig4_trajectory.png",
                 "fig5_cockpit.png"):
        data = (rep / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        assert len(data) > 10_000, name
    summary = (rep / "summary.md").read_text()
    assert "[all]" in summary and "fig3_error_vs_s0.png" in summary


def test_a_report_path_that_is_a_file_is_refused_before_the_evaluation(tmp_path: Path) -> None:
    taken = tmp_path / "summary.md"
    taken.write_text("mine\n")
    proc = subprocess.run([sys.executable, "-m", "sitl_replay.cli", "evaluate", "--truth",
                           str(tmp_path / "none.truth.csv"), "--predictions",
                           str(tmp_path / "none.jsonl"), "--report", str(taken)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert f"--report {taken}: not a directory" in proc.stderr and proc.stdout == ""
    assert taken.read_text() == "mine\n"
