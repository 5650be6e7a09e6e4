"""MAVLink 2 message signing: the key file, and checking signed input.

Per the spec (mavlink.io/en/guide/message_signing.html): a signed frame has bit 0x01 of
``incompat_flags`` set and 13 more bytes after the CRC: link id (1), timestamp (6,
little-endian, 10 µs units since 2015-01-01 00:00 GMT), signature (6) =
the first 48 bits of SHA-256(secret_key + header + payload + CRC + link id + timestamp).
The timestamp must increase per stream (sysid, compid, link id); a stream we have not
heard yet is accepted when its timestamp is at most one minute behind ours, which is
the larger of our clock and the newest accepted timestamp (pymavlink's rule). Unlike
pymavlink we update a stream's timestamp only after its signature checked out, so a
forged packet cannot push a stream forward and lock its real sender out.

Outgoing packets are signed by pymavlink (``MAVLink.signing``, see ``Encoder``).
"""

from __future__ import annotations

import hashlib
import os
import stat
import time
from pathlib import Path

KEY_BYTES = 32
SIGNATURE_BYTES = 13
EPOCH_2015_S = 1_420_070_400  # 2015-01-01T00:00:00Z in UNIX seconds
NEW_STREAM_WINDOW = 60 * 100_000  # one minute in 10 µs units


class SigningKeyError(ValueError):
    """A signing key file that cannot be used (the message names the file and why)."""


def load_key(path: str | Path) -> bytes:
    """The 32-byte secret key in ``path``: 32 raw bytes, or 64 hex digits (one line).

    The file must be a regular file that only its owner may read (mode 0600, or 0400 as
    systemd's LoadCredential= makes it): a key others can read is no secret. Raises
    SigningKeyError otherwise."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot open the signing key: "
                              f"{exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise SigningKeyError(f"{p}: the signing key must be a regular file")
        mode = stat.S_IMODE(st.st_mode)
        if mode & 0o177 or not mode & stat.S_IRUSR:
            raise SigningKeyError(f"{p}: the signing key file must be readable by its owner "
                                  f"only (mode 0600 or 0400), got {mode:04o} "
                                  f"(run: chmod 600 {p})")
        data = os.read(fd, 4096)
    finally:
        os.close(fd)
    if len(data) == KEY_BYTES:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningKeyError(f"{p}: the signing key must be 32 raw bytes or 64 hex digits, "
                          f"got {len(data)} bytes")


def signing_timestamp(unix_s: float | None = None) -> int:
    """Now (or ``unix_s``) as a signing timestamp: 10 µs units since 2015-01-01."""
    t = time.time() if unix_s is None else unix_s
    return max(0, int((t - EPOCH_2015_S) * 100_000))


def signature(key: bytes, frame_without_signature: bytes | memoryview) -> bytes:
    """The 6-byte signature of a frame up to and including link id and timestamp."""
    h = hashlib.sha256(key)
    h.update(frame_without_signature)
    return h.digest()[:6]


class SignatureChecker:
    """Checks the signature and timestamp of incoming signed frames.

    ``check(buf, start, total, signed)`` for one CRC-checked MAVLink 2 frame
    ``buf[start:start + total]``: True to accept. Counters: ``good``, ``bad_signature``,
    ``replayed`` (timestamp not newer than the stream's last, or a new stream too old),
    ``unsigned_rejected`` (when ``require_signed``), ``unsigned_accepted``."""

    __slots__ = ("_key", "_streams", "bad_signature", "good", "replayed", "require_signed",
                 "timestamp", "unsigned_accepted", "unsigned_rejected")

    def __init__(self, key: bytes, *, require_signed: bool = False,
                 now_timestamp: int | None = None) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"key must be {KEY_BYTES} bytes, got {len(key)}")
        self._key = bytes(key)
        self.require_signed = require_signed
        self._streams: dict[tuple[int, int, int], int] = {}
        self.timestamp = signing_timestamp() if now_timestamp is None else now_timestamp
        self.good = 0
        self.bad_signature = 0
        self.replayed = 0
        self.unsigned_rejected = 0
        self.unsigned_accepted = 0

    def check(self, buf: bytes, start: int, total: int, signed: bool) -> bool:
        if not signed:
            if self.require_signed:
                self.unsigned_rejected += 1
                return False
            self.unsigned_accepted += 1
            return True
        end = start + total
        sig_at = end - 6
        link_id = buf[end - 13]
        ts = int.from_bytes(buf[end - 12:sig_at], "little")
        if signature(self._key, memoryview(buf)[start:sig_at]) != buf[sig_at:end]:
            self.bad_signature += 1
            return False
        key = (link_id, buf[start + 5], buf[start + 6])
        last = self._streams.get(key)
        if (ts <= last) if last is not None else (ts + NEW_STREAM_WINDOW < self.timestamp):
            self.replayed += 1
            return False
        self._streams[key] = ts
        if ts > self.timestamp:
            self.timestamp = ts
        self.good += 1
        return True

    def as_dict(self) -> dict[str, int]:
        return {"good": self.good, "bad_signature": self.bad_signature,
                "replayed": self.replayed, "unsigned_rejected": self.unsigned_rejected,
                "unsigned_accepted": self.unsigned_accepted}
