"""Link URLs: pymavlink mavutil forms, loopback unless an address is named."""

from __future__ import annotations

import pytest

from companion.link.url import LinkError, LinkUrl, parse_url


@pytest.mark.parametrize(("url", "expected"), [
    ("udpin:127.0.0.1:14550", LinkUrl("udpin", "127.0.0.1:14550")),
    ("udpin::14550", LinkUrl("udpin", "127.0.0.1:14550")),       # no host: loopback
    ("udpin:14550", LinkUrl("udpin", "127.0.0.1:14550")),
    ("udp:0.0.0.0:14550", LinkUrl("udpin", "0.0.0.0:14550")),     # named: as asked
    ("udpout:10.0.0.1:14550", LinkUrl("udpout", "10.0.0.1:14550")),
    ("tcp:localhost:5760", LinkUrl("tcp", "localhost:5760")),
    ("tcpin::5760", LinkUrl("tcpin", "127.0.0.1:5760")),
    ("/dev/ttyAMA0,921600", LinkUrl("serial", "/dev/ttyAMA0", 921600)),
    ("/dev/ttyUSB0", LinkUrl("serial", "/dev/ttyUSB0", 115200)),
])
def test_accepted_urls(url: str, expected: LinkUrl) -> None:
    assert parse_url(url) == expected


@pytest.mark.parametrize(("url", "message"), [
    ("flight.tlog", "use 'companion replay flight.tlog'"),
    ("serial:/dev/ttyS0", "unknown link type 'serial'"),
    ("udpout::14550", "udpout needs a host"),
    ("udpin:127.0.0.1:99999", "port must be within [1, 65535]"),
    ("udpin:127.0.0.1", "expected udpin:HOST:PORT"),
    ("/dev/ttyS0,fast", "baud rate must be an integer"),
    ("localhost", "expected udpin:HOST:PORT, udpout:HOST:PORT"),
    ("udpin:[::1]:14550", "IPv6 addresses are not supported"),
    ("udpout:fe80::1:14550", "IPv6 addresses are not supported"),
    ("tcp:[2001:db8::1]:5760", "IPv6 addresses are not supported"),
])
def test_rejected_urls_say_why(url: str, message: str) -> None:
    with pytest.raises(LinkError, match=message.replace("[", r"\[").replace("(", r"\(")):
        parse_url(url)


def test_str_round_trips_for_mavutil() -> None:
    assert str(parse_url("udpin::14550")) == "udpin:127.0.0.1:14550"
    assert str(parse_url("/dev/ttyAMA0,57600")) == "/dev/ttyAMA0,57600"
