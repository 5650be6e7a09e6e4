"""Time bases: the autopilot's IMU clock, regularised, and the other messages mapped onto it.

The core runs on HIGHRES_IMU ``time_usec``. That stamp is either time since boot or
UNIX time; we tell by magnitude (``UNIX_THRESHOLD_US``, 2001-09-09: no autopilot stays
up 31 years). Some autopilots stamp HIGHRES_IMU when they send it, not when the IMU
sampled, so the stamps jitter around a uniform sample clock. ``ImuClock`` replaces
them by a regularised clock, t_k = t_{k-1} + T, steered by an alpha-beta tracking loop
(least-squares line fit at start-up, fading to fixed small gains), so the jitter
reaches neither the interpolation of attitude and position at t0 nor the output ticks.
It also detects what must reset the pipeline: time going backwards (an autopilot
reboot), gaps (lost samples, a link outage), a change of time base. ``ImuRateCheck``
tells a stream at another rate than the configured one, which the clock cannot follow.

``BootClockMap`` maps ``time_boot_ms`` of ATTITUDE / LOCAL_POSITION_NED onto the IMU
base: the identity (x1000) when the IMU stamps are boot time; with UNIX IMU stamps the
offset is estimated from receive times (minimum transport delay over a window).
"""

from __future__ import annotations

import enum
import math

UNIX_THRESHOLD_US = 1_000_000_000_000_000
# The largest stamp taken as a time (2255-06-05 UNIX; float seconds still resolve 1 us):
# above it a stamp is absurd, rejected by the decoder
MAX_TIME_US = 1 << 53


class ClockEvent(enum.Enum):
    """What an IMU stamp says about the clock. Anything but OK resets the pipeline."""

    OK = "ok"
    FIRST = "first"  # first sample since start or reset
    BACKWARDS = "backwards"  # time went backwards: autopilot reboot or log splice
    GAP = "gap"  # more than max_gap_s without a sample
    BASE_CHANGED = "base_changed"  # boot time <-> UNIX time


_OK = ClockEvent.OK


def is_unix_time_us(time_us: int) -> bool:
    return time_us >= UNIX_THRESHOLD_US


class ImuClock:
    """Regularised IMU sample clock with reset detection.

    ``update(stamp_us)`` returns ``(event, t_us)``: ``t_us`` is the regularised time of
    this sample (the raw stamp when ``regularise`` is false). ``dropped`` counts samples
    missing within tolerated gaps; ``error_us`` is the last stamp minus the clock.
    """

    def __init__(self, rate_hz: float, *, max_gap_s: float = 0.1, max_jitter_s: float = 0.002,
                 regularise: bool = True, alpha: float = 0.01) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        if not max_gap_s > 0:
            raise ValueError(f"max_gap_s must be > 0, got {max_gap_s}")
        if not max_jitter_s >= 0:
            raise ValueError(f"max_jitter_s must be >= 0, got {max_jitter_s}")
        if not 0 < alpha < 1:
            raise ValueError(f"alpha must be within (0, 1), got {alpha}")
        self.nominal_period_us = 1e6 / rate_hz
        self._period_max_us = 1.05 * self.nominal_period_us
        self._period_min_us = 0.95 * self.nominal_period_us
        self.max_gap_us = max_gap_s * 1e6
        self.max_jitter_us = max_jitter_s * 1e6
        self.regularise = regularise
        self.alpha = alpha
        self.beta = alpha * alpha / (2.0 - alpha)  # Benedict-Bordner
        n = 1
        while (2.0 * (2 * n + 1) / ((n + 1) * (n + 2)) > alpha
               or 6.0 / ((n + 1) * (n + 2)) > self.beta):
            n += 1
        self._n_steady = n  # from this sample on the steady gains apply
        self.dropped = 0
        self.error_us = 0.0
        self.unix = False
        self.reset()

    def reset(self) -> None:
        self._t_us: float | None = None
        self._period_us = self.nominal_period_us
        self._n = 0
        self._last_raw = 0

    @property
    def period_us(self) -> float:
        return self._period_us

    def update(self, stamp_us: int) -> tuple[ClockEvent, int]:
        unix = stamp_us >= UNIX_THRESHOLD_US
        t_us = self._t_us
        if t_us is None:
            self.unix = unix
            return self._start(stamp_us, ClockEvent.FIRST)
        if unix != self.unix:
            self.unix = unix
            return self._start(stamp_us, ClockEvent.BASE_CHANGED)
        since = stamp_us - t_us
        period = self._period_us
        jitter = self.max_jitter_us
        if since < -jitter or (not self.regularise and since <= 0):
            return self._start(stamp_us, ClockEvent.BACKWARDS)
        if since > self.max_gap_us:
            return self._start(stamp_us, ClockEvent.GAP)
        self._last_raw = stamp_us
        if since > period + jitter:  # samples lost within a tolerated gap
            steps = max(1, round(since / period))
            self.dropped += steps - 1
        else:
            steps = 1
        if not self.regularise:
            self._t_us = float(stamp_us)
            return _OK, stamp_us
        predicted = t_us + steps * period
        err = stamp_us - predicted
        if err < -jitter:  # early beyond the tolerance: do not let it drag the clock back
            err = -jitter
        self.error_us = err
        n = self._n
        if n < self._n_steady:
            # alpha-beta gains: a least-squares line through all samples so far
            # (expanding memory) until they fall to the steady gains.
            a_ls = 2.0 * (2 * n + 1) / ((n + 1) * (n + 2))
            b_ls = 6.0 / ((n + 1) * (n + 2))
            a = a_ls if a_ls > self.alpha else self.alpha
            b = b_ls if b_ls > self.beta else self.beta
            self._n = n + 1
        else:
            a, b = self.alpha, self.beta
        t_new = predicted + a * err
        floor = t_us + 0.5 * period  # the clock never stalls or runs backwards
        t_us = t_new if t_new > floor else floor
        self._t_us = t_us
        period += b * err / steps
        if period > self._period_max_us:
            period = self._period_max_us
        elif period < self._period_min_us:
            period = self._period_min_us
        self._period_us = period
        return _OK, round(t_us)

    def _start(self, stamp_us: int, event: ClockEvent) -> tuple[ClockEvent, int]:
        self.reset()
        self._t_us = float(stamp_us)
        self._last_raw = stamp_us
        self._n = 1
        return event, stamp_us


class ImuRateCheck:
    """The rate of the HIGHRES_IMU stream from its own stamps, against the configured one.

    The smoother's gains and the clock are made for ``rate_hz``. A faster stream runs
    ahead of the clock (its period may move 5 %) and reads as time going backwards every
    few samples; a much slower one as lost samples filled in. ``update(stamp_us)``, once
    per sample taken, counts samples over windows of ``window_s`` of stamps; two windows
    in a row outside [``low_ratio``, ``high_ratio``] x ``rate_hz`` make ``mismatch``
    true, one window within it false again. Returns True when ``mismatch`` changed. A
    stamp going back or jumping ahead by more than a window starts a new window."""

    def __init__(self, rate_hz: float, *, window_s: float = 0.5, low_ratio: float = 0.7,
                 high_ratio: float = 1.1) -> None:
        self.rate_hz = rate_hz
        self.measured_hz: float | None = None
        self.mismatch = False
        self._window_us = window_s * 1e6
        self._low_hz, self._high_hz = low_ratio * rate_hz, high_ratio * rate_hz
        self._start_us: int | None = None
        self._last_us = 0
        self._n = 0
        self._off = 0  # windows in a row off the rate

    def update(self, stamp_us: int) -> bool:
        start, last = self._start_us, self._last_us
        self._last_us = stamp_us
        if start is None or stamp_us <= last or stamp_us - last > self._window_us:
            self._start_us, self._n = stamp_us, 0
            return False
        self._n += 1
        span = stamp_us - start
        if span < self._window_us:
            return False
        hz = self._n * 1e6 / span
        self.measured_hz = hz
        self._start_us, self._n = stamp_us, 0
        was = self.mismatch
        if self._low_hz <= hz <= self._high_hz:
            self._off = 0
            self.mismatch = False
        else:
            self._off += 1
            if self._off >= 2:
                self.mismatch = True
        return self.mismatch is not was


class BootClockMap:
    """``time_boot_ms`` -> IMU time base (µs).

    Boot-time IMU stamps: the same clock, t = 1000 ms. UNIX IMU stamps: t = 1000 ms +
    offset, offset = max(imu - rx) - max(boot - rx) over the last ``window_s``: each
    stream's stamp minus its receive time at its smallest transport delay, which a link
    reaches often and a late datagram (a busy sender, a queue) never lowers; ``None``
    until both streams were seen. The offset moves as smaller delays are seen and old
    ones leave the window; ``moved_us`` adds up how far since the caller last took it
    (``take_moved_us``), so that times mapped before can be moved with it."""

    def __init__(self, window_s: float = 10.0) -> None:
        self.window_us = int(window_s * 1e6)
        self.reset()

    def reset(self) -> None:
        self._unix = False
        # per stream, over the previous and the current half window
        self._imu_max: list[float] = [-math.inf, -math.inf]
        self._boot_max: list[float] = [-math.inf, -math.inf]
        self._bucket_start: int | None = None
        self._offset_us: int | None = 0
        self.moved_us = 0

    def _roll(self, rx_us: int) -> None:
        if self._bucket_start is None:
            self._bucket_start = rx_us
        elif rx_us - self._bucket_start >= self.window_us // 2:
            self._bucket_start = rx_us
            self._imu_max = [self._imu_max[1], -math.inf]
            self._boot_max = [self._boot_max[1], -math.inf]

    def observe_imu(self, imu_raw_us: int, unix: bool, rx_us: int) -> None:
        if unix != self._unix:
            self.reset()
            self._unix = unix
            self._offset_us = None if unix else 0
        if not unix:
            return
        self._roll(rx_us)
        d = imu_raw_us - rx_us
        if d > self._imu_max[1]:
            self._imu_max[1] = d
            self._update()

    def observe_boot(self, boot_ms: int, rx_us: int) -> None:
        if not self._unix:
            return
        self._roll(rx_us)
        d = boot_ms * 1000 - rx_us
        if d > self._boot_max[1]:
            self._boot_max[1] = d
            self._update()

    def _update(self) -> None:
        imu = max(self._imu_max)
        boot = max(self._boot_max)
        if imu != -math.inf and boot != -math.inf:
            offset = int(imu - boot)
            if self._offset_us is not None:
                self.moved_us += offset - self._offset_us
            self._offset_us = offset

    def take_moved_us(self) -> int:
        """How far the offset moved since the last call (0 if it did not)."""
        moved, self.moved_us = self.moved_us, 0
        return moved

    def observe_boot_to_imu_us(self, boot_ms: int, rx_us: int) -> int | None:
        """``observe_boot`` then ``to_imu_us`` of the same message, in one call."""
        if self._unix:
            self.observe_boot(boot_ms, rx_us)
        offset = self._offset_us
        return None if offset is None else boot_ms * 1000 + offset

    def to_imu_us(self, boot_ms: int) -> int | None:
        if self._offset_us is None:
            return None
        return boot_ms * 1000 + self._offset_us
