"""A link that names its peer by a host name is looked up off the main loop, and a
TCP connect completes in the kernel while the loop runs on.

A name server that does not answer kept ``getaddrinfo`` (and with it the loop, the
watchdog pings and SIGTERM) blocked for 10 s and more. The hanging resolver below is
the one stand-in in these tests: a name server that never answers cannot be set up
for one process here. The lookups that answer are real (``localhost``), and so are
the TCP and UDP peers on 127.0.0.1.
"""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import pytest
from robust_helpers import DaemonProc, free_port, mavlink2, write_config

from companion.link.connection import TCP_CONNECT_TIMEOUT_S
from companion.link.reconnect import ReconnectingLink
from companion.link.resolve import LOOKUP_TIMEOUT_S, HostLookup, numeric_address

KW = {"source_system": 1, "source_component": 191}


def _poll_until_up(link: ReconnectingLink, seconds: float = 10.0) -> None:
    deadline = time.monotonic() + seconds
    while link.link is None and time.monotonic() < deadline:
        link.poll(time.monotonic())
        time.sleep(0.01)
    assert link.link is not None, link.reason


def test_an_ipv4_address_needs_no_lookup_and_a_name_does() -> None:
    assert numeric_address("127.0.0.1", 5760) == ("127.0.0.1", 5760)
    assert numeric_address("localhost", 5760) is None
    assert numeric_address("10.0.0.256", 5760) is None


def test_a_lookup_reports_its_answer_and_its_failure_naming_the_host() -> None:
    now = time.monotonic()
    ok = HostLookup("localhost", 14550, socket.SOCK_DGRAM, now)
    deadline = time.monotonic() + 10
    while ok.result(time.monotonic()) is None and time.monotonic() < deadline:
        time.sleep(0.005)
    assert ok.result(time.monotonic()) == ("127.0.0.1", 14550)
    bad = HostLookup("nonexist.invalid", 14550, socket.SOCK_DGRAM, now)
    while bad.running and time.monotonic() < deadline:
        time.sleep(0.005)
    with pytest.raises(OSError, match=r"cannot resolve nonexist\.invalid"):
        bad.result(time.monotonic())


def test_a_tcp_link_by_host_name_opens_after_the_lookup_with_the_address_it_found(
        companion_log: list[str]) -> None:
    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]
    link = ReconnectingLink(f"tcp:localhost:{port}", **KW)
    try:
        assert link.link is None and link.state == "down"
        assert link.reason == "looking up localhost"
        _poll_until_up(link)
        srv.settimeout(5)
        conn, _ = srv.accept()
        assert link.state == "up" and link.reconnects == 0  # the first open: no reconnect
        link.write(b"\xfd")
        conn.settimeout(5)
        assert conn.recv(16) == b"\xfd"
        assert any("localhost is 127.0.0.1" in m for m in companion_log)
        conn.close()
    finally:
        link.close()
        srv.close()


def test_a_lookup_that_hangs_leaves_the_loop_running_and_times_out_into_the_backoff(
        companion_log: list[str]) -> None:
    release = threading.Event()
    calls: list[str] = []

    def hanging_getaddrinfo(host, port, family, kind):
        calls.append(host)
        release.wait(30)  # a name server that does not answer (released at the end)
        return socket.getaddrinfo("127.0.0.1", port, family, kind)

    srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv.bind(("127.0.0.1", 0))
    port = srv.getsockname()[1]
    link = ReconnectingLink(f"udpout:vehicle.example:{port}", initial_s=0.1, max_s=0.2,
                            getaddrinfo=hanging_getaddrinfo, **KW)
    try:
        t = time.monotonic()
        assert link.poll(t) is False  # returns at once: the lookup runs in its thread
        assert not release.is_set() and link.link is None and calls == ["vehicle.example"]
        assert link.next_attempt_s < t + 1.0  # asked again soon, not after the lookup
        # past the lookup's time: a failed attempt, backoff, the reason in the status
        assert link.poll(t + LOOKUP_TIMEOUT_S + 0.1) is False
        assert "no answer from the name server" in link.reason
        assert link.failed_attempts == 1
        # the next attempt starts no second lookup beside the one still blocked
        assert link.poll(link.next_attempt_s) is False
        assert "still waiting for the name server" in link.reason and len(calls) == 1
        assert any("not there at start" in m and "no answer from the name server" in m
                   for m in companion_log)
        release.set()  # the name server answers at last
        deadline = time.monotonic() + 10
        while link.link is None and time.monotonic() < deadline:
            link.poll(max(time.monotonic(), link.next_attempt_s))
            time.sleep(0.005)
        # the late answer is used: a slow name server never lets a fresh lookup finish
        assert link.link is not None and link.state == "up" and len(calls) == 1
        link.write(b"hello")
        srv.settimeout(5)
        assert srv.recv(16) == b"hello"
    finally:
        release.set()
        link.close()
        srv.close()


@pytest.mark.slow
def test_the_daemon_connects_to_a_tcp_peer_named_by_host_name(tmp_path: Path) -> None:
    srv = socket.create_server(("127.0.0.1", free_port(socket.SOCK_STREAM)))
    port = srv.getsockname()[1]
    cfg = write_config(tmp_path / "c.yaml", link={"heartbeat_rate_hz": 10.0,
                                                    "status_interval_s": 0.5})
    d = DaemonProc(tmp_path, cfg, f"tcp:localhost:{port}")
    try:
        srv.settimeout(20)
        conn, _ = srv.accept()
        assert d.wait_for(d.ready, 20), "\n".join(d.stderr)
        conn.settimeout(5)
        mav = mavlink2.MAVLink(None)
        got: list = []
        deadline = time.monotonic() + 5
        while not any(m.get_type() == "HEARTBEAT" for m in got) and \
                time.monotonic() < deadline:
            got += mav.parse_buffer(conn.recv(4096)) or []
        assert any(m.get_type() == "HEARTBEAT" for m in got)
        assert d.wait_for(lambda: d.log_has("localhost is 127.0.0.1"), 5)
        conn.close()
    finally:
        assert d.stop() == 0
        srv.close()
    assert "Traceback" not in "\n".join(d.stderr)


def _unanswering_server() -> tuple[socket.socket, list[socket.socket]]:
    """A listening socket whose accept queue is full: Linux drops the SYN of a further
    connect, which then waits as for a host that does not answer."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(0)
    fillers = []
    for _ in range(2):
        c = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        c.setblocking(False)
        c.connect_ex(srv.getsockname())
        fillers.append(c)
    time.sleep(0.1)
    return srv, fillers


def test_a_tcp_peer_that_does_not_answer_is_waited_for_without_holding_the_loop(
        companion_log: list[str]) -> None:
    """pymavlink's connect blocked the loop up to its 1 s timeout, each attempt; a SIGTERM
    waited for it. Now each poll only asks the kernel, up to TCP_CONNECT_TIMEOUT_S."""
    srv, fillers = _unanswering_server()
    link = ReconnectingLink(f"tcp:127.0.0.1:{srv.getsockname()[1]}", initial_s=0.1,
                            max_s=0.2, **KW)
    try:
        t = time.monotonic()
        assert link.poll(t) is False and link.link is None
        assert link.state == "down" and link.failed_attempts == 0  # under way, not failed
        assert link.reason == "connecting" and link.next_attempt_s <= t + 0.05
        assert link.poll(t + TCP_CONNECT_TIMEOUT_S + 0.1) is False  # past its time
        assert link.failed_attempts == 1
        assert f"no answer in {TCP_CONNECT_TIMEOUT_S:g} s" in link.reason
        assert any("not there at start" in m for m in companion_log)
        for c in fillers:  # the server takes its queue: the next attempt gets through
            c.close()
        srv.setblocking(False)
        while True:
            try:
                srv.accept()[0].close()
            except BlockingIOError:
                break
        srv.listen(8)
        deadline = time.monotonic() + 10
        while link.link is None and time.monotonic() < deadline:
            link.poll(max(time.monotonic(), link.next_attempt_s))
            time.sleep(0.005)
        assert link.state == "up", link.reason
        # down since the first attempt: its coming up is logged and counted as a reconnect
        assert link.reconnects == 1 and link.last_outage_s is not None
        assert any("reconnected after" in m for m in companion_log)
    finally:
        link.close()
        srv.close()
        for c in fillers:
            c.close()


def test_a_peer_that_sends_bytes_but_no_frame_and_closes_is_redialled_with_backoff() -> None:
    """Any bytes used to reset the backoff: a peer that sends a little and hangs up was
    redialled at the shortest delay for ever (9 connections a second). Only a valid
    frame (``accept_sender``, after the framer found one) starts the backoff over."""
    srv = socket.create_server(("127.0.0.1", 0))
    srv.settimeout(0.05)
    accepted = 0
    link = ReconnectingLink(f"tcp:127.0.0.1:{srv.getsockname()[1]}", initial_s=0.05,
                            max_s=0.4, **KW)
    try:
        # 2 s of it, then until the link is down (a connection it made last must have
        # been accepted, closed and its end read, or the redial below never comes)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline or (link.link is not None
                                              and time.monotonic() < deadline + 5.0):
            try:
                conn, _ = srv.accept()
                accepted += 1
                conn.sendall(b"\x00garbage")
                time.sleep(0.02)
                conn.close()
            except TimeoutError:
                pass
            link.read(time.monotonic())
            link.poll(time.monotonic())
        # 0.05, 0.1, 0.2, 0.4, 0.4 ... s (times 0.75 to 1.25): a handful, not 40
        assert 2 <= accepted <= 10 and link.backoff.attempts >= 3, (accepted, link.backoff.attempts)
        attempts = link.backoff.attempts
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        heartbeat = mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav)
        conn = None
        deadline = time.monotonic() + 5.0
        while conn is None and time.monotonic() < deadline:
            link.poll(max(time.monotonic(), link.next_attempt_s))
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                pass
        assert conn is not None and link.backoff.attempts == attempts
        conn.sendall(heartbeat)
        while not link.read(time.monotonic()) and time.monotonic() < deadline:
            time.sleep(0.005)
        link.accept_sender()  # what the daemon does once its framer found the frame
        assert link.backoff.attempts == 0
        conn.close()
    finally:
        link.close()
        srv.close()


def test_a_refused_tcp_connect_is_a_failed_attempt_naming_the_reason() -> None:
    port = free_port(socket.SOCK_STREAM)
    link = ReconnectingLink(f"tcp:127.0.0.1:{port}", **KW)
    try:
        deadline = time.monotonic() + 5
        while link.failed_attempts == 0 and time.monotonic() < deadline:
            link.poll(max(time.monotonic(), link.next_attempt_s))
            time.sleep(0.005)
        assert link.reason == f"tcp:127.0.0.1:{port}: cannot open: Connection refused"
    finally:
        link.close()
