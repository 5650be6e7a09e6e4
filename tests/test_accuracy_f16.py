"""End to end on JSBSim's F-16: simulate -> replay -> evaluate, issue 3's accuracy targets.

Maneuvers B (the turn reversal in 9 s, whose slow settling afterwards is the hard case
for a constant-curvature helix) and C (8 deg/s, reversal in 10 s), seed 3 (not one the
estimator was developed on), through ``companion replay``'s engine with
``config/f16.yaml`` (gyro mode), scored by ``sitl-replay evaluate``'s metric:

- steady and quasi-steady phases: mean error at most 0.05 % of s at s = 400 ft (h = 1 s)
  and 1 % at s = 2000 ft (h = 5 s), and no worse than circular continuation at any
  horizon (no tolerance);
- maneuvering phase: at every horizon no worse than the best baseline (straight line,
  constant acceleration, circular continuation), with a tolerance of 2 % of that
  baseline's error.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
SEED = 3
MANEUVERING_TOLERANCE = 0.02  # relative to the best baseline's mean error
BASELINES = ("straight", "const_accel", "circular")


def _evaluate(tmp_path: Path, maneuver: str):
    from companion.service.config import load_config
    from companion.service.replay import replay_file
    from sitl_replay.evaluate import evaluate, load_inputs

    subprocess.run(["sitl-replay", "simulate", "--maneuver", maneuver, "--out", str(tmp_path),
                    "--seed", str(SEED)], check=True, capture_output=True, timeout=120)
    pred = tmp_path / f"{maneuver}.jsonl"
    replay_file(tmp_path / f"{maneuver}.tlog", load_config(ROOT / "config" / "f16.yaml"), pred)
    truth, log = load_inputs(str(tmp_path / f"{maneuver}.truth.csv"), str(pred))
    return evaluate(truth, log)


def _means(ev, phase: str, name: str) -> np.ndarray:
    return np.array([c["mean"] for c in ev.stats[phase][name]])


@pytest.mark.slow
@pytest.mark.parametrize("maneuver", ["B", "C"])
def test_gyro_mode_meets_the_accuracy_targets_on_a_turn_reversal(tmp_path: Path,
                                                                 maneuver: str) -> None:
    ev = _evaluate(tmp_path, maneuver)
    h = ev.horizons_s
    assert h.tolist() == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert ev.span.start_s is not None  # the truth has a maneuver, so three phases
    for phase in ("steady", "quasi-steady"):
        n = np.array([c["n"] for c in ev.stats[phase]["blend"]])
        assert np.all(n >= 20), (phase, n)
        blend, circ = _means(ev, phase, "blend"), _means(ev, phase, "circular")
        assert blend[0] <= 0.05, (phase, blend)
        assert blend[4] <= 1.0, (phase, blend)
        assert np.all(blend <= circ), (phase, blend, circ)
    blend = _means(ev, "maneuvering", "blend")
    best = np.min([_means(ev, "maneuvering", b) for b in BASELINES], axis=0)
    assert np.all(blend <= best * (1.0 + MANEUVERING_TOLERANCE)), (blend, best)
