"""Link URLs in pymavlink ``mavutil`` form, checked without importing pymavlink.

``udpin:HOST:PORT`` (``udp:`` is the same), ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
``tcpin:HOST:PORT``, a serial device ``/dev/ttyX[,BAUD]``. A UDP/TCP listen address
without a host (``udpin::14550``, ``udpin:14550``) listens on 127.0.0.1. IPv4 only
(pymavlink's sockets are): an IPv6 address is refused as such.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

_HOSTPORT = re.compile(r"^(?P<host>[^:]*):(?P<port>\d{1,5})$")


class LinkError(ValueError):
    """A link URL that cannot be used."""


@dataclass(frozen=True)
class LinkUrl:
    scheme: str  # "udpin", "udpout", "tcp", "tcpin", "serial"
    target: str  # host:port, or device path
    baud: int = 115200

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"{self.target},{self.baud}"
        return f"{self.scheme}:{self.target}"


def parse_url(url: str) -> LinkUrl:
    """Normalise and check a link URL (raises LinkError naming the problem)."""
    url = url.strip()
    if url.lower().endswith((".tlog", ".log")):
        raise LinkError(f"{url}: a log file is not a live link; use 'companion replay {url}'")
    if url.startswith("/dev/") or url.startswith("COM"):
        dev, _, baud = url.partition(",")
        b = 115200
        if baud:
            if not baud.isdigit() or not 50 <= int(baud) <= 20_000_000:
                raise LinkError(f"{url}: baud rate must be an integer within [50, 20000000]")
            b = int(baud)
        return LinkUrl("serial", dev, b)
    scheme, sep, rest = url.partition(":")
    if not sep:
        raise LinkError(f"{url}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                        f"tcpin:HOST:PORT or /dev/DEVICE,BAUD")
    if scheme == "udp":
        scheme = "udpin"
    if scheme not in ("udpin", "udpout", "tcp", "tcpin"):
        raise LinkError(f"{url}: unknown link type {scheme!r} (udpin, udpout, tcp, tcpin, "
                        f"/dev/...)")
    if scheme in ("udpin", "tcpin") and rest.isdigit():
        rest = ":" + rest
    m = _HOSTPORT.match(rest)
    if m is None and (rest.startswith("[") or rest.count(":") > 1):
        raise LinkError(f"{url}: IPv6 addresses are not supported (the links are IPv4): "
                        f"expected {scheme}:HOST:PORT with an IPv4 address or a host name")
    if m is None:
        raise LinkError(f"{url}: expected {scheme}:HOST:PORT")
    host, port = m.group("host"), int(m.group("port"))
    if not 1 <= port <= 65535:
        raise LinkError(f"{url}: port must be within [1, 65535], got {port}")
    if not host:
        if scheme in ("udpout", "tcp"):
            raise LinkError(f"{url}: {scheme} needs a host")
        host = "127.0.0.1"
    return LinkUrl(scheme, f"{host}:{port}")


