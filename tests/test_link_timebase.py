"""IMU time base: boot vs UNIX stamps, jumps, reboots, gaps, and the regularised clock."""

from __future__ import annotations

import numpy as np
import pytest

from companion.link.timebase import BootClockMap, ClockEvent, ImuClock, is_unix_time_us

T_US = 5000  # 200 Hz


def _run(clock: ImuClock, stamps) -> list[tuple[ClockEvent, int]]:
    return [clock.update(int(s)) for s in stamps]


@pytest.mark.parametrize(("stamp", "unix"), [
    (60_000_000, False),                 # one minute after boot
    (400 * 86400 * 10**6, False),        # 400 days of uptime
    (1_767_225_600_000_000, True),       # 2026-01-01 UNIX
    (1_000_000_000_000_000, True),       # the threshold, 2001-09-09
])
def test_boot_or_unix_by_magnitude(stamp: int, unix: bool) -> None:
    assert is_unix_time_us(stamp) is unix
    clock = ImuClock(200.0)
    assert clock.update(stamp) == (ClockEvent.FIRST, stamp)
    assert clock.unix is unix


def test_uniform_stamps_pass_through_exactly() -> None:
    clock = ImuClock(200.0)
    stamps = 60_000_000 + T_US * np.arange(2000)
    out = _run(clock, stamps)
    assert out[0][0] is ClockEvent.FIRST
    assert all(e is ClockEvent.OK for e, _ in out[1:])
    assert [t for _, t in out] == stamps.tolist()


def test_unix_stamps_pass_through_exactly() -> None:
    stamps = 1_767_225_600_000_000 + T_US * np.arange(500)
    out = _run(ImuClock(200.0), stamps)
    assert [t for _, t in out] == stamps.tolist()


@pytest.mark.parametrize(("jump_us", "event"), [
    (-30_000_000, ClockEvent.BACKWARDS),   # autopilot reboot: boot time restarts
    (-20_000, ClockEvent.BACKWARDS),        # a log spliced 20 ms back
    (150_000, ClockEvent.GAP),              # 150 ms outage > max_gap_s 0.1
    (1_767_225_600_000_000, ClockEvent.BASE_CHANGED),  # switched to UNIX time
])
def test_jumps_are_events_and_restart_the_clock_at_the_new_stamp(jump_us, event) -> None:
    clock = ImuClock(200.0, max_gap_s=0.1)
    stamps = list(60_000_000 + T_US * np.arange(100))
    _run(clock, stamps)
    new = stamps[-1] + jump_us
    assert clock.update(new) == (event, new)
    assert clock.update(new + T_US) == (ClockEvent.OK, new + T_US)


def test_short_gap_is_bridged_and_the_lost_samples_counted() -> None:
    clock = ImuClock(200.0, max_gap_s=0.1)
    stamps = list(60_000_000 + T_US * np.arange(100))
    stamps += [stamps[-1] + 4 * T_US + T_US * k for k in range(100)]  # 3 samples lost
    out = _run(clock, stamps)
    assert all(e is ClockEvent.OK for e, _ in out[1:])
    assert clock.dropped == 3
    assert max(abs(t - s) for (_, t), s in zip(out, stamps, strict=True)) <= 1


def test_regularised_clock_removes_send_time_jitter() -> None:
    """Stamps = true uniform sample times (slightly off nominal rate) + send delay
    jitter: the regularised clock is within a small fraction of the jitter of the
    true times (up to the mean delay, which no clock can know)."""
    rng = np.random.default_rng(7)
    n = 20000
    true = 60_000_000 + 5000.25 * np.arange(n)  # the IMU runs 50 ppm slow
    for jitter_us in (100.0, 500.0, 1000.0):
        stamps = np.round(true + jitter_us * np.abs(rng.standard_normal(n))).astype(np.int64)
        out = np.array([t for _, t in _run(ImuClock(200.0, alpha=0.01, max_jitter_s=0.005),
                                                stamps)])
        err = (out - true)[2000:]
        raw = (stamps - true)[2000:]
        centred = err - err.mean()
        assert np.std(centred) < np.std(raw) / 8
        assert np.max(np.abs(centred)) < 0.5 * np.max(np.abs(raw - raw.mean()))
        assert abs(err.mean() - raw.mean()) < 0.05 * jitter_us + 2


def test_without_regularisation_the_stamps_are_kept() -> None:
    rng = np.random.default_rng(3)
    stamps = (60_000_000 + T_US * np.arange(300)
              + rng.integers(0, 400, 300)).astype(np.int64)
    out = _run(ImuClock(200.0, regularise=False), stamps)
    assert [t for _, t in out] == stamps.tolist()


def test_constructor_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        ImuClock(0.0)
    with pytest.raises(ValueError, match="alpha"):
        ImuClock(200.0, alpha=1.5)


def test_boot_ms_is_the_imu_clock_when_imu_is_boot_time() -> None:
    m = BootClockMap()
    m.observe_imu(60_000_000, unix=False, rx_us=5)
    assert m.to_imu_us(60_020) == 60_020_000


def test_boot_ms_is_mapped_onto_unix_imu_stamps_by_the_least_delay() -> None:
    rng = np.random.default_rng(11)
    boot_at_unix_us = 1_767_225_600_000_000
    m = BootClockMap(window_s=10.0)
    assert m.to_imu_us(0) == 0  # boot-time default before any IMU
    m.observe_imu(boot_at_unix_us + 60_000_000, unix=True, rx_us=0)
    assert m.to_imu_us(60_000) is None  # no boot-time message seen yet
    for k in range(2000):  # 10 s: IMU at 200 Hz, attitude every 4th
        t_true = 60_000_000 + 5000 * k
        rx = t_true + 3000 + int(rng.integers(0, 2000))  # 3..5 ms transport delay
        m.observe_imu(boot_at_unix_us + t_true, unix=True, rx_us=rx)
        if k % 4 == 0:
            rx_att = t_true + 3000 + int(rng.integers(0, 2000))
            m.observe_boot(t_true // 1000, rx_us=rx_att)
    assert abs(m.to_imu_us(70_000) - (boot_at_unix_us + 70_000_000)) < 200


def test_a_late_datagram_does_not_move_the_map() -> None:
    """A sender or a queue that holds one datagram back (here 30 ms, once per stream)
    lengthens that datagram's delay only: the map rests on the smallest delays."""
    boot_at_unix_us = 1_767_225_600_000_000
    m = BootClockMap(window_s=10.0)
    for k in range(1000):
        t_true = 60_000_000 + 5000 * k
        late = 30_000 if k == 500 else 0
        m.observe_imu(boot_at_unix_us + t_true, unix=True, rx_us=t_true + 3000 + late)
        if k % 4 == 0:
            m.observe_boot(t_true // 1000, rx_us=t_true + 3000 + (30_000 if k == 700 else 0))
    assert m.to_imu_us(64_000) == boot_at_unix_us + 64_000_000
    assert m.take_moved_us() == 0  # nor did it move on the way


def test_the_map_moves_when_a_stream_gets_faster_and_says_how_far() -> None:
    boot_at_unix_us = 1_767_225_600_000_000
    m = BootClockMap(window_s=10.0)
    for k in range(800):
        t_true = 60_000_000 + 5000 * k
        m.observe_imu(boot_at_unix_us + t_true, unix=True, rx_us=t_true + 3000)
        if k % 4 == 0:
            m.observe_boot(t_true // 1000, rx_us=t_true + (1000 if k >= 400 else 3000))
    # the attitude stream's delay fell by 2 ms: the map follows (now off by that much,
    # the two streams' least delays no longer equal) and reports the move once
    assert m.to_imu_us(63_000) == boot_at_unix_us + 63_000_000 - 2000
    assert m.take_moved_us() == -2000
    assert m.take_moved_us() == 0


def test_observe_boot_to_imu_us_is_observe_then_map() -> None:
    rng = np.random.default_rng(4)
    for imu_base_us in (0, 1_767_225_600_000_000):  # boot-time and UNIX IMU stamps
        one, two = BootClockMap(window_s=1.0), BootClockMap(window_s=1.0)
        for k in range(600):
            t = 60_000_000 + 5000 * k
            rx = t + int(rng.integers(2000, 6000))
            for m in (one, two):
                m.observe_imu(imu_base_us + t, unix=imu_base_us > 0, rx_us=rx)
            if k % 4 == 0:
                rx_att = t + int(rng.integers(2000, 6000))
                one.observe_boot(t // 1000, rx_us=rx_att)
                assert two.observe_boot_to_imu_us(t // 1000, rx_att) == one.to_imu_us(t // 1000)
