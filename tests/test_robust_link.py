"""Link loss and reconnect, with real transports: a serial device (a pty, reached through
a /dev symlink so it can come back) that vanishes, a TCP server that resets the
connection and then refuses for a while, a UDP peer that goes away. The daemon keeps
running, says so (sd_notify STATUS, log), does not spin while the link is down (its CPU
time stays low), reopens the link with backoff and predicts again."""

from __future__ import annotations

import os
import select
import socket
import struct
import threading
import time
import tty
from pathlib import Path

import psutil
import pytest
from robust_helpers import DaemonProc, UdpFeeder, free_port, read_records, write_config
from test_link_synth import write_turn_tlog

pytestmark = pytest.mark.slow

LINK = {"reconnect_initial_s": 0.1, "reconnect_max_s": 1.0, "status_interval_s": 0.5,
        "heartbeat_rate_hz": 10.0}
CPU_BOUND = 0.15  # CPU seconds per wall second while the link is down: a behaviour bound


def _cpu_s(pid: int) -> float:
    t = psutil.Process(pid).cpu_times()
    return t.user + t.system


def _records(tmp: Path, duration_s: float = 6.0) -> list[tuple[int, bytes]]:
    write_turn_tlog(tmp / "turn.tlog", duration_s=duration_s)
    return read_records(tmp / "turn.tlog")


class Pty:
    """A pty whose slave is reachable as ``link`` (a symlink under /dev); the master side
    plays records and drains what the daemon writes."""

    def __init__(self, link: Path) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.slave_path = os.ttyname(slave)
        os.close(slave)
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(self.slave_path)
        self.received = bytearray()
        self._stop = False
        self._t = threading.Thread(target=self._drain, daemon=True)
        self._t.start()

    def _drain(self) -> None:
        while not self._stop:
            try:
                r, _, _ = select.select([self.master], [], [], 0.1)
                if r:
                    self.received += os.read(self.master, 65536)
            except OSError:
                return

    def play(self, records, speed: float) -> None:
        t_first, start = records[0][0], time.monotonic()
        for stamp, raw in records:
            delay = start + (stamp - t_first) * 1e-6 / speed - time.monotonic()
            if delay > 0.002:
                time.sleep(delay)
            try:
                os.write(self.master, raw)
            except OSError:
                return

    def close(self) -> None:
        self._stop = True
        self._t.join(1)
        os.close(self.master)


@pytest.mark.skipif(not os.access("/dev", os.W_OK),
                    reason="link URLs of serial devices start with /dev/: needs a symlink there")
def test_a_serial_device_that_vanishes_is_reopened_when_it_comes_back(tmp_path: Path) -> None:
    records = _records(tmp_path)
    link = Path(f"/dev/companion-test-{os.getpid()}")
    cfg = write_config(tmp_path / "c.yaml", link=LINK)
    pty = Pty(link)
    d = DaemonProc(tmp_path, cfg, f"{link},115200")
    try:
        assert d.wait_for(d.ready, 20)
        pty.play(records[: len(records) // 2], 2.0)
        assert d.wait_for(lambda: any("prediction ok" in s for s in d.statuses()), 10)
        pty.close()  # the device vanishes
        lost_at = time.monotonic()
        assert d.wait_for(lambda: d.log_has("lost"), 5), d.stderr[-10:]
        assert d.wait_for(lambda: any("down" in s.lower() for s in d.statuses()), 5)
        cpu0, t0 = _cpu_s(d.proc.pid), time.monotonic()
        time.sleep(2.0)
        cpu_rate = (_cpu_s(d.proc.pid) - cpu0) / (time.monotonic() - t0)
        assert cpu_rate < CPU_BOUND, cpu_rate
        assert d.proc.poll() is None
        n_fail = sum("reconnect attempt" in line for line in d.stderr)
        assert 1 <= n_fail <= 12  # backoff: a few attempts in 2+ s, not a busy loop
        pty = Pty(link)  # it comes back
        back_at = time.monotonic()
        assert d.wait_for(lambda: d.log_has("reconnected"), 5), d.stderr[-10:]
        reconnect_s = time.monotonic() - back_at
        assert reconnect_s < 1.5  # at most reconnect_max_s (1 s) * 1.25 plus a loop pass
        n_ok = sum("prediction ok" in s for s in d.statuses())
        pty.play(records[len(records) // 2:], 2.0)
        assert d.wait_for(lambda: sum("prediction ok" in s for s in d.statuses()) > n_ok, 5)
        print(f"serial: down {back_at - lost_at:.2f} s, reconnected {reconnect_s:.3f} s "
              f"after the device came back; CPU while down {cpu_rate:.3f} s/s")
    finally:
        pty.close()
        assert d.stop() == 0
        link.unlink(missing_ok=True)


def _predictions(d: DaemonProc) -> int:
    """The prediction count of the newest sd_notify STATUS."""
    for s in reversed(d.statuses()):
        if "predictions " in s:
            return int(s.split("predictions ")[1].split(",")[0])
    return 0


class TcpServer:
    """An autopilot on TCP: accepts, plays records, then resets (RST) or closes."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.listen()
        self.accepted: list[float] = []

    def listen(self) -> None:
        self.srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.srv.bind(("127.0.0.1", self.port))
        self.srv.listen(1)
        self.srv.settimeout(10)

    def accept(self) -> socket.socket:
        conn, _ = self.srv.accept()
        self.accepted.append(time.monotonic())
        conn.setblocking(True)
        return conn

    @staticmethod
    def reset(conn: socket.socket) -> None:
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        conn.close()

    @staticmethod
    def play(conn: socket.socket, records, speed: float) -> None:
        t_first, start = records[0][0], time.monotonic()
        for stamp, raw in records:
            delay = start + (stamp - t_first) * 1e-6 / speed - time.monotonic()
            if delay > 0.002:
                time.sleep(delay)
            conn.sendall(raw)


def test_a_tcp_reset_and_a_refusing_server_are_survived_with_backoff(tmp_path: Path) -> None:
    records = _records(tmp_path, 4.0)
    port = free_port(socket.SOCK_STREAM)
    server = TcpServer(port)
    cfg = write_config(tmp_path / "c.yaml", link=LINK)
    d = DaemonProc(tmp_path, cfg, f"tcp:127.0.0.1:{port}")
    times = []
    try:
        conn = server.accept()
        assert d.wait_for(d.ready, 20)
        for cycle in range(3):
            server.play(conn, records[:300], 4.0)
            t_reset = time.monotonic()
            if cycle == 1:
                conn.shutdown(socket.SHUT_RDWR)  # an orderly close (FIN) this time
                conn.close()
            else:
                server.reset(conn)
            conn = server.accept()
            times.append(server.accepted[-1] - t_reset)
        # all three reconnects done (the third open may still be running after accept())
        assert d.wait_for(lambda: sum("reconnected after" in x for x in d.stderr) == 3, 5)
        # the server goes away for 2 s: connects are refused, retried with backoff
        server.srv.close()
        server.reset(conn)
        cpu0, t0 = _cpu_s(d.proc.pid), time.monotonic()
        time.sleep(2.0)
        cpu_rate = (_cpu_s(d.proc.pid) - cpu0) / (time.monotonic() - t0)
        server.listen()
        t_back = time.monotonic()
        conn = server.accept()
        back_s = server.accepted[-1] - t_back
        failed = sum("reconnect attempt" in line for line in d.stderr)
        assert 1 <= failed <= 10 and cpu_rate < CPU_BOUND, (failed, cpu_rate)
        assert all(t < 1.0 for t in times), times  # the first retry comes after ~0.1 s
        assert back_s < 1.5
        assert any("down" in s.lower() for s in d.statuses())
        before = _predictions(d)
        server.play(conn, records[300:900], 4.0)
        assert d.wait_for(lambda: _predictions(d) > before + 5, 5), d.statuses()[-3:]
        # the STATUS is periodic (0.5 s): the newest may predate the 4th reconnect
        assert d.wait_for(lambda: any("reconnects 4" in s for s in d.statuses()), 5), \
            d.statuses()[-3:]
        print(f"tcp: reconnect after reset/close {[round(t, 3) for t in times]} s; after a "
              f"2 s refusal {back_s:.3f} s; CPU while down {cpu_rate:.3f} s/s")
        conn.close()
    finally:
        assert d.stop() == 0
        server.srv.close()


def test_a_udp_peer_that_goes_away_is_a_silent_link_reported_once(tmp_path: Path) -> None:
    records = _records(tmp_path, 8.0)
    port = free_port()
    cfg = write_config(tmp_path / "c.yaml", link=LINK)
    d = DaemonProc(tmp_path, cfg, f"udpin:127.0.0.1:{port}")
    feeder = UdpFeeder(port)
    try:
        assert d.wait_for(d.ready, 20)
        n = len(records)
        feeder.play(records[: n // 3], 2.0)
        active = feeder.of_type("HEARTBEAT")
        assert active and active[-1].system_status == 4  # MAV_STATE_ACTIVE
        silent_at = time.monotonic()
        cpu0 = _cpu_s(d.proc.pid)
        time.sleep(2.0)  # the peer went away
        cpu_rate = (_cpu_s(d.proc.pid) - cpu0) / (time.monotonic() - silent_at)
        texts = [m.text for m in feeder.of_type("STATUSTEXT", silent_at)]
        assert texts.count("companion: degraded (link silent)") == 1, texts
        hb = feeder.of_type("HEARTBEAT", silent_at + 1.0)
        assert hb and all(m.system_status == 5 for m in hb)  # MAV_STATE_CRITICAL
        assert cpu_rate < CPU_BOUND
        back = time.monotonic()
        t = threading.Thread(target=feeder.play, args=(records[2 * n // 3:], 2.0), daemon=True)
        t.start()

        def first(name, pred):
            return next((tm for tm, m in list(feeder.received)
                         if tm >= back and m.get_type() == name and pred(m)), None)

        ok_at = d.wait_for(lambda: first("TRAJECTORY_REPRESENTATION_WAYPOINTS",
                                         lambda m: m.valid_points > 0), 5)
        hb_at = d.wait_for(lambda: first("HEARTBEAT", lambda m: m.system_status == 4), 5)
        assert ok_at is not None and hb_at is not None
        assert ok_at - back < 1.0 and hb_at - back < 1.0, (ok_at - back, hb_at - back)
        t.join(10)
        print(f"udp: predicting again {ok_at - back:.3f} s, ACTIVE {hb_at - back:.3f} s after "
              f"data returned; CPU while silent {cpu_rate:.3f} s/s")
    finally:
        feeder.close()
        assert d.stop() == 0


def test_backoff_doubles_with_jitter_up_to_its_bound() -> None:
    import random

    from companion.link.reconnect import Backoff

    b = Backoff(0.1, 5.0, random.Random(4))
    delays = [b.next_delay_s() for _ in range(12)]
    for k, d in enumerate(delays):
        base = min(5.0, 0.1 * 2**k)
        assert 0.75 * base <= d <= min(5.0, 1.25 * base), (k, d)
    assert max(delays) <= 5.0 and delays[-1] >= 3.75
    assert len({round(d, 6) for d in delays[-4:]}) == 4  # jittered, not in step
    b.reset()
    assert b.next_delay_s() <= 0.125


def test_a_udp_listener_stops_sending_to_a_peer_silent_past_its_timeout() -> None:
    """udpin answers every address it has heard from; one silent for
    ``udp_peer_timeout_s`` is dropped (the last one heard always stays), and comes back
    with its next datagram."""
    from companion.link.connection import open_link

    port = free_port()
    link = open_link(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191,
                     udp_peer_timeout_s=0.3)
    peers = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    try:
        for p in peers:
            p.bind(("127.0.0.1", 0))
            p.settimeout(0.2)

        def heard(p: socket.socket) -> bool:
            try:
                return p.recv(64) == b"out"
            except TimeoutError:
                return False

        def hear_from(p: socket.socket) -> None:
            p.sendto(b"\x00", ("127.0.0.1", port))
            deadline = time.monotonic() + 2.0
            while not link.read() and time.monotonic() < deadline:
                time.sleep(0.01)
            link.accept_sender()  # as the daemon does once it found a frame in it

        hear_from(peers[0])
        hear_from(peers[1])
        link.write(b"out")
        assert heard(peers[0]) and heard(peers[1])
        time.sleep(0.4)
        hear_from(peers[1])  # peers[0] stays silent past the timeout
        link.write(b"out")
        assert heard(peers[1]) and not heard(peers[0])
        hear_from(peers[0])  # and is back with its next datagram
        link.write(b"out")
        assert heard(peers[0]) and heard(peers[1])
    finally:
        link.close()
        for p in peers:
            p.close()


def test_a_daemon_on_udpin_answers_a_mavlink_peer_and_not_a_sender_of_garbage(
        tmp_path: Path) -> None:
    """A stray datagram (a byte of garbage, a port scan) to our port does not make its
    sender a destination of our output; a sender of valid MAVLink frames is one, and
    gets the HEARTBEAT and the trajectory."""
    port = free_port()
    cfg = write_config(tmp_path / "c.yaml", link=LINK)
    d = DaemonProc(tmp_path, cfg, f"udpin:127.0.0.1:{port}")
    stray = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stray.bind(("127.0.0.1", 0))
    stray.settimeout(0.1)
    feeder = UdpFeeder(port)
    try:
        assert d.wait_for(d.ready, 20), "\n".join(d.stderr)
        for _ in range(5):
            stray.sendto(b"\xfd\x00garbage", ("127.0.0.1", port))
        feeder.play(_records(tmp_path, 3.0), speed=2.0)
        assert d.wait_for(lambda: feeder.of_type("TRAJECTORY_REPRESENTATION_WAYPOINTS"), 10)
        assert feeder.of_type("HEARTBEAT")
        for _ in range(5):
            stray.sendto(b"\x00", ("127.0.0.1", port))
        time.sleep(0.5)  # five heartbeats at 10 Hz, outputs at 20 Hz, had it been a peer
        heard = b""
        try:
            while True:
                heard += stray.recv(65536)
        except TimeoutError:
            pass
        assert heard == b""
        assert d.log_has(f"sending to 127.0.0.1:{feeder.sock.getsockname()[1]}")
    finally:
        feeder.close()
        stray.close()
        assert d.stop() == 0


def test_a_tcp_autopilot_that_comes_up_after_us_is_waited_for(tmp_path: Path) -> None:
    """A mavlink-router that starts after the companion: the link is not there at start,
    the daemon still starts (READY, DOWN in its status), retries with backoff and
    predicts once the server listens."""
    records = _records(tmp_path, 4.0)
    port = free_port(socket.SOCK_STREAM)
    cfg = write_config(tmp_path / "c.yaml", link=LINK)
    d = DaemonProc(tmp_path, cfg, f"tcp:127.0.0.1:{port}")
    server = None
    try:
        assert d.wait_for(d.ready, 20), "\n".join(d.stderr)
        # the first connect is the main loop's, after READY: the loop never waits on it
        assert d.wait_for(lambda: d.log_has("not there at start"), 5), "\n".join(d.stderr)
        time.sleep(1.0)
        assert d.proc.poll() is None
        assert any("down" in s.lower() for s in d.statuses())
        server = TcpServer(port)
        conn = server.accept()
        server.play(conn, records[:900], 4.0)
        assert d.wait_for(lambda: _predictions(d) > 5, 5), d.statuses()[-3:]
        conn.close()
    finally:
        assert d.stop() == 0
        if server is not None:
            server.srv.close()
    assert "Traceback" not in "\n".join(d.stderr)
