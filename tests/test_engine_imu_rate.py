"""A HIGHRES_IMU stream at another rate than imu.rate_hz: the smoother's gains and the
sample clock are made for the configured rate, so the service says what is wrong, once,
predicts nothing meanwhile (the outputs say BAD_INPUT or SETTLING), does not flood the
log with the resets the clock makes of it, and recovers when the rate is right again."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest
from test_link_synth import write_turn_tlog

from companion.link.timebase import ImuRateCheck
from companion.service.config import load_config
from companion.service.replay import replay_file

ROOT = Path(__file__).resolve().parents[1]
F16 = ROOT / "config" / "f16.yaml"  # imu.rate_hz 200


def _feed(check: ImuRateCheck, rate_hz: float, seconds: float, t0_us: int = 0) -> list[bool]:
    dt = 1e6 / rate_hz
    return [check.update(t0_us + round(k * dt)) for k in range(round(seconds * rate_hz))]


@pytest.mark.parametrize("rate_hz", [200.0, 190.0, 150.0])
def test_the_configured_rate_and_a_lossy_one_are_no_mismatch(rate_hz: float) -> None:
    check = ImuRateCheck(200.0)
    assert not any(_feed(check, rate_hz, 5.0)) and not check.mismatch
    assert check.measured_hz == pytest.approx(rate_hz, rel=0.01)


@pytest.mark.parametrize("rate_hz", [400.0, 250.0, 100.0])
def test_two_windows_off_the_rate_are_a_mismatch_one_on_it_ends_it(rate_hz: float) -> None:
    check = ImuRateCheck(200.0)
    changes = _feed(check, rate_hz, 0.8)  # one window (0.5 s): not yet
    assert not any(changes) and not check.mismatch
    changes = _feed(check, rate_hz, 0.5, t0_us=800_000)
    assert changes.count(True) == 1 and check.mismatch
    assert check.measured_hz == pytest.approx(rate_hz, rel=0.02)
    changes = _feed(check, 200.0, 1.5, t0_us=1_300_000)
    assert changes.count(True) == 1 and not check.mismatch


def test_a_stamp_going_back_or_far_ahead_starts_a_new_window() -> None:
    check = ImuRateCheck(200.0)
    _feed(check, 200.0, 0.45)
    check.update(10_000_000)  # 9.5 s ahead: not 200 Hz over 10 s of stamps
    _feed(check, 200.0, 0.45, t0_us=10_005_000)
    check.update(5_000)  # a reboot
    _feed(check, 200.0, 3.0, t0_us=10_000)
    assert not check.mismatch and check.measured_hz == pytest.approx(200.0, rel=0.01)


def _replay(tmp: Path, *logs: Path) -> list[dict]:
    data = b"".join(p.read_bytes() for p in logs)  # later logs restart the clock: a reboot
    joined = tmp / "joined.tlog"
    joined.write_bytes(data)
    out = tmp / "p.jsonl"
    replay_file(joined, load_config(F16), out)
    return [json.loads(x) for x in out.read_text().splitlines()]


def test_a_stream_twice_the_configured_rate_is_named_once_and_not_predicted_from(
        tmp_path: Path, companion_log: list[str]) -> None:
    fast = tmp_path / "fast.tlog"
    write_turn_tlog(fast, duration_s=6.0, imu_rate_hz=400.0, seed=5)
    lines, messages = _replay(tmp_path, fast), companion_log
    said = [m for m in messages if "degraded: IMU rate" in m]
    assert len(said) == 1 and "400 Hz, imu.rate_hz is 200" in said[0], said
    assert not any(r["status"] == "ok" for r in lines)
    # every few samples the clock sees time going back: one line a second says so
    resets = [m for m in messages if m.startswith("reset: ")]
    assert 1 <= len(resets) <= 8, len(resets)
    assert any("more since the last one logged" in m for m in resets)


def test_a_stream_at_half_the_rate_is_bad_input_until_the_rate_is_right(
        tmp_path: Path, companion_log: list[str]) -> None:
    slow, right = tmp_path / "slow.tlog", tmp_path / "right.tlog"
    write_turn_tlog(slow, duration_s=5.0, imu_rate_hz=100.0, seed=6)
    write_turn_tlog(right, duration_s=5.0, imu_rate_hz=200.0, seed=7)
    lines, messages = _replay(tmp_path, slow, right), companion_log
    half = len(lines) // 2
    first, second = Counter(r["status"] for r in lines[:half]), \
        Counter(r["status"] for r in lines[half:])
    assert first["bad_input"] >= 70 and first["ok"] <= 25, first  # from the 2nd window on
    assert second["ok"] >= 80 and second["bad_input"] <= 25, second
    assert all(r["pred_ned_m"] is None for r in lines if r["status"] == "bad_input")
    assert any("the rate imu.rate_hz says again" in m for m in messages)
