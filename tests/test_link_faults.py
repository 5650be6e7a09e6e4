"""Link faults that used to pass unseen, on real sockets on 127.0.0.1: a ``tcpin`` peer
that closes (a busy loop), a listen address that is not ours (a config error, not
"another tool on the port")."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from robust_helpers import DaemonProc, free_port, mavlink2, write_config

LINK = {"reconnect_initial_s": 0.1, "reconnect_max_s": 1.0, "status_interval_s": 0.5,
        "heartbeat_rate_hz": 10.0}
CPU_BOUND = 0.3  # share of one core: a busy loop takes ~1, an idle daemon a few %


def _cpu_share(pid: int, seconds: float) -> float:
    """CPU time of ``pid`` per wall second over ``seconds``, from /proc/PID/stat."""
    def ticks() -> int:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])  # utime + stime
    hz = os.sysconf("SC_CLK_TCK")
    c0, t0 = ticks(), time.monotonic()
    time.sleep(seconds)
    return (ticks() - c0) / hz / (time.monotonic() - t0)


def _heartbeat() -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    return mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav)  # a fixed-wing ArduPilot


def _messages(data: bytes) -> tuple[list, int]:
    """(messages, bad data blocks) pymavlink finds in a byte stream."""
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    msgs = mav.parse_buffer(data) or []
    good = [m for m in msgs if m.get_type() != "BAD_DATA"
            and not m.get_type().startswith("UNKNOWN_")]  # a cut frame's garbled id
    return good, len(msgs) - len(good)


def _recv_for(sock: socket.socket, seconds: float) -> bytes:
    sock.settimeout(0.1)
    got, deadline = b"", time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            chunk = sock.recv(65536)
        except TimeoutError:
            continue
        if not chunk:
            break
        got += chunk
    return got


@pytest.mark.slow
@pytest.mark.parametrize("how", ["shutdown", "close"])
def test_a_tcpin_peer_that_closes_is_logged_and_the_next_one_accepted(
        tmp_path: Path, how: str) -> None:
    """pymavlink's tcpin returns '' on EOF without closing: the socket stayed readable
    and the loop spun on it. Now EOF is "closed by the peer", as on tcp:, and the link
    listens again."""
    port = free_port(socket.SOCK_STREAM)
    cfg = write_config(tmp_path / "c.yaml", link=LINK)
    d = DaemonProc(tmp_path, cfg, f"tcpin:127.0.0.1:{port}")
    try:
        assert d.wait_for(d.ready, 20), "\n".join(d.stderr)
        peer = socket.create_connection(("127.0.0.1", port), timeout=5)
        peer.sendall(_heartbeat())
        time.sleep(0.3)
        if how == "shutdown":
            peer.shutdown(socket.SHUT_WR)
        else:
            peer.close()
        # a FIN is "closed by the peer"; a close with our heartbeats unread is a reset
        assert d.wait_for(lambda: d.log_has("closed by the peer") if how == "shutdown"
                          else d.log_has("Connection reset by peer"), 5), d.stderr[-5:]
        share = _cpu_share(d.proc.pid, 3.0)
        assert share < CPU_BOUND, share
        peer.close()
        deadline = time.monotonic() + 10
        while True:  # listening again after the backoff (0.1 s, then at most 1 s)
            try:
                second = socket.create_connection(("127.0.0.1", port), timeout=5)
                break
            except ConnectionRefusedError:
                assert time.monotonic() < deadline
                time.sleep(0.05)
        try:
            second.sendall(_heartbeat())
            msgs, _ = _messages(_recv_for(second, 1.5))
            assert any(m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191
                       for m in msgs), msgs[:3]
        finally:
            second.close()
        assert d.proc.poll() is None
    finally:
        assert d.stop() == 0
    assert "Traceback" not in "\n".join(d.stderr)


def _run(url: str) -> subprocess.CompletedProcess:
    cfg = Path(__file__).resolve().parents[1] / "config" / "f16.yaml"
    return subprocess.run([sys.executable, "-m", "companion.service.cli", "run", "--config",
                           str(cfg), "--link", url], capture_output=True, text=True,
                          timeout=60)


@pytest.mark.slow
@pytest.mark.parametrize(("scheme", "host", "message"), [
    ("udpin", "nonexist.invalid", "nonexist.invalid is not a known host name"),
    ("udpin", "8.8.8.8", "8.8.8.8 is not an address of this machine"),
    ("tcpin", "nonexist.invalid", "nonexist.invalid is not a known host name"),
    ("tcpin", "8.8.8.8", "8.8.8.8 is not an address of this machine"),
])
def test_a_listen_address_that_is_not_ours_is_a_config_error(
        scheme: str, host: str, message: str) -> None:
    port = free_port()
    proc = _run(f"{scheme}:{host}:{port}")
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert "another companion" not in proc.stderr and "Traceback" not in proc.stderr
