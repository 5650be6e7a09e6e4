"""Open a MAVLink link from a pymavlink ``mavutil`` URL; raw bytes in and out.

Accepted: ``udpin:HOST:PORT`` (``udp:`` is the same), ``udpout:HOST:PORT``,
``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, a serial device ``/dev/ttyX[,BAUD]`` (pyserial).
A UDP listen address without a host (``udpin::14550``, ``udpin:14550``) listens on
127.0.0.1: nothing is exposed beyond the machine unless the config names an address.
The framing and decoding are ours (``companion.link.decode``), and so is the ``udpin``
transport (``companion.link.udp_listener``: output only to senders of valid frames);
the other transports are pymavlink's sockets and serial ports, read and written here:
a ``tcpin`` peer that closes is "closed by the peer" as on ``tcp``; a ``udpout`` or
``tcp`` peer's host is looked up once per open (``ReconnectingLink`` does it off the
main loop and hands in the address); a udpout send that fails raises (reported by
``ReconnectingLink``);
a TCP or serial peer that stops reading gets whole frames or none, never a wait; a
``tcp`` connect is non-blocking (``connect_async``: ``ReconnectingLink`` polls it), so
a peer that does not answer holds neither the loop nor a SIGTERM.
A listen host that does not resolve, or a port that needs privileges, is a ``LinkError``
(a config error, exit 2); an address that is not this machine's (yet) is an OSError
(exit 1, restarted). .tlog files are read by ``companion replay``.
"""

from __future__ import annotations

import errno
import logging
import os
import select
import socket

from pymavlink import mavutil

from companion.link.mav import mavlink  # noqa: F401  (MAVLINK20 before mavutil)
from companion.link.resolve import numeric_address
from companion.link.udp_listener import (
    RCVBUF_BYTES,
    SEND_BUFFER_FULL,
    PartialSendError,
    UdpListener,
)
from companion.link.url import LinkError, LinkUrl, parse_url

__all__ = ["Link", "LinkError", "LinkUrl", "open_link", "parse_url"]

log = logging.getLogger("companion")

# a connect no longer waits in the loop: long enough for the SYN's retransmissions at
# 1 s and 3 s (a lossy radio link), short enough to retry a dead peer soon
TCP_CONNECT_TIMEOUT_S = 4.0
STREAMS = ("tcp", "tcpin", "serial")


def _listen_error(url: LinkUrl, exc: OSError) -> Exception:
    """What a failed bind of ``url`` means: a LinkError (exit 2) when the config names a
    host that does not resolve or a port that needs privileges, else the OSError (exit 1,
    restarted). An address that is not this machine's is the second kind: at boot, an
    interface may get its address after the service started."""
    host = url.target.rpartition(":")[0]
    if isinstance(exc, socket.gaierror):
        return LinkError(f"{url}: cannot listen: {host} is not a known host name "
                         f"({exc.strerror}); name an address of this machine (127.0.0.1, "
                         f"0.0.0.0 for all)")
    if exc.errno == errno.EADDRNOTAVAIL:
        return OSError(f"{url}: cannot listen: {host} is not an address of this machine "
                       f"(yet?) ({exc.strerror}); name one of its own (127.0.0.1, 0.0.0.0 "
                       "for all)")
    if exc.errno == errno.EACCES:
        return LinkError(f"{url}: cannot listen: {exc.strerror} (a port below 1024 needs "
                         f"privileges)")
    if exc.errno == errno.EADDRINUSE:
        return OSError(f"{url}: cannot listen: {exc.strerror} (is another companion or "
                       "MAVLink tool on that port?)")
    return OSError(f"{url}: cannot listen: {exc.strerror or exc}")


class Link:
    """An open link: ``fileno()`` for select, ``read()`` (non-blocking, b"" when
    nothing is waiting), ``accept_sender()`` once what was read held a valid frame,
    ``write(packet)`` (never blocks; False when the packet was dropped, whole, because
    the buffer is full; raises OSError when the send failed), ``close()``."""

    def __init__(self, url: LinkUrl, *, source_system: int, source_component: int,
                 udp_peer_timeout_s: float = 0.0,
                 address: tuple[str, int] | None = None, connect_async: bool = False) -> None:
        self.url = url
        self.connecting = False  # tcp, connect_async: the connect is still under way
        kwargs = {"source_system": source_system, "source_component": source_component,
                  "dialect": "common"}
        self.is_listener = url.scheme in ("udpin", "tcpin")
        self._udp: UdpListener | None = None
        self._stream = url.scheme in STREAMS
        self._pending = b""  # the rest of a frame a full buffer cut: sent before any other
        self.frames_dropped = 0  # whole packets dropped on a full buffer
        host, _, port = url.target.rpartition(":")
        if url.scheme == "udpin":
            try:
                self._udp = UdpListener(host, int(port), peer_timeout_s=udp_peer_timeout_s)
            except OSError as exc:
                raise _listen_error(url, exc) from None
            return
        self._dest: tuple | None = None
        if url.scheme in ("udpout", "tcp"):
            # once, here, or by the caller (``address``, looked up off the main loop:
            # ``companion.link.resolve``): pymavlink resolved a udpout host inside its
            # write, swallowed the failure, then sent to the name: a lookup per packet
            if address is None:
                address = numeric_address(host, int(port))
            if address is None:
                kind = socket.SOCK_DGRAM if url.scheme == "udpout" else socket.SOCK_STREAM
                try:
                    address = socket.getaddrinfo(host, int(port), socket.AF_INET, kind)[0][4]
                except socket.gaierror as exc:
                    raise OSError(f"{url}: cannot resolve {host}: {exc.strerror}") from None
            self._dest = (address[0], int(address[1]))
        if url.scheme == "tcp":
            self._conn = _TcpClient(url, self._dest)
            self.connecting = True
            if not connect_async and not self.wait_connected(TCP_CONNECT_TIMEOUT_S):
                self._conn.close()
                raise OSError(f"{url}: cannot open: no answer in {TCP_CONNECT_TIMEOUT_S:g} s")
            return
        try:
            if url.scheme == "serial":
                self._conn = mavutil.mavlink_connection(url.target, baud=url.baud, **kwargs)
            else:
                target = str(url) if self._dest is None else \
                    f"{url.scheme}:{self._dest[0]}:{self._dest[1]}"
                self._conn = mavutil.mavlink_connection(target, **kwargs)
        except OSError as exc:
            if url.scheme == "tcpin":
                raise _listen_error(url, exc) from None
            raise OSError(f"{url}: cannot open: {exc}") from exc
        except Exception as exc:  # pymavlink raises ValueError or plain Exception for some
            raise OSError(f"{url}: cannot open: {exc}") from exc
        port = getattr(self._conn, "port", None)
        if url.scheme == "serial" and hasattr(port, "write_timeout"):
            port.write_timeout = 0  # never block the loop on a peer that does not read
        if isinstance(port, socket.socket) and port.type == socket.SOCK_DGRAM:
            try:
                port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
            except OSError:
                pass

    def fileno(self) -> int:
        return self._udp.fileno() if self._udp is not None else self._conn.fd

    def wait_connected(self, timeout_s: float) -> bool:
        """tcp: True once the connect completed (at once for the other links), False if
        it is still under way after ``timeout_s`` (0: just ask). Raises OSError naming
        the link when the connect failed (refused, unreachable)."""
        if not self.connecting:
            return True
        sock = self._conn.port
        _, writable, _ = select.select([], [sock], [], timeout_s)
        if not writable:
            return False
        err = sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if err:
            raise OSError(f"{self.url}: cannot open: {os.strerror(err)}")
        self.connecting = False
        return True

    def read(self) -> bytes:
        """Waiting bytes, b"" if none. Raises OSError when the link is gone: a serial
        device that vanished (pyserial's SerialException), a TCP reset or close."""
        scheme = self.url.scheme
        if scheme in ("tcp", "tcpin"):  # the socket itself: pymavlink prints and closes
            # on EOF (tcp), or returns "" and leaves the socket readable (tcpin: a spin)
            sock = self._conn.port if scheme == "tcp" else self._accepted()
            if sock is None:
                return b""
            try:
                data = sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return b""
            if not data:
                raise ConnectionError(f"{self.url}: closed by the peer")
            return data
        if self._udp is not None:
            return self._udp.read()
        data = self._conn.recv(65536)
        if not data:
            return b""
        return data if isinstance(data, bytes) else bytes(data, "latin-1") \
            if isinstance(data, str) else bytes(data)

    def _accepted(self) -> socket.socket | None:
        """tcpin: the peer's socket, accepting it first if one is waiting (None if not)."""
        conn = self._conn
        if conn.port is None:
            try:
                sock, addr = conn.listen.accept()
            except (BlockingIOError, InterruptedError):
                return None
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            os.set_inheritable(sock.fileno(), False)
            conn.port, conn.fd = sock, sock.fileno()
            self._pending = b""
            log.info("link %s: connection from %s:%d", self.url, addr[0], addr[1])
        return conn.port

    @property
    def rx_ns(self) -> int | None:
        """When what was read last arrived (monotonic ns) if the link knows it (udpin:
        the kernel's stamp), else None (the caller's clock at the read is the best)."""
        return self._udp.rx_ns if self._udp is not None else None

    def accept_sender(self) -> None:
        """The datagram read last held a valid MAVLink frame: its sender may have our
        output (udpin; nothing to do for the other links, which have one peer)."""
        if self._udp is not None:
            self._udp.accept_sender()

    @property
    def has_peer(self) -> bool:
        """False while a UDP listener has heard no valid frame (no one to send to)."""
        return self._udp.has_peer if self._udp is not None else True

    def write(self, packet: bytes) -> bool:
        """Send ``packet`` now or not at all: True if it went (or has no one to go to),
        False if it was dropped whole because the buffer is full (``frames_dropped``).
        Raises OSError, naming the link and the address, when the send failed."""
        if self._udp is not None:
            try:
                sent = self._udp.write(packet)
            except PartialSendError as exc:
                raise PartialSendError(f"{self.url}: {exc}", exc.served, exc.peers) from None
            except OSError as exc:
                raise OSError(f"{self.url}: {exc.strerror}") from None
            if not sent:
                self.frames_dropped += 1
            return sent
        if self._stream:
            return self._write_stream(packet)
        try:
            self._conn.port.sendto(packet, self._dest)
        except OSError as exc:
            if exc.errno in SEND_BUFFER_FULL:
                self.frames_dropped += 1
                return False
            raise OSError(f"{self.url}: sending to {self._dest[0]}:{self._dest[1]} failed: "
                          f"{exc.strerror or exc}") from None
        return True

    def _write_stream(self, packet: bytes) -> bool:
        """A byte stream (TCP, serial) to a peer that may stop reading: a send that the
        buffer cuts short keeps the rest of its frame, which goes before anything else;
        while that rest cannot go, new packets are dropped whole. So the peer sees whole
        frames only and the loop never waits (a blocking send would stall it, and
        pyserial's write with write_timeout=0 loops until the device drains)."""
        pending = self._pending
        if pending:
            n = self._send_some(pending)
            self._pending = pending[n:]
            if self._pending:
                self.frames_dropped += 1
                return False
        n = self._send_some(packet)
        if n == 0 and packet:
            self.frames_dropped += 1
            return False
        self._pending = packet[n:]
        return True

    def _send_some(self, data: bytes) -> int:
        """Bytes of ``data`` the kernel took (0 when its buffer is full)."""
        scheme = self.url.scheme
        try:
            if scheme == "serial":
                return os.write(self._conn.port.fd, data)
            sock = self._conn.port
            if sock is None:  # tcpin with no peer yet: no one to send to
                return len(data)
            return sock.send(data)
        except (BlockingIOError, InterruptedError):
            return 0
        except OSError as exc:
            if exc.errno in SEND_BUFFER_FULL:
                return 0
            raise OSError(f"{self.url}: send failed: {exc.strerror or exc}") from None

    def close(self) -> None:
        if self._udp is not None:
            self._udp.close()
            return
        try:
            self._conn.close()
        except OSError:
            pass


class _TcpClient:
    """The ``tcp`` transport: a non-blocking socket and its connect, begun here and
    finished by ``Link.wait_connected``, so that a peer that does not answer never holds
    the loop (pymavlink's connect blocks; a SIGTERM then waited for it)."""

    def __init__(self, url: LinkUrl, address: tuple[str, int]) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        err = sock.connect_ex(address)
        if err not in (0, errno.EINPROGRESS):
            sock.close()
            raise OSError(f"{url}: cannot open: {os.strerror(err)}")
        self.port = sock
        self.fd = sock.fileno()

    def close(self) -> None:
        self.port.close()


def open_link(url: str, *, source_system: int, source_component: int,
              udp_peer_timeout_s: float = 0.0, address: tuple[str, int] | None = None,
              connect_async: bool = False) -> Link:
    """``Link`` of ``url``; ``address``: the udpout or tcp peer's host already looked up;
    ``connect_async``: a tcp link comes back ``connecting`` (``Link.wait_connected``)
    instead of waiting up to TCP_CONNECT_TIMEOUT_S for its peer."""
    return Link(parse_url(url), source_system=source_system, source_component=source_component,
                udp_peer_timeout_s=udp_peer_timeout_s, address=address,
                connect_async=connect_async)
