"""Link faults that used to pass unseen, on real sockets on 127.0.0.1 (and a pty): a
``tcpin`` peer that closes (a busy loop), ``udpout`` sends that all fail (silent), a
listen address that is not ours (a config error, not "another tool on the port"), and
a stream peer that stops reading (frames cut, or the loop blocked)."""

from __future__ import annotations

import os
import select
import socket
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import pytest
from robust_helpers import DaemonProc, free_port, mavlink2, write_config

LINK = {"reconnect_initial_s": 0.1, "reconnect_max_s": 1.0, "status_interval_s": 0.5,
        "heartbeat_rate_hz": 10.0}
CPU_BOUND = 0.3  # share of one core: a busy loop takes ~1, an idle daemon a few %


def _cpu_share(pid: int, seconds: float) -> float:
    """CPU time of ``pid`` per wall second over ``seconds``, from /proc/PID/stat."""
    def ticks() -> int:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])  # utime + stime
    hz = os.sysconf("SC_CLK_TCK")
    c0, t0 = ticks(), time.monotonic()
    time.sleep(seconds)
    return (ticks() - c0) / hz / (time.monotonic() - t0)


def _heartbeat() -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    return mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav)  # a fixed-wing ArduPilot


def _messages(data: bytes) -> tuple[list, int]:
    """(messages, bad data blocks) pymavlink finds in a byte stream."""
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    msgs = mav.parse_buffer(data) or []
    good = [m for m in msgs if m.get_type() != "BAD_DATA"
            and not m.get_type().startswith("UNKNOWN_")]  # a cut frame's garbled id
    return good, len(msgs) - len(good)


def _recv_for(sock: socket.socket, seconds: float) -> bytes:
    sock.settimeout(0.1)
    got, deadline = b"", time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            chunk = sock.recv(65536)
        except TimeoutError:
            continue
        if not chunk:
            break
        got += chunk
    return got


@pytest.mark.slow
@pytest.mark.parametrize("how", ["shutdown", "close"])
def test_a_tcpin_peer_that_closes_is_logged_and_the_next_one_accepted(
        tmp_path: Path, how: str) -> None:
    """pymavlink's tcpin returns '' on EOF without closing: the socket stayed readable
    and the loop spun on it. Now EOF is "closed by the peer", as on tcp:, and the link
    listens again."""
    port = free_port(socket.SOCK_STREAM)
    cfg = write_config(tmp_path / "c.yaml", link=LINK)
    d = DaemonProc(tmp_path, cfg, f"tcpin:127.0.0.1:{port}")
    try:
        assert d.wait_for(d.ready, 20), "\n".join(d.stderr)
        peer = socket.create_connection(("127.0.0.1", port), timeout=5)
        peer.sendall(_heartbeat())
        time.sleep(0.3)
        if how == "shutdown":
            peer.shutdown(socket.SHUT_WR)
        else:
            peer.close()
        # a FIN is "closed by the peer"; a close with our heartbeats unread is a reset
        assert d.wait_for(lambda: d.log_has("closed by the peer") if how == "shutdown"
                          else d.log_has("Connection reset by peer"), 5), d.stderr[-5:]
        share = _cpu_share(d.proc.pid, 3.0)
        assert share < CPU_BOUND, share
        peer.close()
        deadline = time.monotonic() + 10
        while True:  # listening again after the backoff (0.1 s, then at most 1 s)
            try:
                second = socket.create_connection(("127.0.0.1", port), timeout=5)
                break
            except ConnectionRefusedError:
                assert time.monotonic() < deadline
                time.sleep(0.05)
        try:
            second.sendall(_heartbeat())
            msgs, _ = _messages(_recv_for(second, 1.5))
            assert any(m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191
                       for m in msgs), msgs[:3]
        finally:
            second.close()
        assert d.proc.poll() is None
    finally:
        assert d.stop() == 0
    assert "Traceback" not in "\n".join(d.stderr)


@pytest.mark.slow
def test_udpout_sends_that_fail_are_warned_rate_limited_and_in_the_status(
        tmp_path: Path) -> None:
    """255.255.255.255 without SO_BROADCAST: every sendto fails with EACCES. The log
    says so (once, then rate-limited), the status names it, the daemon keeps running."""
    port = free_port()
    cfg = write_config(tmp_path / "c.yaml", link=LINK)
    d = DaemonProc(tmp_path, cfg, f"udpout:255.255.255.255:{port}")
    addr = f"255.255.255.255:{port}"
    try:
        assert d.wait_for(d.ready, 20), "\n".join(d.stderr)
        assert d.wait_for(lambda: d.log_has("Permission denied"), 5), d.stderr[-5:]
        assert d.wait_for(lambda: any("SENDS FAILING" in s and "Permission denied" in s
                                      and addr in s for s in d.statuses()), 5), \
            d.statuses()[-3:]
        time.sleep(3.0)  # 30 more failed heartbeats at 10 Hz
        warnings = [x for x in d.stderr if "WARNING" in x and "Permission denied" in x]
        assert 1 <= len(warnings) <= 3, warnings  # not one per send
        assert f"sending to {addr} failed: Permission denied" in warnings[0]
        assert d.proc.poll() is None
    finally:
        assert d.stop() == 0
    assert "Traceback" not in "\n".join(d.stderr)


@pytest.mark.slow
def test_an_udpout_host_that_does_not_resolve_is_waited_for_and_reported(
        tmp_path: Path) -> None:
    """pymavlink resolved the name inside its write and swallowed the error: only
    "waiting for the vehicle" showed. Now the link is down, retried with backoff."""
    cfg = write_config(tmp_path / "c.yaml", link=LINK)
    d = DaemonProc(tmp_path, cfg, "udpout:nonexist.invalid:14551")
    try:
        assert d.wait_for(d.ready, 20), "\n".join(d.stderr)
        assert d.wait_for(lambda: d.log_has("nonexist.invalid"), 5)
        assert d.wait_for(lambda: any("DOWN" in s and "cannot resolve nonexist.invalid" in s
                                      for s in d.statuses()), 5), d.statuses()[-3:]
        time.sleep(2.0)
        failed = sum("attempt" in x and "cannot resolve nonexist.invalid" in x
                     for x in d.stderr)
        assert 1 <= failed <= 4, failed  # backoff; warned for attempts 1-3, then every 10th
        assert d.proc.poll() is None
    finally:
        assert d.stop() == 0
    assert "Traceback" not in "\n".join(d.stderr)


def _run(url: str) -> subprocess.CompletedProcess:
    cfg = Path(__file__).resolve().parents[1] / "config" / "f16.yaml"
    return subprocess.run([sys.executable, "-m", "companion.service.cli", "run", "--config",
                           str(cfg), "--link", url], capture_output=True, text=True,
                          timeout=60)


@pytest.mark.slow
@pytest.mark.parametrize(("scheme", "host", "message", "status"), [
    ("udpin", "nonexist.invalid", "nonexist.invalid is not a known host name", 2),
    ("udpin", "8.8.8.8", "8.8.8.8 is not an address of this machine", 1),
    ("tcpin", "nonexist.invalid", "nonexist.invalid is not a known host name", 2),
    ("tcpin", "8.8.8.8", "8.8.8.8 is not an address of this machine", 1),
])
def test_a_listen_address_that_is_not_ours_is_named_as_such(
        scheme: str, host: str, message: str, status: int) -> None:
    """A host name that does not resolve is a config error (exit 2, no restart); an
    address the machine does not have (yet: an interface still coming up at boot) is
    exit 1, which systemd restarts."""
    port = free_port()
    proc = _run(f"{scheme}:{host}:{port}")
    assert proc.returncode == status, proc.stderr
    assert message in proc.stderr
    assert "another companion" not in proc.stderr and "Traceback" not in proc.stderr


def test_a_failed_udp_send_marks_the_link_failing_until_one_succeeds(
        companion_log: list[str]) -> None:
    """One failed send is a warning and a "failing" state, not a teardown: the next
    send that works brings the link back up, same socket."""
    from companion.link.reconnect import ReconnectingLink

    class FlakyLink:
        is_listener = False
        has_peer = True
        rx_ns = None
        fail = True
        closed = False

        def fileno(self) -> int:
            return 0

        def write(self, packet: bytes) -> bool:
            if self.fail:
                raise PermissionError(13, "udpout:10.0.0.1:14550: sending to 10.0.0.1:14550 "
                                      "failed: Permission denied")
            return True

        def close(self) -> None:
            self.closed = True

    flaky = FlakyLink()
    link = ReconnectingLink("udpout:10.0.0.1:14550", source_system=1, source_component=191,
                            opener=lambda *_, **__: flaky)
    link.write(b"x")
    assert link.state == "failing" and "Permission denied" in link.reason
    assert link.link is flaky and not flaky.closed
    assert any("Permission denied" in m for m in companion_log)
    flaky.fail = False
    link.write(b"x")
    assert link.state == "up" and link.reason == "" and link.link is flaky


def _frames(n: int) -> list[bytes]:
    """``n`` FILE_TRANSFER_PROTOCOL frames (263 bytes), numbered in their payload."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    pad = b"\x55" * 247  # not zeros: MAVLink 2 trims trailing zeros
    return [mav.file_transfer_protocol_encode(0, 0, 0, seq.to_bytes(4, "big") + pad).pack(mav)
            for seq in range(n)]


def _check_whole_frames(data: bytes, sent: int) -> int:
    """Every byte belongs to a whole frame, in order; returns how many arrived."""
    msgs, bad = _messages(data)
    assert bad == 0, f"{bad} cut frames"
    seqs = [int.from_bytes(bytes(m.payload[:4]), "big") for m in msgs]
    assert seqs == sorted(set(seqs)) and seqs[0] == 0
    assert 0 < len(seqs) < sent  # the buffer filled: some were dropped, whole
    return len(seqs)


def _write_in_a_thread(link, frames: list[bytes]) -> threading.Event:
    """Write ``frames`` to ``link`` from a thread; the Event is set once all were written
    (it stays unset if a write blocks)."""
    done = threading.Event()

    def write_all() -> None:
        for frame in frames:
            link.write(frame)
        done.set()

    threading.Thread(target=write_all, daemon=True).start()
    return done


def test_a_tcp_peer_that_stops_reading_gets_whole_frames_and_never_blocks_us() -> None:
    from companion.link.connection import open_link

    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    link = open_link(f"tcp:127.0.0.1:{srv.getsockname()[1]}", source_system=1,
                     source_component=191)
    conn, _ = srv.accept()
    n = 40000  # 10 MB: more than the kernel's largest send buffer (4 MB) holds
    frames = _frames(n + 1)
    try:
        done = _write_in_a_thread(link, frames[:n])
        assert done.wait(30), "a write blocked"
        assert link.frames_dropped > 0
        got = _recv_for(conn, 1.0)
        link.write(frames[n])  # the tail of a frame cut by a full buffer goes first
        got += _recv_for(conn, 0.5)
        arrived = _check_whole_frames(got, n + 1)
        assert arrived + link.frames_dropped == n + 1, (arrived, link.frames_dropped)
    finally:
        link.close()
        conn.close()
        srv.close()


def test_a_serial_peer_that_stops_reading_gets_whole_frames_and_never_blocks_us() -> None:
    """pyserial's write with write_timeout=0 loops on EAGAIN until the device drains
    (the main loop blocked) and returns partial counts that were ignored."""
    from companion.link.connection import open_link

    master, slave = os.openpty()
    tty.setraw(slave)
    link = open_link(f"{os.ttyname(slave)},115200", source_system=1, source_component=191)
    n = 5000
    frames = _frames(n + 1)
    try:
        done = _write_in_a_thread(link, frames[:n])
        finished = done.wait(30)
        got = b""
        while True:  # drain the master (a blocked write finishes meanwhile)
            r, _, _ = select.select([master], [], [], 0.5)
            if not r:
                break
            got += os.read(master, 65536)
        assert finished, "a write blocked"
        link.write(frames[n])
        time.sleep(0.2)
        while select.select([master], [], [], 0.2)[0]:
            got += os.read(master, 65536)
        assert link.frames_dropped > 0
        _check_whole_frames(got, n + 1)
    finally:
        link.close()
        os.close(master)
        os.close(slave)
