"""Open a MAVLink link from a pymavlink ``mavutil`` URL; raw bytes in and out.

Accepted: ``udpin:HOST:PORT`` (``udp:`` is the same), ``udpout:HOST:PORT``,
``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, a serial device ``/dev/ttyX[,BAUD]`` (pyserial).
A UDP listen address without a host (``udpin::14550``, ``udpin:14550``) listens on
127.0.0.1: nothing is exposed beyond the machine unless the config names an address.
The framing and decoding are ours (``companion.link.decode``), so only the transport
of pymavlink is used; .tlog files are read by ``companion replay``.
"""

from __future__ import annotations

import socket

from pymavlink import mavutil

from companion.link.mav import mavlink  # noqa: F401  (MAVLINK20 before mavutil)
from companion.link.url import LinkError, LinkUrl, parse_url

__all__ = ["Link", "LinkError", "LinkUrl", "open_link", "parse_url"]

TCP_CONNECT_TIMEOUT_S = 1.0

class Link:
    """An open link: ``fileno()`` for select, ``read()`` (non-blocking, b"" when
    nothing is waiting), ``write(packet)``, ``close()``."""

    def __init__(self, url: LinkUrl, *, source_system: int, source_component: int,
                 udp_peer_timeout_s: float = 0.0) -> None:
        self.url = url
        kwargs = {"source_system": source_system, "source_component": source_component,
                  "dialect": "common",
                  "retries": 0}  # tcp: one connect attempt, no sleeps (reconnect.py retries)
        if url.scheme == "udpin":
            _claim_udp_port(url)
        old_timeout = socket.getdefaulttimeout()
        try:
            if url.scheme == "serial":
                self._conn = mavutil.mavlink_connection(url.target, baud=url.baud, **kwargs)
            else:
                # a TCP connect to a host that does not answer must not stall the loop
                # (and the watchdog) for the kernel's ~2 min: pymavlink's socket takes this
                socket.setdefaulttimeout(TCP_CONNECT_TIMEOUT_S if url.scheme == "tcp" else None)
                self._conn = mavutil.mavlink_connection(str(url), **kwargs)
        except (OSError, ValueError) as exc:
            raise OSError(f"{url}: cannot open: {exc}") from exc
        except Exception as exc:  # pymavlink raises plain Exception for some failures
            raise OSError(f"{url}: cannot open: {exc}") from exc
        finally:
            socket.setdefaulttimeout(old_timeout)
        port = getattr(self._conn, "port", None)
        if url.scheme == "serial" and hasattr(port, "write_timeout"):
            port.write_timeout = 0  # never block the loop on a peer that does not read
        if isinstance(port, socket.socket) and port.type == socket.SOCK_DGRAM:
            try:
                port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
                if url.scheme == "udpin":
                    # pymavlink binds with SO_REUSEADDR, which lets a second program bind
                    # the same port and take every datagram; without it, its bind fails
                    port.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 0)
            except OSError:
                pass
        if url.scheme == "udpin" and udp_peer_timeout_s > 0:
            # pymavlink sends to every address heard from; one silent this long is dropped
            # (it keeps the last), and comes back with its next datagram
            self._conn.timeout = udp_peer_timeout_s
        self.is_listener = url.scheme in ("udpin", "tcpin")

    def fileno(self) -> int:
        return self._conn.fd

    def read(self) -> bytes:
        """Waiting bytes, b"" if none. Raises OSError when the link is gone: a serial
        device that vanished (pyserial's SerialException), a TCP reset or close."""
        if self.url.scheme == "tcp":  # the socket itself: pymavlink prints and closes on EOF
            try:
                data = self._conn.port.recv(65536)
            except (BlockingIOError, InterruptedError):
                return b""
            if not data:
                raise ConnectionError(f"{self.url}: closed by the peer")
            return data
        data = self._conn.recv(65536) if self.url.scheme != "udpin" else self._conn.recv()
        if not data:
            return b""
        return data if isinstance(data, bytes) else bytes(data, "latin-1") \
            if isinstance(data, str) else bytes(data)

    @property
    def has_peer(self) -> bool:
        """False while a UDP listener has heard nobody (it has no one to send to)."""
        clients = getattr(self._conn, "clients", None)
        return True if clients is None or self.url.scheme != "udpin" else bool(clients)

    def write(self, packet: bytes) -> None:
        try:
            if self.url.scheme == "tcp":
                self._conn.port.send(packet)
            else:
                self._conn.write(packet)
        except OSError:
            pass  # a link without a peer (yet), or gone: the next read says which

    def close(self) -> None:
        try:
            self._conn.close()
        except OSError:
            pass


def _claim_udp_port(url: LinkUrl) -> None:
    """Raise if another socket already listens on ``url``'s UDP address: pymavlink's
    SO_REUSEADDR bind would share the port with it, and on Linux the last one bound gets
    the datagrams, so one of the two would go silent without an error."""
    host, _, port = url.target.rpartition(":")
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host or "0.0.0.0", int(port)))
    except OSError as exc:
        raise OSError(f"{url}: cannot listen: {exc.strerror or exc} (is another companion "
                      "or MAVLink tool on that port?)") from None
    finally:
        probe.close()


def open_link(url: str, *, source_system: int, source_component: int,
              udp_peer_timeout_s: float = 0.0) -> Link:
    return Link(parse_url(url), source_system=source_system, source_component=source_component,
                udp_peer_timeout_s=udp_peer_timeout_s)
