"""The output step rehearsal (``companion.service.rehearsal``): it runs the real output
step on its canned turn, and nothing it does reaches what the service sends or logs."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_link_synth import write_turn_tlog

from companion.link.decode import MSG_HIGHRES_IMU, FrameCounters, iter_tlog
from companion.samples import Status
from companion.service.config import load_config
from companion.service.engine import Engine
from companion.service.predlog import PredictionLog
from companion.service.rehearsal import Rehearsal

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["companion.yaml", "f16.yaml", "uav.yaml"])
def test_every_rehearsal_is_a_full_output_step_of_its_canned_turn(name: str) -> None:
    r = Rehearsal(load_config(ROOT / "config" / name))
    preds = [r.run() for _ in range(30)]
    assert all(p is not None and p.status is Status.OK for p in preds)
    t0 = [p.t0_us for p in preds]
    assert t0 == sorted(set(t0))  # one new output per run
    assert all(abs(p.pred_ned_m[0] - p.pos_ned_m).max() > 100.0 for p in preds)  # moving


@pytest.mark.parametrize(("key", "value"), [("intrinsics", "paper"),
                                            ("straight_accel_mps2", 1e3),  # a straight line
                                            ("min_speed_mps", 120.0)])
def test_other_prediction_settings_rehearse_full_output_steps_too(key: str, value) -> None:
    cfg = load_config(ROOT / "config" / "f16.yaml")
    cfg.values["prediction"][key] = value
    assert Rehearsal(cfg).run().status is Status.OK


def test_rehearsing_before_every_output_changes_nothing_sent_or_logged(tmp_path: Path) -> None:
    log = tmp_path / "turn.tlog"
    write_turn_tlog(log, duration_s=4.0, seed=5)
    frames = list(iter_tlog(log.read_bytes(), FrameCounters()))
    cfg = load_config(ROOT / "config" / "f16.yaml")
    runs = {}
    for rehearse in (False, True):
        sent: list[bytes] = []
        path = tmp_path / f"pred-{rehearse}.jsonl"
        predlog = PredictionLog(path, flush_interval_s=0.0)
        engine = Engine(cfg, predlog=predlog, send=sent.append)
        rehearsal = Rehearsal(cfg) if rehearse else None
        for stamp, frame in frames:
            if rehearsal is not None and frame.msgid == MSG_HIGHRES_IMU:
                rehearsal.run()  # (more often than the daemon does: before every sample)
            engine.handle(frame, stamp)
            sent += engine.drain()
            engine.write_log()
        predlog.close()
        runs[rehearse] = (sent, path.read_text())
    assert len(runs[False][0]) > 70 and runs[False][1].count("\n") == 80
    assert runs[True] == runs[False]
