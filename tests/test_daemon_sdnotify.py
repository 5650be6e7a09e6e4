"""sd_notify datagrams, read from a unix datagram socket the test binds."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from companion.service.sdnotify import Notifier


def _bind(path_or_abstract: str) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path_or_abstract)
    s.settimeout(2.0)
    return s


def test_path_socket_gets_ready_status_watchdog_stopping(tmp_path: Path) -> None:
    path = str(tmp_path / "notify")
    server = _bind(path)
    n = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "4000000",
                  "WATCHDOG_PID": str(os.getpid())})
    assert n.enabled and n.watchdog_interval_s == 2.0
    assert n.ready("link up")
    assert server.recv(4096) == b"READY=1\nSTATUS=link up"
    n.watchdog()
    assert server.recv(4096) == b"WATCHDOG=1"
    n.status("imu 200 Hz\nout 20 Hz")
    assert server.recv(4096) == b"STATUS=imu 200 Hz out 20 Hz"
    n.stopping()
    assert server.recv(4096) == b"STOPPING=1"
    server.close()


def test_abstract_socket_name_starting_with_at() -> None:
    name = f"companion-test-{os.getpid()}"
    server = _bind("\0" + name)
    n = Notifier({"NOTIFY_SOCKET": "@" + name})
    assert n.ready()
    assert server.recv(4096) == b"READY=1"
    server.close()


@pytest.mark.parametrize("env", [{}, {"NOTIFY_SOCKET": ""}, {"NOTIFY_SOCKET": "relative"}])
def test_without_a_socket_everything_is_a_no_op(env: dict) -> None:
    n = Notifier(env)
    assert not n.enabled and not n.ready() and not n.watchdog()
    assert n.watchdog_interval_s is None


def test_watchdog_for_another_pid_is_not_ours(tmp_path: Path) -> None:
    n = Notifier({"NOTIFY_SOCKET": str(tmp_path / "x"), "WATCHDOG_USEC": "1000000",
                  "WATCHDOG_PID": "1"})
    assert n.watchdog_interval_s is None


def test_vanished_socket_is_counted_not_raised(tmp_path: Path) -> None:
    n = Notifier({"NOTIFY_SOCKET": str(tmp_path / "gone")})
    assert not n.ready()
    assert n.errors == 1
