"""The udpin transport (companion.link.udp_listener) on real sockets: output only to
senders the caller vouched for, at most ``max_peers``; arrival times from the kernel."""

from __future__ import annotations

import socket
import time

from robust_helpers import free_port

from companion.link.udp_listener import UdpListener


def _read(link: UdpListener, timeout_s: float = 2.0) -> bytes:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        data = link.read()
        if data:
            return data
        time.sleep(0.005)
    raise AssertionError("nothing arrived")


def test_a_datagram_that_waited_in_the_socket_keeps_its_arrival_time() -> None:
    link = UdpListener("127.0.0.1", free_port())
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert link.stamps_arrivals
        # the kernel turns receive stamps on a moment after the first socket asks (until
        # then it stamps at the read): a first datagram gives it that moment
        tx.sendto(b"first", ("127.0.0.1", int(link.address.rsplit(":", 1)[1])))
        assert _read(link) == b"first"
        time.sleep(0.05)
        sent_ns = time.monotonic_ns()
        tx.sendto(b"frame", ("127.0.0.1", int(link.address.rsplit(":", 1)[1])))
        time.sleep(0.2)  # the loop busy, or reading in batches
        read_ns = time.monotonic_ns()
        assert _read(link) == b"frame"
        assert sent_ns <= link.rx_ns < read_ns - 150_000_000  # not when it was read
    finally:
        link.close()
        tx.close()


def test_nothing_is_sent_before_a_sender_is_accepted() -> None:
    port = free_port()
    link = UdpListener("127.0.0.1", port)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.settimeout(0.2)
    try:
        peer.sendto(b"garbage", ("127.0.0.1", port))
        assert _read(link) == b"garbage"
        assert not link.has_peer
        link.write(b"out")
        try:
            got = peer.recv(64)
        except TimeoutError:
            got = b""
        assert got == b""
        link.accept_sender()
        link.write(b"out")
        assert peer.recv(64) == b"out"
    finally:
        link.close()
        peer.close()


def test_a_udp_listener_answers_at_most_max_peers_the_longest_silent_making_room() -> None:
    """A flood of senders (forged source addresses, a scan) cannot grow the set our output
    goes to, nor the time a write takes: the newest ``max_peers`` get it, logged."""
    port = free_port()
    link = UdpListener("127.0.0.1", port, max_peers=3)
    peers = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(5)]
    try:
        for p in peers:
            p.bind(("127.0.0.1", 0))
            p.settimeout(0.2)
            p.sendto(b"frame", ("127.0.0.1", port))
            deadline = time.monotonic() + 2.0
            while not link.read() and time.monotonic() < deadline:
                time.sleep(0.01)
            link.accept_sender()
        assert link.peers == [p.getsockname() for p in peers[2:]]
        assert (link.peers_added, link.peers_evicted) == (5, 2)
        link.write(b"out")
        got = []
        for p in peers:
            try:
                got.append(p.recv(64) == b"out")
            except TimeoutError:
                got.append(False)
        assert got == [False, False, True, True, True]
    finally:
        link.close()
        for p in peers:
            p.close()


def test_a_peer_our_sends_fail_for_is_warned_and_the_other_peers_still_get_them(
        companion_log: list[str]) -> None:
    """A ground station whose network went away ("Network is unreachable") used to be
    skipped in silence. The failing peer here is the broadcast address (sendto refuses
    it without SO_BROADCAST): a real peer could not give that address, a real send
    fails for it all the same."""
    from companion.link.reconnect import ReconnectingLink

    port = free_port()
    link = ReconnectingLink(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.settimeout(2.0)
    try:
        peer.sendto(b"frame", ("127.0.0.1", port))
        deadline = time.monotonic() + 2
        while not link.read(time.monotonic()) and time.monotonic() < deadline:
            time.sleep(0.005)
        link.accept_sender()
        listener = link.link._udp
        (good,) = listener._peers
        listener._peers = {("255.255.255.255", 14550): time.monotonic(), **listener._peers}
        link.write(b"out")
        assert peer.recv(64) == b"out"  # the good peer, tried after the failing one
        # the link works (the good peer has it): "up", the failing peer warned and counted
        assert link.state == "up" and link.peer_send_failures == 1
        assert any("sending to 255.255.255.255:14550 failed: Permission denied (1 of 2 "
                   "peers served)" in m for m in companion_log)
        # with the failing peer alone, nothing goes out: the link is "failing"
        del listener._peers[good]
        link.write(b"lost")
        assert link.state == "failing"
        assert "sending to 255.255.255.255:14550 failed: Permission denied" in link.reason
        del listener._peers[("255.255.255.255", 14550)]
        listener._peers[good] = time.monotonic()
        link.write(b"again")
        assert peer.recv(64) == b"again" and link.state == "up"
    finally:
        link.close()
        peer.close()
