"""MAVLink 2 signing against pymavlink: what we sign verifies there, what it signs verifies
here; tampered, replayed, too-old and unsigned packets are refused and counted; the key
file must be readable by its owner only (else config error, exit 2); the daemon signs its
output."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from robust_helpers import DaemonProc, free_port, write_config
from test_link_encode import _prediction

from companion.link.decode import StreamFramer
from companion.link.encode import Encoder
from companion.link.signing import (
    SignatureChecker,
    SigningKeyError,
    load_key,
    signing_timestamp,
)
from companion.service.config import ConfigError, load_config

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink2

KEY = bytes(range(1, 33))


def _key_file(tmp: Path, mode: int = 0o600, data: bytes = KEY) -> Path:
    p = tmp / "signing.key"
    p.write_bytes(data)
    os.chmod(p, mode)
    return p


def _pymav(key: bytes | None, sysid: int = 1, link_id: int = 0, ts: int | None = None):
    m = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    m.robust_parsing = True
    if key is not None:
        m.signing.secret_key = key
        m.signing.link_id = link_id
        m.signing.timestamp = signing_timestamp() if ts is None else ts
        m.signing.sign_outgoing = True
    return m


def test_packets_we_sign_verify_in_pymavlink_and_a_wrong_key_fails() -> None:
    enc = Encoder(1, signing_key=KEY, signing_link_id=7)
    pkts = [enc.heartbeat(4), enc.trajectory(_prediction()), enc.statustext(6, "hello")]
    rx = _pymav(KEY)
    rx.signing.sign_outgoing = False
    msgs = [rx.parse_char(bytearray(p)) for p in pkts]
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "TRAJECTORY_REPRESENTATION_WAYPOINTS",
                                            "STATUSTEXT"]
    assert rx.signing.goodsig_count == 3 and rx.signing.badsig_count == 0
    assert all(p[2] & 1 and len(p) > 13 and p[-13] == 7 for p in pkts)
    wrong = _pymav(bytes(32))
    for p in pkts:
        wrong.parse_char(bytearray(p))
    assert wrong.signing.goodsig_count == 0 and wrong.signing.badsig_count == 3


def test_packets_pymavlink_signs_verify_here_and_bad_ones_are_counted() -> None:
    tx = _pymav(KEY, link_id=3)
    good = [mavlink2.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3).pack(tx) for _ in range(5)]
    checker = SignatureChecker(KEY, require_signed=True)
    framer = StreamFramer(checker)
    assert len(framer.feed(b"".join(good))) == 5 and checker.good == 5
    # replayed: the same packets again (timestamps not newer)
    assert framer.feed(b"".join(good)) == [] and checker.replayed == 5
    # tampered: a payload byte changed and the CRC made valid again (CRC_EXTRA 50)
    from pymavlink.generator.mavcrc import x25crc

    t = bytearray(mavlink2.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3).pack(tx))
    t[12] ^= 0x01
    crc = x25crc(bytes(t[1:10 + t[1]]))
    crc.accumulate(bytes([50]))
    t[10 + t[1]:12 + t[1]] = crc.crc.to_bytes(2, "little")
    assert framer.feed(bytes(t)) == [] and checker.bad_signature == 1
    # unsigned, while signed input is required
    plain = mavlink2.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3).pack(_pymav(None))
    assert framer.feed(plain) == [] and checker.unsigned_rejected == 1
    # a new stream (another link id) more than a minute older than what we know
    old = _pymav(KEY, link_id=9, ts=checker.timestamp - 61 * 100_000)
    assert framer.feed(mavlink2.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3).pack(old)) == []
    assert checker.replayed == 6
    # a forged packet cannot push the stream forward: the real sender is still heard
    forged = _pymav(bytes(32), link_id=3, ts=tx.signing.timestamp + 10**9)
    assert framer.feed(mavlink2.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3).pack(forged)) == []
    assert len(framer.feed(mavlink2.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3).pack(tx))) == 1
    assert framer.rejected_signing == 5 + 1 + 1 + 1 + 1


def test_unsigned_input_passes_unless_signed_input_is_required() -> None:
    plain = mavlink2.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3).pack(_pymav(None))
    checker = SignatureChecker(KEY)
    assert len(StreamFramer(checker).feed(plain)) == 1 and checker.unsigned_accepted == 1


def test_the_key_file_must_be_owner_only_and_32_bytes(tmp_path: Path) -> None:
    assert load_key(_key_file(tmp_path)) == KEY
    assert load_key(_key_file(tmp_path, 0o400)) == KEY  # as systemd's LoadCredential= gives
    with pytest.raises(SigningKeyError, match="got 0200"):  # not even its owner may read it
        load_key(_key_file(tmp_path, 0o200))
    with pytest.raises(SigningKeyError, match="got 0700"):
        load_key(_key_file(tmp_path, 0o700))
    assert load_key(_key_file(tmp_path, data=KEY.hex().encode() + b"\n")) == KEY
    with pytest.raises(SigningKeyError, match=r"owner only \(mode 0600 or 0400\), got 0644"):
        load_key(_key_file(tmp_path, 0o644))
    with pytest.raises(SigningKeyError, match="32 raw bytes or 64 hex digits"):
        load_key(_key_file(tmp_path, data=b"short"))
    with pytest.raises(SigningKeyError, match="cannot open"):
        load_key(tmp_path / "missing.key")
    with pytest.raises(ConfigError, match=r"link\.require_signed_input: needs"):
        load_config(text="schema_version: 1\nlink: {require_signed_input: true}\n")


def test_the_daemon_refuses_a_key_others_can_read_with_exit_2(tmp_path: Path) -> None:
    key = _key_file(tmp_path, 0o640)
    cfg = write_config(tmp_path / "c.yaml", link={"signing_key_file": str(key)})
    r = subprocess.run([sys.executable, "-m", "companion.service.cli", "run", "--config",
                        str(cfg), "--link", f"udpin:127.0.0.1:{free_port()}"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert "link.signing_key_file" in r.stderr and "(mode 0600 or 0400), got 0640" in r.stderr


@pytest.mark.slow
def test_the_daemon_signs_its_output_and_drops_unsigned_input(tmp_path: Path) -> None:
    key = _key_file(tmp_path)
    cfg = write_config(tmp_path / "c.yaml", link={
        "signing_key_file": str(key), "require_signed_input": True, "signing_link_id": 5,
        "heartbeat_rate_hz": 10.0, "status_interval_s": 0.5})
    port = free_port()
    d = DaemonProc(tmp_path, cfg, f"udpin:127.0.0.1:{port}")
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(0.2)
    unsigned = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    unsigned.settimeout(0.5)
    try:
        assert d.wait_for(d.ready, 20)
        tx, plain = _pymav(KEY, sysid=1), _pymav(None, sysid=1)
        # a sender of unsigned frames only: not a peer, it hears nothing of ours
        unsigned.sendto(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(
            _pymav(None, sysid=255)), ("127.0.0.1", port))
        for _ in range(3):  # signed: the daemon learns its peer from it
            s.sendto(mavlink2.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3).pack(tx),
                     ("127.0.0.1", port))
            s.sendto(mavlink2.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3).pack(plain),
                     ("127.0.0.1", port))
        rx = _pymav(KEY)
        rx.signing.sign_outgoing = False
        got = []
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and len(got) < 3:
            try:
                data = s.recv(4096)
            except TimeoutError:
                continue
            got += [m for m in (rx.parse_buffer(bytearray(data)) or [])
                    if m.get_type() == "HEARTBEAT"]
        assert len(got) >= 3 and rx.signing.goodsig_count >= 3 and rx.signing.badsig_count == 0
        assert d.wait_for(lambda: any("unsigned 4" in x for x in d.statuses()), 5), d.statuses()
        with pytest.raises(TimeoutError):
            unsigned.recv(4096)
    finally:
        s.close()
        unsigned.close()
        assert d.stop() == 0
