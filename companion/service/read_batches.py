"""When to read the link: not at all for most of an output period, then as inputs come.

Waking for every datagram (200 Hz IMU, 50 Hz attitude and position) costs more than
the work the datagrams bring: each wake-up runs with caches other processes took
meanwhile. Only the HIGHRES_IMU sample of an output tick has to be handled the moment
it arrives. So after an output the inputs wait in the socket (the kernel stamps their
arrival, which is what the pipeline is given), are read together ``lead`` before the
next tick's sample is due, and from then on as they come. Measured on a shared 2-vCPU
VM (bench/README.md): a quarter to a third less CPU, the same latency; the lead
matters, for a process idle right up to the tick's sample wakes slower (at 3 ms the p99
grew by a third or more).

The tick's sample is expected ``period`` after the previous tick's (the IMU clock taken
to run at the receive clock's rate). One that comes before the link is read again
waits; so the lead follows how early the ticks' samples come against that expectation
(the largest of the last ``WINDOW`` ticks, 1.5 times, plus a margin), and from half the
output period on batching is off until they come regularly again. Pure: times in,
times out.
"""

from __future__ import annotations

import collections

WINDOW = 64  # output ticks the lead looks back over (3 s at 20 Hz)
MARGIN_US = 500


def expected_arrival_us(last_imu_rx_us: int, last_imu_t_us: int, next_output_us: int) -> int:
    """When the IMU sample of the tick at IMU time ``next_output_us`` should arrive, on
    the receive clock: from the newest sample's arrival and time, the IMU clock taken to
    run at the receive clock's rate (also the rehearsal's timing)."""
    return last_imu_rx_us + (next_output_us - last_imu_t_us)


class ReadBatches:
    """``listen_from_us(...)``: from when to read the link (None: read as it comes);
    ``tick_arrived(...)``: an output tick's IMU sample arrived."""

    def __init__(self, output_period_us: int, min_lead_us: float) -> None:
        self.period_us = int(output_period_us)
        self.min_lead_us = float(min_lead_us)
        self.lead_us = self.min_lead_us
        self._early_us: collections.deque[float] = collections.deque(maxlen=WINDOW)
        self._expected: tuple[int, float] | None = None  # (tick IMU time, expected rx)
        self.early_ticks = 0  # tick samples that came before the link was read again

    @property
    def active(self) -> bool:
        """False while the ticks' samples come too irregularly for batching to pay."""
        return self.lead_us < 0.5 * self.period_us

    def listen_from_us(self, last_imu_rx_us: int | None, last_imu_t_us: int | None,
                       next_output_us: int | None) -> float | None:
        """Receive-clock time from which the link is to be read for the tick at IMU
        time ``next_output_us``, given the newest IMU sample's arrival and time; None
        when the link is to be read as datagrams come (no stream yet, batching off)."""
        if last_imu_rx_us is None or last_imu_t_us is None or next_output_us is None:
            self._expected = None
            return None
        expected = self._expected
        if expected is None or expected[0] != next_output_us:
            expected = (next_output_us,
                        expected_arrival_us(last_imu_rx_us, last_imu_t_us, next_output_us))
            self._expected = expected
        if not self.active:
            return None
        return expected[1] - self.lead_us

    def tick_arrived(self, rx_us: float, next_output_us: int | None) -> None:
        """An output tick's sample arrived at ``rx_us``, and the next tick is now at
        ``next_output_us``: if that tick was the one expected (the next is one period
        on; not after a reset or a gap), how early it came moves the lead."""
        expected = self._expected
        if expected is None or next_output_us != expected[0] + self.period_us:
            return
        early = expected[1] - rx_us
        if early > self.lead_us:
            self.early_ticks += 1
        self._early_us.append(early)
        self.lead_us = max(self.min_lead_us, 1.5 * max(self._early_us) + MARGIN_US)
        self._expected = None
