"""Rehearsal of the output step, to keep its code in the caches (live only).

On a shared machine the output step runs with cold caches: between two outputs (50 ms)
other work evicts the interpreter's and numpy's code and data, and the step then takes
several times its warm time. Shortly before the IMU sample that makes the next output
is due, the daemon runs one output step of a private pipeline and encoder on a canned
steady turn (``Rehearsal.run``); the real step that follows finds the code warm. The
private objects share no state with the service's: the rehearsal changes nothing the
service sends, logs or counts.
"""

from __future__ import annotations

import dataclasses
import math

from companion.geometry.cg_kinematics import G_MPS2
from companion.link.encode import Encoder, trajectory_points
from companion.samples import AttitudeSample, ImuSample, PositionSample, Prediction, Status

_SPEED_MPS = 150.0  # the canned turn's speed (raised to twice prediction.min_speed_mps)
_TURN_RATE_RADPS = math.radians(10.0)


class Rehearsal:
    """A private pipeline (an output at every IMU sample, no terrain, trajectory first) fed
    a canned level turn, one IMU sample with its attitude and position per ``run``."""

    def __init__(self, config) -> None:
        from companion.pipeline import Pipeline

        pp = config.pipeline_params()
        rate_hz = pp.smoother.imu_rate_hz
        pp = dataclasses.replace(pp, prediction=dataclasses.replace(pp.prediction,
                                                                    output_rate_hz=rate_hz))
        self._pipeline = Pipeline(pp)
        self._pipeline.send_first = True
        self._encoder = Encoder(int(config["vehicle"]["system_id"]))
        self._dt_us = round(1e6 / rate_hz)
        self._t_us = 0
        self._speed_mps = v = max(_SPEED_MPS, 2.0 * pp.prediction.min_speed_mps)
        w = _TURN_RATE_RADPS
        bank = math.atan(v * w / G_MPS2)
        self._bank_rad = bank
        self._accel_body_mps2 = (0.0, 0.0, -math.hypot(v * w, G_MPS2))
        self._gyro_body_radps = (0.0, w * math.sin(bank), w * math.cos(bank))
        for _ in range(4 * self._pipeline.lag_samples + 8):
            pred = self.run()
        if pred is None or pred.status is not Status.OK:
            raise ValueError(f"the canned turn gives status {pred and pred.status.value}")

    def run(self) -> Prediction | None:
        """One output step of the canned turn (its trajectory packed, then dropped)."""
        self._t_us += self._dt_us
        t = self._t_us
        v, w = self._speed_mps, _TURN_RATE_RADPS
        psi = w * t * 1e-6
        radius = v / w
        p = self._pipeline
        p.push_attitude(AttitudeSample(t, (self._bank_rad, 0.0, math.remainder(psi, math.tau))))
        p.push_position(PositionSample(
            t, (radius * math.sin(psi), radius * (1.0 - math.cos(psi)), -1000.0),
            (v * math.cos(psi), v * math.sin(psi), 0.0)))
        pred = p.push_imu(ImuSample(t, self._accel_body_mps2, self._gyro_body_radps))
        if pred is not None and pred.status is Status.OK:
            self._encoder.trajectory(pred, trajectory_points(pred))
        return pred
