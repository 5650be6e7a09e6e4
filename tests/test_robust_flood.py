"""A flood of large garbage datagrams on the daemon's UDP port (a buggy or hostile local
sender): the daemon keeps decoding the autopilot's frames, keeps pinging the watchdog,
shows the garbage in its status and still stops promptly on SIGTERM. Before datagrams
were read frame by frame, one 64 KiB datagram of 0xFD bytes cost ~0.15 s, so such a
flood stalled the main loop for seconds."""

from __future__ import annotations

import itertools
import re
import socket
import threading
import time
import types
from pathlib import Path

import pytest
from robust_helpers import DaemonProc, UdpFeeder, free_port, read_records, write_config
from test_link_synth import write_turn_tlog

from companion.link.decode import StreamFramer
from companion.service import daemon

LINK = {"status_interval_s": 0.5, "heartbeat_rate_hz": 10.0}
WATCHDOG_USEC = 3_000_000  # systemd's timeout; the daemon pings every 1.5 s
GARBAGE = (b"\xfd" * 65507, b"\xfe" * 65507)  # the largest UDP datagrams, all magic bytes
FLOOD_HZ = 200.0  # five times the rate that stalled the loop for seconds


class Flooder:
    """Sends ``GARBAGE`` datagrams to ``port`` at ``FLOOD_HZ`` from its own socket until
    stopped; counts what it sent."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = ("127.0.0.1", port)
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period_s = 1.0 / FLOOD_HZ
        next_s = time.monotonic()
        while not self._stop.is_set():
            try:
                self.sock.sendto(GARBAGE[self.sent % 2], self.addr)
                self.sent += 1
            except OSError:
                pass
            next_s += period_s
            self._stop.wait(max(0.0, next_s - time.monotonic()))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


def _garbage_datagrams(d: DaemonProc) -> int:
    for s in reversed(d.statuses()):
        m = re.search(r"garbage \d+ bytes in (\d+) datagrams", s)
        if m:
            return int(m.group(1))
    return 0


class _QueuedLink:
    """A link with ``n`` datagrams waiting."""

    def __init__(self, n: int) -> None:
        self.queued = [GARBAGE[k % 2] for k in range(n)]
        self.rx_ns = None

    def read(self, _now_s: float) -> bytes:
        return self.queued.pop(0) if self.queued else b""

    def accept_sender(self) -> None:
        raise AssertionError("a sender of garbage is no peer")


class _Engine:
    predictions = 0
    out = ()

    def handle(self, frame, rx_us: int) -> None:
        raise AssertionError("no frame in garbage")

    def write_log(self) -> None:
        pass


def test_a_pass_reads_the_link_for_its_time_budget_and_leaves_the_rest_queued(
        monkeypatch) -> None:
    """However slow each datagram is to handle (here 5 ms of a fake clock per read), one
    pass of the main loop reads for ``READ_BUDGET_S`` and then returns to the watchdog,
    signals and heartbeats; what it did not read stays queued for the next pass."""
    now_s = [100.0]
    step_s = 0.005

    def monotonic() -> float:
        return now_s[0]

    framer = StreamFramer()
    feed = framer.feed_datagram

    def slow_feed(data: bytes):
        now_s[0] += step_s
        return feed(data)

    monkeypatch.setattr(daemon, "time", types.SimpleNamespace(
        monotonic=monotonic, monotonic_ns=lambda: int(now_s[0] * 1e9)))
    framer.feed_datagram = slow_feed
    d = daemon.Daemon.__new__(daemon.Daemon)
    d.link, d.framer, d.engine = _QueuedLink(200), framer, _Engine()
    d._datagrams, d._stamped, d._batches, d.link_reads = True, False, None, 0
    d._read_link()
    read = 200 - len(d.link.queued)
    assert 1 <= read <= daemon.READ_BUDGET_S / step_s + 1
    assert framer.counters.garbage_datagrams == read
    d._read_link()
    assert 200 - len(d.link.queued) == 2 * read


@pytest.mark.slow
def test_a_flood_of_large_garbage_datagrams_does_not_stall_the_daemon(tmp_path: Path) -> None:
    write_turn_tlog(tmp_path / "turn.tlog", duration_s=8.0)
    records = read_records(tmp_path / "turn.tlog")
    port = free_port()
    cfg = write_config(tmp_path / "c.yaml", link=LINK)
    d = DaemonProc(tmp_path, cfg, f"udpin:127.0.0.1:{port}", watchdog_usec=WATCHDOG_USEC)
    feeder = UdpFeeder(port)
    flooder = None
    try:
        assert d.wait_for(d.ready, 20), "\n".join(d.stderr)
        player = threading.Thread(target=feeder.play, args=(records,), daemon=True)
        player.start()  # 8 s of flight at its own pace
        assert d.wait_for(lambda: feeder.of_type("TRAJECTORY_REPRESENTATION_WAYPOINTS"), 10)
        flood_start = time.monotonic()
        flooder = Flooder(port)
        time.sleep(3.0)
        flooder.stop()
        flood_end = time.monotonic()
        assert flooder.sent > 0.5 * FLOOD_HZ * 3.0
        during = [m for t, m in feeder.received if flood_start + 0.5 <= t <= flood_end
                  and m.get_type() == "TRAJECTORY_REPRESENTATION_WAYPOINTS"]
        # 20 Hz outputs: ~50 in that 2.5 s; a stalled loop sends none
        assert len(during) >= 10, len(during)
        assert d.wait_for(lambda: feeder.of_type("TRAJECTORY_REPRESENTATION_WAYPOINTS",
                                                 since=flood_end + 0.5), 5)
        assert d.wait_for(lambda: _garbage_datagrams(d) >= 0.5 * flooder.sent, 5), \
            d.statuses()[-1:]
        pings = [t for t, data in list(d.datagrams) if b"WATCHDOG=1" in data
                 and flood_start - 1.5 <= t <= flood_end + 1.5]
        marks = [flood_start, *pings, flood_end]
        gaps_s = [b - a for a, b in itertools.pairwise(marks)]
        assert max(gaps_s) < WATCHDOG_USEC * 1e-6, gaps_s  # systemd would have killed it
        player.join(15)

        flooder = Flooder(port)  # SIGTERM in the middle of a flood
        time.sleep(1.0)
        t0 = time.monotonic()
        d.proc.terminate()
        rc = d.proc.wait(10)
        assert time.monotonic() - t0 < 3.0
        assert rc == 0
    finally:
        if flooder is not None:
            flooder.stop()
        feeder.close()
        d.stop()
    assert "Traceback" not in "\n".join(d.stderr)
