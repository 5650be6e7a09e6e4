"""When the daemon reads the link (companion.service.read_batches): the next tick's sample
expected one output period after the previous tick's, the link read from the lead
before it; a sample that came early widens the lead, irregular ones turn batching off."""

from __future__ import annotations

from companion.service.read_batches import MARGIN_US, WINDOW, ReadBatches

PERIOD_US = 50_000
LEAD_US = 10_000


def _tick(b: ReadBatches, tick_us: int, rx_us: float, early_us: float = 0.0) -> float | None:
    """One output period: the expectation made after the previous tick (the newest
    sample that tick's, at IMU time tick_us - PERIOD_US, received at rx_us - PERIOD_US),
    then the tick's sample arriving ``early_us`` before it was expected."""
    at = b.listen_from_us(rx_us - PERIOD_US, tick_us - PERIOD_US, tick_us)
    b.tick_arrived(rx_us - early_us, tick_us + PERIOD_US)
    return at


def test_the_link_is_read_the_lead_before_the_ticks_sample_is_expected() -> None:
    b = ReadBatches(PERIOD_US, LEAD_US)
    # newest sample: IMU time 1_045_000 received at 7_000_000; the tick at 1_050_000
    assert b.listen_from_us(7_000_000, 1_045_000, 1_050_000) == 7_005_000 - LEAD_US
    # a later sample of the same period does not move the expectation
    assert b.listen_from_us(7_004_000, 1_046_000, 1_050_000) == 7_005_000 - LEAD_US


def test_without_an_imu_stream_the_link_is_read_as_datagrams_come() -> None:
    b = ReadBatches(PERIOD_US, LEAD_US)
    assert b.listen_from_us(None, None, None) is None
    assert b.listen_from_us(7_000_000, 1_045_000, None) is None


def test_ticks_on_time_keep_the_configured_lead() -> None:
    b = ReadBatches(PERIOD_US, LEAD_US)
    for k in range(1, 200):
        assert _tick(b, k * PERIOD_US, 5_000_000 + k * PERIOD_US, early_us=100.0) is not None
    assert b.lead_us == LEAD_US and b.early_ticks == 0 and b.active


def test_a_tick_sample_that_came_early_widens_the_lead_until_it_ages_out() -> None:
    b = ReadBatches(PERIOD_US, LEAD_US)
    _tick(b, PERIOD_US, 5_000_000, early_us=12_000.0)  # before the link was read: it waited
    assert b.early_ticks == 1
    assert b.lead_us == 1.5 * 12_000 + MARGIN_US
    for k in range(2, WINDOW + 1):
        _tick(b, k * PERIOD_US, 5_000_000 + k * PERIOD_US)
    assert b.lead_us == 1.5 * 12_000 + MARGIN_US  # still in the window
    _tick(b, (WINDOW + 1) * PERIOD_US, 5_000_000 + (WINDOW + 1) * PERIOD_US)
    assert b.lead_us == LEAD_US


def test_irregular_tick_samples_turn_batching_off_and_regular_ones_back_on() -> None:
    b = ReadBatches(PERIOD_US, LEAD_US)
    _tick(b, PERIOD_US, 5_000_000, early_us=20_000.0)
    assert not b.active
    assert b.listen_from_us(5_000_000, PERIOD_US, 2 * PERIOD_US) is None
    for k in range(2, WINDOW + 2):
        _tick(b, k * PERIOD_US, 5_000_000 + k * PERIOD_US)
    assert b.active


def test_after_a_reset_or_a_gap_the_tick_is_not_compared_with_another_ticks_expectation(
        ) -> None:
    b = ReadBatches(PERIOD_US, LEAD_US)
    b.listen_from_us(5_000_000, 1_000_000, PERIOD_US * 21)
    # the output that came is not the expected tick's: the next tick is 3 periods on
    b.tick_arrived(4_900_000, PERIOD_US * 24)
    assert b.lead_us == LEAD_US and b.early_ticks == 0
