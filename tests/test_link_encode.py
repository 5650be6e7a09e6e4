"""Our outgoing messages, decoded by pymavlink's own parser."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.link.encode import SEVERITY, STATE_ACTIVE, Encoder, trajectory_points
from companion.link.mav import mavlink
from companion.samples import Alert, Prediction, Status


def _parse(raw: bytes):
    parser = mavlink.MAVLink(None)
    msgs = parser.parse_buffer(raw)
    assert msgs is not None and len(msgs) == 1
    return msgs[0]


def _prediction(status: Status = Status.OK, n: int = 3) -> Prediction:
    h = np.arange(1.0, n + 1)
    pred = np.column_stack([100.0 * h, 10.0 * h, -h])
    vel = np.column_stack([100.0 + h, 10.0 + 0 * h, -1.0 + 0 * h])
    nan3 = np.full((n, 3), np.nan)
    return Prediction(status=status, t0_us=61_234_567, t_us=61_294_567, horizons_s=h,
                      pos_ned_m=np.zeros(3), vel_ned_mps=np.array([100.0, 10.0, -1.0]),
                      pred_ned_m=pred, pred_vel_ned_mps=vel, helix_pred_ned_m=pred,
                      series_pred_ned_m=pred, pred_body_m=pred, k1_per_m=1e-3, k2_per_m=0.0,
                      dk1_ds_per_m2=0.0, kw=1.0, jerk_mps3=0.1, straight=False,
                      cones_ned_m=np.zeros((0, 0, n, 3)),
                      baselines_ned_m={"straight": nan3})


def test_waypoints_carry_the_prediction_and_nan_for_unused_points() -> None:
    enc = Encoder(7)
    m = _parse(enc.trajectory(_prediction(n=3)))
    assert m.get_msgId() == 332 and m.get_srcSystem() == 7 and m.get_srcComponent() == 191
    assert m.time_usec == 61_234_567 and m.valid_points == 3
    assert np.allclose(m.pos_x[:3], [100, 200, 300]) and np.allclose(m.pos_y[:3], [10, 20, 30])
    assert np.allclose(m.pos_z[:3], [-1, -2, -3])
    assert np.allclose(m.vel_x[:3], [101, 102, 103])
    for field in ("pos_x", "pos_y", "pos_z", "vel_x", "vel_y", "vel_z", "pos_yaw"):
        assert all(math.isnan(v) for v in getattr(m, field)[3:]), field
    for field in ("acc_x", "acc_y", "acc_z", "vel_yaw"):
        assert all(math.isnan(v) for v in getattr(m, field)), field
    assert np.allclose(m.pos_yaw[:3], np.arctan2(10.0, [101, 102, 103]))
    assert list(m.command) == [0xFFFF] * 5


def test_unusable_prediction_is_sent_with_no_valid_points() -> None:
    m = _parse(Encoder(1).trajectory(_prediction(Status.SETTLING)))
    assert m.valid_points == 0
    assert all(math.isnan(v) for v in m.pos_x)


def test_alert_severities_are_the_ones_qgroundcontrol_speaks_and_pops_up() -> None:
    enc = Encoder(1)
    caution = _parse(enc.alert_text(Alert.CAUTION, "TERRAIN"))
    warning = _parse(enc.alert_text(Alert.WARNING, "PULL UP"))
    assert caution.severity == mavlink.MAV_SEVERITY_ERROR and caution.text == "TERRAIN"
    assert warning.severity == mavlink.MAV_SEVERITY_CRITICAL and warning.text == "PULL UP"
    # QGroundControl reads aloud severity <= NOTICE, pops up severity <= ERROR: both
    # alerts are popped up and spoken, the warning the more severe
    assert SEVERITY[Alert.WARNING] < SEVERITY[Alert.CAUTION] <= mavlink.MAV_SEVERITY_ERROR


def test_long_statustext_is_cut_to_50_bytes() -> None:
    m = _parse(Encoder(1).statustext(mavlink.MAV_SEVERITY_INFO, "x" * 80))
    assert m.text == "x" * 50


def test_heartbeat_is_an_onboard_controller() -> None:
    m = _parse(Encoder(3).heartbeat(STATE_ACTIVE))
    assert m.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert m.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    assert m.system_status == mavlink.MAV_STATE_ACTIVE
    assert m.get_srcSystem() == 3 and m.get_srcComponent() == mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
    assert m.get_header().mlen > 0 and m.mavlink_version == 3


def test_collision_reports_time_to_breach_and_clearance() -> None:
    m = _parse(Encoder(1).collision(Alert.WARNING, 4.5, 12.0))
    assert m.threat_level == mavlink.MAV_COLLISION_THREAT_LEVEL_HIGH
    assert m.action == mavlink.MAV_COLLISION_ACTION_REPORT
    assert m.time_to_minimum_delta == 4.5 and m.altitude_minimum_delta == 12.0
    m = _parse(Encoder(1).collision(Alert.CAUTION, None, None))
    assert math.isnan(m.time_to_minimum_delta)


def test_link_package_selects_mavlink2() -> None:
    import os

    import companion.link  # noqa: F401

    assert os.environ["MAVLINK20"] == "1"
    assert mavlink.WIRE_PROTOCOL_VERSION == "2.0"
    assert Encoder(1).heartbeat(STATE_ACTIVE)[0] == 0xFD


def _with_values(pred: Prediction, rng: np.random.Generator) -> Prediction:
    from dataclasses import replace

    n = pred.pred_ned_m.shape[0]
    pos = rng.normal(0.0, 1e3, (n, 3))
    vel = rng.normal(0.0, 1e2, (n, 3))
    if n:
        pos[0, 2] = np.nan  # the core never sends this, but the packet must not change it
        vel[-1, 0] = 0.0
    return replace(pred, pred_ned_m=pos, pred_vel_ned_mps=vel, t0_us=int(rng.integers(1, 2**40)))


def test_trajectory_packet_is_byte_for_byte_what_pymavlink_packs() -> None:
    rng = np.random.default_rng(3)
    for sysid, compid in ((1, 191), (255, 1)):
        enc = Encoder(sysid, compid)
        for n in (0, 1, 3, 5, 7):
            for status in (Status.OK, Status.SETTLING):
                p = _with_values(_prediction(status, n=n), rng)
                points = (p.pred_ned_m.tolist()[:5], p.pred_vel_ned_mps.tolist()[:5]) \
                    if status is Status.OK else None
                expected = enc._trajectory_message(p, points).pack(enc._mav)
                assert enc.trajectory(p, points) == expected, (sysid, n, status)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, 1e35, -4e38])
def test_points_the_message_cannot_carry_are_refused(value: float) -> None:
    p = _prediction(Status.OK, n=3)
    pos = p.pred_ned_m.copy()
    pos[1, 2] = value
    p = dataclasses.replace(p, pred_ned_m=pos)
    assert trajectory_points(p) is None
    with pytest.raises(ValueError, match="cannot be carried"):
        Encoder(1).trajectory(p)
    ok = dataclasses.replace(p, pred_ned_m=np.full((3, 3), 3e6))
    assert trajectory_points(ok) is not None


def test_every_packet_takes_the_next_sequence_number() -> None:
    """One counter over all message kinds, wrapping at 256, so a ground station counting
    packet loss by sequence sees none."""
    enc = Encoder(1, 191)
    makers = [lambda: enc.trajectory(_prediction()), lambda: enc.heartbeat(STATE_ACTIVE),
              lambda: enc.statustext(SEVERITY[Alert.CAUTION], "TERRAIN"),
              lambda: enc.trajectory(_prediction(Status.SETTLING)),
              lambda: enc.collision(Alert.WARNING, 3.0, 12.0),
              lambda: enc.set_message_interval(1, 1, 105, 200.0),
              lambda: enc.request_message(1, 1, 49)]
    seqs = [_parse(makers[i % len(makers)]()).get_seq() for i in range(300)]
    assert seqs == [i % 256 for i in range(300)]


def test_the_trajectory_packet_is_told_from_the_others() -> None:
    from companion.link.encode import is_trajectory

    enc = Encoder(1, 191)
    assert is_trajectory(enc.trajectory(_prediction()))
    assert is_trajectory(enc.trajectory(_prediction(Status.SETTLING)))
    assert not is_trajectory(enc.heartbeat(STATE_ACTIVE))
    assert not is_trajectory(enc.statustext(SEVERITY[Alert.WARNING], "PULL UP"))
    assert not is_trajectory(b"\xfd\x01") and not is_trajectory(b"")
