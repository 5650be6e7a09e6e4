"""The prediction log writer: contract fields, null arrays, whole lines, rotation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_link_encode import _prediction

from companion.samples import Alert, Status
from companion.service.predlog import PredictionLog, prediction_line

CONTRACT = ["t0_us", "t_us", "status", "pos_ned_m", "vel_ned_mps", "horizons_s", "pred_ned_m",
            "pred_vel_ned_mps", "helix_pred_ned_m", "series_pred_ned_m", "pred_body_m",
            "baselines_ned_m", "k1_per_m", "k2_per_m", "dk1_ds_per_m2", "kw", "jerk_mps3",
            "straight", "alert", "gpws"]


def test_record_has_the_contract_fields_and_lists_of_xyz() -> None:
    rec = json.loads(prediction_line(_prediction(n=3)))
    assert list(rec) == CONTRACT
    assert rec["status"] == "ok" and rec["alert"] == "none"
    assert rec["pred_ned_m"] == [[100.0, 10.0, -1.0], [200.0, 20.0, -2.0], [300.0, 30.0, -3.0]]
    assert rec["horizons_s"] == [1.0, 2.0, 3.0]
    assert rec["baselines_ned_m"] == {"straight": [[None] * 3] * 3}  # NaN -> null
    assert "cones_ned_m" not in rec
    assert "cones_ned_m" in json.loads(prediction_line(_prediction(), log_cones=True))


def test_not_ok_prediction_has_null_arrays() -> None:
    rec = json.loads(prediction_line(_prediction(Status.SETTLING)))
    assert rec["status"] == "settling"
    for key in ("pos_ned_m", "vel_ned_mps", "pred_ned_m", "helix_pred_ned_m", "kw"):
        assert rec[key] is None, key
    assert rec["horizons_s"] == [1.0, 2.0, 3.0]


def test_gpws_fields_and_alert_are_written() -> None:
    from dataclasses import replace

    p = replace(_prediction(), alert=Alert.WARNING,
                gpws={"time_to_breach_s": 4.25, "min_clearance_m": float("nan"),
                      "escape": None, "terrain_ok": True, "level": np.int64(2)})
    rec = json.loads(prediction_line(p))
    assert rec["alert"] == "warning"
    assert rec["gpws"] == {"time_to_breach_s": 4.25, "min_clearance_m": None, "escape": None,
                           "terrain_ok": True, "level": 2}


def test_lines_are_written_whole_and_only_on_flush(tmp_path: Path) -> None:
    path = tmp_path / "p.jsonl"
    log = PredictionLog(path, flush_interval_s=1.0)
    for _ in range(10):
        log.write(_prediction())
    assert path.read_text() == ""  # buffered
    log.maybe_flush(100.0)
    text = path.read_text()
    assert text.count("\n") == 10 and text.endswith("\n")
    log.write(_prediction())
    log.maybe_flush(100.5)  # within the interval: still pending
    assert path.read_text().count("\n") == 10
    log.close()
    lines = path.read_text().splitlines()
    assert len(lines) == 11 and all(json.loads(x)["t0_us"] == 61_234_567 for x in lines)


def test_rotation_keeps_whole_files(tmp_path: Path) -> None:
    path = tmp_path / "p.jsonl"
    one = len(prediction_line(_prediction()))
    log = PredictionLog(path, rotate_bytes=3 * one, keep=2, flush_interval_s=0.0)
    for k in range(10):
        log.write(_prediction())
        log.maybe_flush(float(k))
    log.close()
    files = sorted(p.name for p in tmp_path.iterdir())
    assert files == ["p.jsonl", "p.jsonl.1", "p.jsonl.2"]
    counts = [len(p.read_text().splitlines()) for p in sorted(tmp_path.iterdir())]
    assert all(c <= 3 for c in counts) and sum(counts) == 10 - 3  # the oldest 3 dropped
    for p in tmp_path.iterdir():
        for line in p.read_text().splitlines():
            json.loads(line)


def test_append_by_default_truncate_for_replay(tmp_path: Path) -> None:
    path = tmp_path / "p.jsonl"
    path.write_text('{"old": 1}\n')
    with PredictionLog(path) as log:
        log.write(_prediction())
    assert len(path.read_text().splitlines()) == 2
    with PredictionLog(path, append=False) as log:
        log.write(_prediction())
    assert len(path.read_text().splitlines()) == 1


def _awkward_prediction():
    from dataclasses import replace

    rng = np.random.default_rng(12)
    pred = rng.normal(0.0, 1e3, (3, 3)) * np.logspace(-300, 300, 9).reshape(3, 3)
    pred[0] = [np.nan, np.inf, -np.inf]
    pred[1, 0] = -0.0
    return replace(_prediction(n=3), pred_ned_m=pred,
                   pred_body_m=np.array([[1.5, np.nan, 3.25]] * 3, dtype=np.float32),
                   helix_pred_ned_m=np.asfortranarray(pred), kw=float("nan"),
                   k1_per_m=np.float64(2e-3), k2_per_m=np.float32(1e-7),
                   gpws={"time_to_breach_s": float("inf"), "level": np.int64(1)})


def test_lists_give_orjson_the_text_of_its_numpy_path() -> None:
    orjson = pytest.importorskip("orjson")
    rng = np.random.default_rng(13)
    a = rng.normal(0.0, 1.0, (50, 3)) * 10.0 ** rng.integers(-320, 308, (50, 3))
    a[::7] = np.nan
    a[3] = [np.inf, -np.inf, -0.0]
    assert orjson.dumps(a.tolist()) == orjson.dumps(a, option=orjson.OPT_SERIALIZE_NUMPY)


def test_plain_json_fallback_writes_the_values_orjson_writes(tmp_path: Path) -> None:
    import pickle
    import subprocess
    import sys

    pytest.importorskip("orjson")
    blob = tmp_path / "pred.pickle"
    blob.write_bytes(pickle.dumps(_awkward_prediction()))
    code = ("import pickle, sys; sys.modules['orjson'] = None\n"
            "from companion.service import predlog\n"
            "assert not predlog._NAN_AS_NULL\n"
            f"p = pickle.loads(open({str(blob)!r}, 'rb').read())\n"
            "sys.stdout.buffer.write(predlog.prediction_line(p, log_cones=True))\n")
    plain = subprocess.run([sys.executable, "-c", code], capture_output=True, check=True).stdout
    fast = prediction_line(_awkward_prediction(), log_cones=True)
    assert plain.endswith(b"\n") and plain.count(b"\n") == 1
    assert json.loads(plain) == json.loads(fast)
    rec = json.loads(plain)
    assert rec["pred_ned_m"][0] == [None, None, None] and rec["kw"] is None
    assert rec["gpws"] == {"time_to_breach_s": None, "level": 1}
