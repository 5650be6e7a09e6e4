"""The engine's alert outputs: STATUSTEXT on change with the chosen severities,
rate-limited per alert on the IMU clock; COLLISION while an alert is active; HEARTBEAT
states. The real pipeline runs; only its alert field is set from a schedule, since the
ground-proximity logic is its own module."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from test_link_synth import write_turn_tlog

from companion.link.decode import iter_tlog
from companion.link.mav import mavlink
from companion.pipeline import Pipeline
from companion.samples import Alert
from companion.service.config import load_config
from companion.service.engine import Engine

ROOT = Path(__file__).resolve().parents[1]


class ScheduledAlertPipeline(Pipeline):
    """The real pipeline, with Prediction.alert taken from ``schedule``:
    a list of (from_t_us, Alert), the last one that started wins."""

    def __init__(self, params, schedule):
        super().__init__(params)
        self.schedule = schedule

    def push_imu(self, sample):
        pred = super().push_imu(sample)
        if pred is None:
            return None
        level = Alert.NONE
        for start, a in self.schedule:
            if pred.t0_us >= start:
                level = a
        return dataclasses.replace(pred, alert=level,
                                   gpws={"time_to_breach_s": 4.0, "min_clearance_m": 25.0})


def _run(tmp_path: Path, schedule, duration_s: float = 14.0):
    log = tmp_path / "turn.tlog"
    write_turn_tlog(log, duration_s=duration_s, seed=9)
    config = load_config(ROOT / "config" / "f16.yaml")
    engine = Engine(config, pipeline=ScheduledAlertPipeline(config.pipeline_params(), schedule))
    parser = mavlink.MAVLink(None)
    out = []
    for stamp, frame in iter_tlog(log.read_bytes()):
        engine.handle(frame, stamp)
        for pkt in engine.drain():
            out.append((stamp, parser.parse_buffer(pkt)[0]))
    return engine, out


def test_alert_statustext_on_change_rate_limited_with_qgc_severities(tmp_path: Path) -> None:
    s = 1_000_000
    schedule = [(62 * s, Alert.CAUTION), (63 * s, Alert.WARNING), (64 * s, Alert.NONE),
                (65 * s, Alert.CAUTION),  # 3 s after the last caution: suppressed
                (66 * s, Alert.NONE), (70 * s, Alert.CAUTION)]  # 8 s after: sent again
    _, out = _run(tmp_path, schedule)
    texts = [(m.severity, m.text) for _, m in out if m.get_type() == "STATUSTEXT"
             and not m.text.startswith("companion:")]
    assert texts == [(mavlink.MAV_SEVERITY_ERROR, "TERRAIN"),
                     (mavlink.MAV_SEVERITY_CRITICAL, "PULL UP"),
                     (mavlink.MAV_SEVERITY_ERROR, "TERRAIN")]
    notes = [m for _, m in out if m.get_type() == "STATUSTEXT" and m.text.startswith("companion:")]
    assert [m.text for m in notes] == ["companion: predicting"]
    assert all(m.severity == mavlink.MAV_SEVERITY_INFO for m in notes)
    collisions = [m for _, m in out if m.get_type() == "COLLISION"]
    # at most 1 Hz while an alert is active: 62..64, 65..66 and 70..74 s of IMU time
    assert 6 <= len(collisions) <= 10
    assert {m.threat_level for m in collisions} == {mavlink.MAV_COLLISION_THREAT_LEVEL_LOW,
                                                    mavlink.MAV_COLLISION_THREAT_LEVEL_HIGH}
    assert all(m.time_to_minimum_delta == 4.0 for m in collisions)


def test_heartbeat_states_follow_the_prediction_status(tmp_path: Path) -> None:
    log = tmp_path / "turn.tlog"
    write_turn_tlog(log, duration_s=3.0, seed=9)
    config = load_config(ROOT / "config" / "f16.yaml")
    engine = Engine(config)
    assert engine.system_status(None) == mavlink.MAV_STATE_STANDBY  # nothing heard yet
    last = None
    for stamp, frame in iter_tlog(log.read_bytes()):
        engine.handle(frame, stamp)
        last = stamp
    assert engine.system_status(last) == mavlink.MAV_STATE_ACTIVE
    # The IMU stream stops: degraded once it is older than stale_after_s.
    assert engine.system_status(last + 2_000_000) == mavlink.MAV_STATE_CRITICAL
