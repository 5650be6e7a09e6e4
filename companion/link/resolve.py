"""Host name lookups off the main loop: a ``udpout`` or ``tcp`` link that names its peer.

``getaddrinfo`` blocks for as long as the resolver takes: with a name server that does
not answer, glibc's default is 5 s per try and server, more than the service's
watchdog (WatchdogSec=5s) and far more than its 1 s to exit on SIGTERM. So a link that
names a host looks it up in a thread of its own, and the main loop polls for the
answer (``HostLookup.result``). An IPv4 address is taken as it is, without a thread.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable

LOOKUP_TIMEOUT_S = 10.0  # a lookup still running after this counts as failed
LOOKUP_POLL_S = 0.05  # how often the main loop asks for the answer while one runs


def numeric_address(host: str, port: int) -> tuple[str, int] | None:
    """``(host, port)`` when ``host`` is an IPv4 address (no lookup needed), else None."""
    try:
        socket.inet_pton(socket.AF_INET, host)
    except OSError:
        return None
    return host, port


class HostLookup:
    """One lookup of ``host`` (IPv4, ``socktype``) in a daemon thread, started at once
    (``now_s``: the caller's monotonic clock, which ``timeout_s`` counts on).

    ``result(now_s)``: the ``(address, port)`` when the answer is there, None while the
    lookup runs, OSError (raised, naming the host) when it failed or ran past
    ``timeout_s``. A thread that ran past its time may still be blocked in the resolver;
    ``running`` tells, so that a caller starts no second lookup beside it, and
    ``answer()`` gives what it found once it finished. A thread that cannot be started
    is an OSError.
    ``getaddrinfo`` is ``socket.getaddrinfo`` unless a test hands in its own.
    """

    def __init__(self, host: str, port: int, socktype: int, now_s: float, *,
                 timeout_s: float = LOOKUP_TIMEOUT_S,
                 getaddrinfo: Callable[..., list] = socket.getaddrinfo) -> None:
        self.host = host
        self.port = port
        self._socktype = socktype
        self._getaddrinfo = getaddrinfo
        self._deadline_s = now_s + timeout_s
        self._timeout_s = timeout_s
        self._address: tuple[str, int] | None = None
        self._error: str | None = None
        self._thread = threading.Thread(target=self._run, name=f"lookup {host}", daemon=True)
        try:
            self._thread.start()
        except RuntimeError as exc:  # no thread to be had (a process or memory limit)
            raise OSError(f"cannot resolve {host}: no thread for the lookup ({exc})") from None

    def _run(self) -> None:
        try:
            infos = self._getaddrinfo(self.host, self.port, socket.AF_INET, self._socktype)
            self._address = infos[0][4][:2] if infos else None
            if self._address is None:
                self._error = "no IPv4 address"
        except OSError as exc:
            self._error = exc.strerror or str(exc)
        except Exception as exc:  # a resolver must not kill the thread silently
            self._error = f"{type(exc).__name__}: {exc}"

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def answer(self) -> tuple[str, int] | None:
        """The address a finished lookup found, whenever it came (None: it failed, or it
        is still running)."""
        return None if self._thread.is_alive() else self._address

    def result(self, now_s: float) -> tuple[str, int] | None:
        if self._thread.is_alive():
            if now_s >= self._deadline_s:
                raise OSError(f"cannot resolve {self.host}: no answer from the name server "
                              f"in {self._timeout_s:g} s")
            return None
        if self._error is not None:
            raise OSError(f"cannot resolve {self.host}: {self._error}")
        return self._address
