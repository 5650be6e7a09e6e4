"""The engine's last line of defence before a trajectory leaves: a prediction the packet
cannot carry (NaN, or beyond float32) goes out as "no prediction", counted, never raised.

The real pipeline never makes one (its own tests show that); a stand-in that does is the
only way to reach this branch."""

from __future__ import annotations

import numpy as np
import pytest

from companion.link.decode import FrameCounters, iter_tlog
from companion.link.mav import mavlink
from companion.samples import Prediction, Status
from companion.service.config import load_config
from companion.service.engine import Engine


class _BadPipeline:
    """Answers every IMU sample with an OK prediction whose first point is ``value``."""

    def __init__(self, value: float) -> None:
        self.value = value

    def push_imu(self, sample) -> Prediction:
        h = np.array([1.0, 2.0])
        pred = np.full((2, 3), 10.0)
        pred[0, 0] = self.value
        return Prediction(status=Status.OK, t0_us=sample.time_us, t_us=sample.time_us,
                          horizons_s=h, pos_ned_m=np.zeros(3), vel_ned_mps=np.ones(3),
                          pred_ned_m=pred, pred_vel_ned_mps=np.ones((2, 3)),
                          helix_pred_ned_m=pred, series_pred_ned_m=pred, pred_body_m=pred,
                          k1_per_m=0.0, k2_per_m=0.0, dk1_ds_per_m2=0.0, kw=1.0,
                          jerk_mps3=0.0, straight=True, cones_ned_m=np.zeros((0, 4, 2, 3)))

    def push_attitude(self, sample) -> None:
        pass

    def push_position(self, sample) -> None:
        pass

    def push_origin(self, *origin) -> bool:
        return True

    def reset(self) -> None:
        pass


def _imu_frame(time_usec: int) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    pkt = mavlink.MAVLink_highres_imu_message(time_usec, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0,
                                              0.0, 0.0, 0.0, 1013.0, 0.0, 20.0, 15.0,
                                              0x1FFF, 0).pack(mav)
    return (60_000_000).to_bytes(8, "big") + pkt


@pytest.mark.parametrize("value", [np.nan, np.inf, 1e35, -4e38])
def test_an_unsendable_prediction_goes_out_as_no_prediction(value: float) -> None:
    eng = Engine(load_config(None), pipeline=_BadPipeline(value))
    for stamp, frame in iter_tlog(_imu_frame(61_000_000), FrameCounters()):
        eng.handle(frame, stamp)
    (pkt,) = eng.drain()
    msg = mavlink.MAVLink(None).parse_buffer(pkt)[0]
    assert msg.get_type() == "TRAJECTORY_REPRESENTATION_WAYPOINTS"
    assert msg.valid_points == 0
    assert eng.decoder.counters["prediction.non_finite"] == 1
    assert eng.statuses == {"bad_input": 1}


def test_a_large_but_sendable_prediction_goes_out() -> None:
    eng = Engine(load_config(None), pipeline=_BadPipeline(3e6))
    for stamp, frame in iter_tlog(_imu_frame(61_000_000), FrameCounters()):
        eng.handle(frame, stamp)
    msgs = [mavlink.MAVLink(None).parse_buffer(p)[0] for p in eng.drain()]
    (msg,) = [m for m in msgs if m.get_type() == "TRAJECTORY_REPRESENTATION_WAYPOINTS"]
    assert msg.valid_points == 2 and msg.pos_x[0] == pytest.approx(3e6)
    assert eng.statuses == {"ok": 1}
