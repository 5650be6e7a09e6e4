"""The ``udpin`` transport: a UDP socket that answers the peers it has heard MAVLink from.

pymavlink's listener adds every source address of every datagram to the set it
sends to, and never bounds that set: one stray datagram (a port scan, a byte of
garbage, a datagram with a forged source address) makes it stream our 20 Hz
output to that address, and a stream of forged sources makes every write a loop of
thousands of ``sendto`` that stalls the main loop past its watchdog. Here the
sender of a datagram becomes a peer only when the caller found a valid MAVLink
frame in it (``accept_sender``: CRC checked, and signed when the config requires),
at most ``MAX_PEERS`` of them (the longest silent makes room for a new one).
A peer silent for ``peer_timeout_s`` no longer gets our output, except the one
heard last, which always does (so a lone autopilot that pauses keeps its link),
and is forgotten; it is a peer again with its next valid frame. Each datagram's
arrival time is the kernel's stamp (``rx_ns``, monotonic), so one that waited in the
socket keeps it (``companion.service.read_batches`` lets them wait).
"""

from __future__ import annotations

import errno
import logging
import socket
import struct
import sys
import time

log = logging.getLogger("companion")

# a send that found the socket's buffer full: the packet is dropped, the link is fine
SEND_BUFFER_FULL = (errno.EAGAIN, errno.EWOULDBLOCK, errno.ENOBUFS)
MAX_PEERS = 16  # an autopilot, a router, ground stations: far fewer in practice
RECV_BYTES = 65535
RCVBUF_BYTES = 1 << 21  # ~10 s of our inputs: a main-loop pause loses nothing
LOGGED_PEERS = 10  # new peers logged one by one; after that every 100th
# Linux: the kernel stamps each datagram as it is queued (CLOCK_REALTIME, a timespec in
# an SCM_TIMESTAMPNS control message); the socket module has no name for it
SO_TIMESTAMPNS = 35 if sys.platform.startswith("linux") else None
_TIMESPEC = struct.Struct("qq")
_CMSG_SPACE = socket.CMSG_SPACE(_TIMESPEC.size)
MAX_QUEUED_NS = 1_000_000_000  # an arrival stamp older than this is not trusted


class PartialSendError(OSError):
    """A send that failed for some peers and went to the others (``served`` of ``peers``):
    the link works, one ground station does not get our output."""

    def __init__(self, message: str, served: int, peers: int) -> None:
        super().__init__(message)
        self.served = served
        self.peers = peers


class UdpListener:
    """A bound, non-blocking UDP socket; ``read()`` one datagram (b"" when none waits),
    ``accept_sender()`` after finding a valid frame in it, ``write(packet)`` to the
    peers. Raises OSError when the address cannot be bound (taken, not ours)."""

    def __init__(self, host: str, port: int, *, peer_timeout_s: float = 0.0,
                 max_peers: int = MAX_PEERS) -> None:
        self.address = f"{host}:{port}"
        self.peer_timeout_s = float(peer_timeout_s)
        self.max_peers = int(max_peers)
        self._peers: dict[tuple, float] = {}  # address -> monotonic time last accepted
        self._sender: tuple | None = None  # of the datagram read last
        self._newest: tuple | None = None  # the peer heard last (the end of _peers)
        self.rx_ns: int | None = None  # when the datagram read last arrived (monotonic)
        self.stamps_arrivals = False  # the kernel was asked for arrival stamps
        self.peers_added = 0
        self.peers_evicted = 0
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            # no SO_REUSEADDR: a second program on the port is refused here, instead
            # of sharing the port and taking the datagrams (the last one bound gets them)
            sock.bind((host, port))
            sock.setblocking(False)
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
            except OSError:
                pass
            if SO_TIMESTAMPNS is not None:
                try:
                    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                    self.stamps_arrivals = True
                except OSError:
                    pass
        except OSError:
            sock.close()
            raise
        self._sock = sock

    def fileno(self) -> int:
        return self._sock.fileno()

    @property
    def peers(self) -> list[tuple]:
        """The addresses our output goes to now (oldest heard first)."""
        return list(self._current_peers(time.monotonic()))

    def read(self) -> bytes:
        """One datagram, b"" when none waits; ``rx_ns`` says when it arrived: the kernel's
        stamp on the monotonic clock, so a datagram that waited in the socket (the loop
        busy, or reading in batches) keeps its true arrival time; None when the kernel
        gave no usable stamp (the read time is then the best there is)."""
        try:
            data, anc, _, self._sender = self._sock.recvmsg(RECV_BYTES, _CMSG_SPACE)
        except (BlockingIOError, InterruptedError):
            return b""
        except ConnectionRefusedError:  # an ICMP error for an earlier send: not a failure
            return b""
        rx_ns = None
        if anc:
            sec, nsec = _TIMESPEC.unpack_from(anc[0][2])
            age_ns = time.time_ns() - (sec * 1_000_000_000 + nsec)  # both on the wall clock
            if 0 <= age_ns < MAX_QUEUED_NS:  # else the wall clock was stepped meanwhile
                rx_ns = time.monotonic_ns() - age_ns
        self.rx_ns = rx_ns
        return data

    def accept_sender(self) -> None:
        """Make the sender of the datagram read last a peer, or refresh it as heard now."""
        addr = self._sender
        if addr is None:
            return
        peers = self._peers
        now = time.monotonic()
        if addr == self._newest:  # the usual case: the autopilot again
            peers[addr] = now
            return
        if addr not in peers:
            self._expire(now)
            if len(peers) >= self.max_peers:
                oldest = next(iter(peers))
                del peers[oldest]
                self.peers_evicted += 1
                if self.peers_evicted <= LOGGED_PEERS or self.peers_evicted % 100 == 0:
                    log.warning("udpin %s: %d peers already, forgetting %s (silent longest) "
                                "for %s (%d forgotten so far)", self.address, self.max_peers,
                                _fmt(oldest), _fmt(addr), self.peers_evicted)
            self.peers_added += 1
            if self.peers_added <= LOGGED_PEERS or self.peers_added % 100 == 0:
                log.info("udpin %s: sending to %s (new peer #%d)", self.address, _fmt(addr),
                         self.peers_added)
        else:
            del peers[addr]  # re-inserted below: the dict stays ordered by time heard
        peers[addr] = now
        self._newest = addr

    @property
    def has_peer(self) -> bool:
        return bool(self._peers)

    def write(self, packet: bytes) -> bool:
        """Send ``packet`` to every peer: True if it went to all, False if a full buffer
        dropped it for one. A send that failed otherwise (a ground station whose network
        went away: "Network is unreachable") raises, once every peer was tried and naming
        the first it failed for: OSError when no peer got it, ``PartialSendError`` when
        others did."""
        send = self._sock.sendto
        full = False
        failed: tuple[tuple, OSError] | None = None
        n_failed = served = 0
        for addr in self._current_peers(time.monotonic()):
            try:
                send(packet, addr)
                served += 1
            except OSError as exc:
                if exc.errno in SEND_BUFFER_FULL:
                    full = True
                    continue
                n_failed += 1
                if failed is None:
                    failed = (addr, exc)
        if failed is not None:
            addr, exc = failed
            text = f"sending to {_fmt(addr)} failed: {exc.strerror or exc}"
            if served:
                raise PartialSendError(text, served, served + n_failed)
            raise OSError(exc.errno, text)
        return not full

    def close(self) -> None:
        self._sock.close()

    def _current_peers(self, now: float):
        self._expire(now)
        return self._peers

    def _expire(self, now: float) -> None:
        """Forget the peers silent past the timeout, but for the one heard last (the
        dict is ordered by time heard: the oldest first, the one heard last at the end)."""
        timeout = self.peer_timeout_s
        if timeout <= 0.0:
            return
        peers = self._peers
        while len(peers) > 1:
            oldest = next(iter(peers))
            if now - peers[oldest] <= timeout:
                return
            del peers[oldest]


def _fmt(addr: tuple) -> str:
    return f"{addr[0]}:{addr[1]}"
