"""A link that survives its transport: lost -> reopened with bounded exponential backoff.

A serial device that vanishes, a TCP peer that resets or closes, a socket error: the
link goes DOWN, and ``poll(now_s)`` reopens it after a delay that starts at
``initial_s`` and doubles with every failed attempt up to ``max_s``, each delay times a
random factor in [0.75, 1.25] (jitter: several companions on one bus do not retry in
step). While DOWN, ``fileno()`` is None so the caller's select() sleeps until
``next_attempt_s`` (no busy loop). The backoff starts over once a reopened link has
delivered a valid frame (``accept_sender``). A TCP or serial link that is not there at
start is retried the same way (``WAITED_FOR_AT_START``; also ``udpout``, whose host may
not resolve yet). A
``udpout`` or ``tcp`` peer named by a host name is looked up before each open in a
thread (``companion.link.resolve``), and a ``tcp`` connect completes in the kernel
while ``poll`` asks every ``CONNECT_POLL_S`` (up to TCP_CONNECT_TIMEOUT_S): the link is
DOWN meanwhile and the loop runs on, pinging the watchdog and answering signals. A UDP
listener never goes down on its own: a peer that went away is a silent link, which the
engine reports (``Engine.poll``).

Sends: on a stream (TCP, serial) a send that fails means the connection is gone: the
link goes DOWN at once. On UDP each send is its own attempt: the link stays open,
``state`` is "failing" (``reason`` the error, with the address) until one succeeds; on
``udpin`` a send that some peers got and one did not is warned the same way, and
counted (``peer_send_failures``), with the state left "up";
warned at the first failure and then at most every ``WARN_EVERY_S`` with the count. A
peer that does not read fills the buffer: whole packets are dropped, counted and
warned the same way (the state stays "up").
"""

from __future__ import annotations

import logging
import random
import socket
import time
from collections.abc import Callable

from companion.link.connection import STREAMS, TCP_CONNECT_TIMEOUT_S, Link, open_link
from companion.link.resolve import LOOKUP_POLL_S, HostLookup, numeric_address
from companion.link.udp_listener import PartialSendError
from companion.link.url import LinkError, parse_url

log = logging.getLogger("companion")

# Links that may come up after us (a mavlink-router's TCP server, a USB serial adapter
# still enumerating): not there at start, they are retried like a lost one
WAITED_FOR_AT_START = ("tcp", "serial", "udpout")
CONNECT_POLL_S = 0.01  # how often a TCP connect under way is asked whether it completed
WARN_EVERY_S = 10.0  # repeated send failures and drops: one warning per this, with a count


class _Throttle:
    """Counts events and says when a warning about those since the last one is due: at
    the first, then at most every ``WARN_EVERY_S``."""

    __slots__ = ("next_s", "pending")

    def __init__(self) -> None:
        self.pending = 0
        self.next_s = 0.0

    def due(self, now_s: float) -> int:
        """Count one event; how many came since the last warning if one is due now, else 0."""
        self.pending += 1
        if now_s < self.next_s:
            return 0
        n, self.pending, self.next_s = self.pending, 0, now_s + WARN_EVERY_S
        return n


class Backoff:
    """Delays initial_s, 2 initial_s, 4 initial_s, ... <= max_s, each times U(0.75, 1.25);
    one that would pass max_s is drawn in [0.75 max_s, max_s] (still jittered)."""

    def __init__(self, initial_s: float, max_s: float, rng: random.Random) -> None:
        if not 0 < initial_s <= max_s:
            raise ValueError(f"need 0 < initial_s <= max_s, got {initial_s}, {max_s}")
        self.initial_s = initial_s
        self.max_s = max_s
        self.rng = rng
        self.attempts = 0

    def next_delay_s(self) -> float:
        base = min(self.max_s, self.initial_s * (2.0 ** min(self.attempts, 60)))
        self.attempts += 1
        d = base * self.rng.uniform(0.75, 1.25)
        return d if d <= self.max_s else self.max_s * self.rng.uniform(0.75, 1.0)

    def reset(self) -> None:
        self.attempts = 0


class ReconnectingLink:
    """``Link`` plus DOWN/UP state; see the module docstring.

    ``read()`` returns b"" while down or when nothing waits; a transport error marks
    the link down (logged once, with the retry delay). ``on_change(state, text)`` is
    called on every change, for sd_notify STATUS."""

    def __init__(self, url: str, *, source_system: int, source_component: int,
                 initial_s: float = 0.1, max_s: float = 5.0, rng: random.Random | None = None,
                 opener: Callable[..., Link] = open_link,
                 on_change: Callable[[str, str], None] | None = None,
                 udp_peer_timeout_s: float = 0.0,
                 getaddrinfo: Callable[..., list] = socket.getaddrinfo) -> None:
        self._url = url
        self._getaddrinfo = getaddrinfo
        self._kw = {"source_system": source_system, "source_component": source_component,
                    "udp_peer_timeout_s": udp_peer_timeout_s}
        self._opener = opener
        self.backoff = Backoff(initial_s, max_s, rng or random.Random())
        self.on_change = on_change
        self.url = parse_url(url)  # a bad URL raises LinkError
        self.state = "up"
        self.reason = ""
        self.next_attempt_s = float("inf")
        self.lost_at_s: float | None = None
        self.losses = 0
        self.reconnects = 0
        self.failed_attempts = 0
        self.last_outage_s: float | None = None
        self.send_failures = 0
        self.frames_dropped = 0  # whole packets dropped on a full buffer (all opens)
        self.peer_send_failures = 0  # udpin sends that some peers did not get
        self._fail_warn, self._peer_warn, self._drop_warn = _Throttle(), _Throttle(), _Throttle()
        self._failing_since_s = 0.0  # the current run of failed sends (state "failing")
        self._failures_at_start = 0
        self._episode_warned = False  # that run was warned about: its end is logged too
        self._fresh = False  # reopened, no valid frame yet
        # a udpout or tcp peer named by a host name: looked up off the main loop before
        # each open (``companion.link.resolve``), never by the opener
        self._host: tuple[str, int] | None = None
        self._lookup: HostLookup | None = None
        self._abandoned: HostLookup | None = None  # timed out, its thread still blocked
        self._address: tuple[str, int] | None = None  # what the host name was last
        self._connecting: Link | None = None  # tcp: opened, its connect under way
        self._connect_deadline_s = 0.0
        self.link: Link | None = None
        if self.url.scheme in ("udpout", "tcp"):
            host, _, port = self.url.target.rpartition(":")
            if numeric_address(host, int(port)) is None:
                self._host = (host, int(port))
            if self._host is not None or self.url.scheme == "tcp":  # opened by poll()
                self.state = "down"
                self.reason = f"looking up {host}" if self._host else "connecting"
                self.next_attempt_s = time.monotonic()
                self._changed(f"link {self.url}: {self.reason}")
                if self._host is not None:
                    log.info("link %s: looking up %s", self.url, host)
                return
        try:
            self.link = opener(url, **self._kw)
        except OSError as exc:
            if self.url.scheme not in WAITED_FOR_AT_START:
                raise  # a listener that cannot bind: the port or address is wrong
            self.link = None
            self._down(str(exc), time.monotonic(), "not there at start")

    # --- transport ------------------------------------------------------------------

    def fileno(self) -> int | None:
        return self.link.fileno() if self.link is not None else None

    @property
    def has_peer(self) -> bool:
        return self.link is not None and self.link.has_peer

    @property
    def is_listener(self) -> bool:
        return self.link is not None and self.link.is_listener

    def read(self, now_s: float) -> bytes:
        if self.link is None:
            return b""
        try:
            data = self.link.read()
        except OSError as exc:
            self.lost(str(exc) or type(exc).__name__, now_s)
            return b""
        return data

    @property
    def rx_ns(self) -> int | None:
        return self.link.rx_ns if self.link is not None else None

    def accept_sender(self) -> None:
        """What was read last held a valid MAVLink frame: the sender is a peer, and a
        reopened link that carries one is back (its backoff starts over; bytes alone do
        not: a peer that sends a little and closes was redialled at the shortest delay)."""
        if self.link is not None:
            self.link.accept_sender()
            if self._fresh:
                self._fresh = False
                self.backoff.reset()

    def write(self, packet: bytes) -> None:
        link = self.link
        if link is None:
            return
        try:
            sent = link.write(packet)
        except PartialSendError as exc:  # udpin: the link works, one peer is not served
            self._peer_failed(str(exc), exc.served, exc.peers, time.monotonic())
            if self.state == "failing":
                self._send_works(time.monotonic())
            return
        except OSError as exc:
            self._send_failed(str(exc) or type(exc).__name__, time.monotonic())
            return
        if not sent:
            self._dropped(time.monotonic())
        elif self.state == "failing":
            self._send_works(time.monotonic())

    def close(self) -> None:
        for link in (self.link, self._connecting):
            if link is not None:
                link.close()
        self.link = self._connecting = None

    # --- state --------------------------------------------------------------------

    def lost(self, reason: str, now_s: float) -> None:
        if self.link is None:
            return
        self.link.close()
        self.link = None
        self.losses += 1
        self._down(reason, now_s, "lost")

    def _send_failed(self, reason: str, now_s: float) -> None:
        if self.url.scheme in STREAMS:  # a connection or device that is gone
            self.lost(reason, now_s)
            return
        reason = reason.removeprefix(f"{self.url}: ")  # the status and log name the link
        self.send_failures += 1
        if self.state != "failing" or reason != self.reason:
            self.state = "failing"
            self.reason = reason
            self._failing_since_s = now_s
            self._failures_at_start = self.send_failures - 1
            self._episode_warned = False
        n = self._fail_warn.due(now_s)
        if n:
            log.warning("link %s: %s%s (the link stays open: each send tries again)",
                        self.url, reason, "" if n == 1 else f" ({n} sends failed since the "
                        "last warning)")
            self._episode_warned = True
            self._changed(f"link {self.url}: sends fail ({reason})")

    def _send_works(self, now_s: float) -> None:
        self.state = "up"
        self.reason = ""
        if self._episode_warned:  # a flapping link: one warning and one of these per 10 s
            n = self.send_failures - self._failures_at_start
            log.info("link %s: sends work again after %d failed over %.1f s", self.url, n,
                     now_s - self._failing_since_s)
            self._changed(f"link {self.url}: sends work again")

    def _peer_failed(self, reason: str, served: int, peers: int, now_s: float) -> None:
        """A udpin send that some peers got: counted, warned at most every WARN_EVERY_S;
        the state stays "up" (the autopilot and the other ground stations get it)."""
        self.peer_send_failures += 1
        n = self._peer_warn.due(now_s)
        if n:
            log.warning("link %s: %s (%d of %d peers served%s)", self.url,
                        reason.removeprefix(f"{self.url}: "), served, peers,
                        "" if n == 1 else f"; {n} such sends since the last warning")

    def _dropped(self, now_s: float) -> None:
        self.frames_dropped += 1
        n = self._drop_warn.due(now_s)
        if n:
            log.warning("link %s: send buffer full (a peer or device that does not read): "
                        "%d packet%s dropped whole (%d in all)", self.url, n,
                        "" if n == 1 else "s", self.frames_dropped)

    def _down(self, reason: str, now_s: float, how: str) -> None:
        """DOWN from ``now_s`` (the link already closed), the next attempt after a backoff."""
        self.state = "down"
        self.reason = reason
        self.lost_at_s = now_s
        delay = self.backoff.next_delay_s()
        self.next_attempt_s = now_s + delay
        log.warning("link %s %s: %s; reconnecting in %.2f s", self.url, how, reason, delay)
        self._changed(f"link {self.url} down ({reason}); retry in {delay:.1f} s")

    def poll(self, now_s: float) -> bool:
        """Try to reopen when due; True if the link came back."""
        if self.link is not None or now_s < self.next_attempt_s:
            return False
        try:
            link = self._open(now_s)
        except (OSError, LinkError) as exc:  # LinkError: a listen address gone meanwhile
            self.failed_attempts += 1
            delay = self.backoff.next_delay_s()
            self.next_attempt_s = now_s + delay
            self.reason = str(exc)
            if self.lost_at_s is None:  # the first open failed: down from now on
                self.lost_at_s = now_s
                log.warning("link %s not there at start: %s; next attempt in %.2f s",
                            self.url, exc, delay)
            elif self.backoff.attempts <= 3 or self.backoff.attempts % 10 == 0:
                log.warning("link %s: reconnect attempt %d failed: %s; next in %.2f s",
                            self.url, self.backoff.attempts, exc, delay)
            self._changed(f"link {self.url} down ({exc}); retry in {delay:.1f} s")
            return False
        if link is None:  # a lookup or a connect under way: asked again soon
            return False
        self.link = link
        self.state = "up"
        self.reason = ""
        self.next_attempt_s = float("inf")
        self._fresh = True
        if self.lost_at_s is None:  # the first open, at its first attempt
            log.info("link %s up", self.url)
            self._changed(f"link {self.url} up")
            return True
        self.reconnects += 1
        self.last_outage_s = now_s - self.lost_at_s
        log.info("link %s reconnected after %.2f s (%d attempt%s)", self.url,
                 self.last_outage_s, self.backoff.attempts,
                 "" if self.backoff.attempts == 1 else "s")
        self._changed(f"link {self.url} reconnected")
        return True

    def _open(self, now_s: float) -> Link | None:
        """One step of opening: the open link, or None while its host's lookup or its
        TCP connect is under way (``next_attempt_s`` then says when to ask again).
        Raises OSError (or LinkError) when this attempt failed."""
        pending = self._connecting
        if pending is None:
            kw = self._kw
            if self._host is not None:
                address = self._looked_up(now_s)
                if address is None:  # still looking: ask again soon, the loop runs on
                    self.next_attempt_s = now_s + LOOKUP_POLL_S
                    return None
                if address != self._address:  # logged once, and again if it moves
                    log.info("link %s: %s is %s", self.url, self._host[0], address[0])
                    self._address = address
                kw = {**kw, "address": address}
            if self.url.scheme == "tcp":
                kw = {**kw, "connect_async": True}
            pending = self._opener(self._url, **kw)
            if not getattr(pending, "connecting", False):
                return pending
            self._connecting = pending
            self._connect_deadline_s = now_s + TCP_CONNECT_TIMEOUT_S
            self.reason = "connecting"
            self._changed(f"link {self.url}: connecting")
        try:
            done = pending.wait_connected(0.0)
            if not done and now_s >= self._connect_deadline_s:
                raise OSError(f"{self.url}: cannot open: no answer in "
                              f"{TCP_CONNECT_TIMEOUT_S:g} s")
        except OSError:
            self._connecting = None
            pending.close()
            raise
        if not done:
            self.next_attempt_s = now_s + CONNECT_POLL_S
            return None
        self._connecting = None
        return pending

    def _looked_up(self, now_s: float) -> tuple[str, int] | None:
        """The peer's address once its lookup answered, None while it runs; raises
        OSError when it failed or timed out. Each open looks the name up afresh (the
        peer may have moved); never two lookups at once (a resolver that hangs would
        pile up threads)."""
        lk = self._lookup
        if lk is None:
            late = self._abandoned
            if late is not None:
                if late.running:
                    raise OSError(f"cannot resolve {self._host[0]}: the last lookup is still "
                                  "waiting for the name server")
                self._abandoned = None
                # it answered after its time: a slow name server's answer is an answer
                # (each new lookup would time out the same way)
                address = late.answer()
                if address is not None:
                    return address
            kind = socket.SOCK_DGRAM if self.url.scheme == "udpout" else socket.SOCK_STREAM
            lk = self._lookup = HostLookup(*self._host, kind, now_s,
                                           getaddrinfo=self._getaddrinfo)
        try:
            address = lk.result(now_s)
        except OSError:
            self._lookup = None
            if lk.running:
                self._abandoned = lk
            raise
        if address is not None:
            self._lookup = None
        return address

    def _changed(self, text: str) -> None:
        if self.on_change is not None:
            self.on_change(self.state, text)

    def as_dict(self) -> dict:
        return {"state": self.state, "losses": self.losses, "reconnects": self.reconnects,
                "failed_attempts": self.failed_attempts, "last_outage_s": self.last_outage_s,
                "send_failures": self.send_failures, "frames_dropped": self.frames_dropped,
                "peer_send_failures": self.peer_send_failures}
