"""Telemetry logs (.tlog): read and write records, frame raw MAVLink packets.

A tlog record is an 8-byte big-endian UNIX-epoch µs stamp followed by one raw
MAVLink packet, as MAVProxy, Mission Planner and QGroundControl write it. The
packet length comes from its own header:

- MAVLink 2 (magic 0xFD): 10 header bytes + payload + 2 CRC (+ 13 signature bytes
  when incompat flag 0x01 is set);
- MAVLink 1 (magic 0xFE): 6 header bytes + payload + 2 CRC.

This module frames packets only; it does not check CRCs or decode payloads, so it
is independent of ``companion.link`` and of pymavlink (which the tests use to
decode what it frames).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

MAGIC_V2 = 0xFD
MAGIC_V1 = 0xFE
_STAMP = struct.Struct(">Q")
_SIGNED_FLAG = 0x01
# Stamps outside [1990, 2200) are not UNIX µs: the file is not a tlog (or is corrupt).
_MIN_STAMP_US = 631_152_000_000_000
_MAX_STAMP_US = 7_258_118_400_000_000


class TlogError(ValueError):
    """A file that is not a well-formed tlog; the message names the file and byte offset."""


def packet_length(buf: bytes | bytearray | memoryview, start: int = 0) -> int | None:
    """Length in bytes of the MAVLink packet at ``buf[start]``, or None when the
    byte there is not a MAVLink magic or the header is incomplete."""
    if len(buf) - start < 3:
        return None
    magic = buf[start]
    if magic == MAGIC_V2:
        n = 12 + buf[start + 1]
        if buf[start + 2] & _SIGNED_FLAG:
            n += 13
        return n
    if magic == MAGIC_V1:
        return 8 + buf[start + 1]
    return None


def packet_msgid(packet: bytes | bytearray | memoryview) -> int:
    """Message id of a complete MAVLink 1 or 2 packet."""
    if packet[0] == MAGIC_V2:
        return packet[7] | (packet[8] << 8) | (packet[9] << 16)
    return packet[5]


def split_packets(data: bytes) -> tuple[list[bytes], int]:
    """Cut a datagram (or stream chunk) into whole MAVLink packets.

    Returns (packets, bytes not framed); bytes that are not a magic are skipped one
    at a time, a truncated packet at the end counts as not framed."""
    packets: list[bytes] = []
    i = 0
    n = len(data)
    junk = 0
    while i < n:
        length = packet_length(data, i)
        if length is None:
            if data[i] in (MAGIC_V1, MAGIC_V2):  # header cut short
                junk += n - i
                break
            junk += 1
            i += 1
            continue
        if i + length > n:
            junk += n - i
            break
        packets.append(bytes(data[i:i + length]))
        i += length
    return packets, junk


def split_stream(buf: bytes) -> tuple[list[bytes], int, bytes]:
    """Like ``split_packets`` for a byte stream (TCP, serial): returns (packets, bytes
    skipped, the incomplete packet at the end to be completed by the next chunk)."""
    packets: list[bytes] = []
    i, n, junk = 0, len(buf), 0
    while i < n:
        length = packet_length(buf, i)
        if length is None:
            if buf[i] in (MAGIC_V1, MAGIC_V2):  # header not complete yet
                break
            junk += 1
            i += 1
            continue
        if i + length > n:
            break
        packets.append(bytes(buf[i:i + length]))
        i += length
    return packets, junk, bytes(buf[i:])


def iter_tlog(path: str | Path, warn: Callable[[str], None] | None = None
              ) -> Iterator[tuple[int, bytes]]:
    """Yield (stamp unix µs, raw packet bytes) for each record of a tlog.

    Raises FileNotFoundError for a missing file and TlogError (naming the file and the
    byte offset) for a record whose stamp is not plausible UNIX µs, whose packet does
    not start with a MAVLink magic, or that is cut short; with ``warn``, a cut-short
    record (only the last can be) ends the log with ``warn(message)`` instead. An empty
    file yields nothing.
    """
    path = Path(path)
    data = path.read_bytes()
    yield from _iter_records(data, str(path), warn)


def read_tlog(path: str | Path, warn: Callable[[str], None] | None = None
              ) -> list[tuple[int, bytes]]:
    """All records of a tlog as a list (see ``iter_tlog``); raises TlogError if empty."""
    records = list(iter_tlog(path, warn))
    if not records:
        raise TlogError(f"{path}: empty tlog (no records)")
    return records


def _iter_records(data: bytes, name: str, warn: Callable[[str], None] | None = None
                  ) -> Iterator[tuple[int, bytes]]:
    def cut_short(msg: str) -> None:
        """The last record cut short (a recording cut off by a crash or a power loss)."""
        if warn is None:
            raise TlogError(msg)
        warn(f"{msg}: the end of the log is dropped")

    mv = memoryview(data)
    n = len(data)
    i = 0
    while i < n:
        if n - i < 8 + 3:
            cut_short(f"{name}: truncated record at byte {i} ({n - i} bytes left)")
            return
        (stamp,) = _STAMP.unpack_from(data, i)
        if not _MIN_STAMP_US <= stamp < _MAX_STAMP_US:
            raise TlogError(f"{name}: record at byte {i}: stamp {stamp} is not UNIX-epoch "
                            f"µs (not a tlog, or corrupt)")
        length = packet_length(mv, i + 8)
        if length is None:
            raise TlogError(f"{name}: record at byte {i}: byte 0x{data[i + 8]:02x} is not "
                            f"a MAVLink magic (0xFD or 0xFE)")
        end = i + 8 + length
        if end > n:
            cut_short(f"{name}: record at byte {i}: packet of {length} bytes is cut short "
                      f"({n - i - 8} bytes left)")
            return
        yield stamp, bytes(mv[i + 8:end])
        i = end


@dataclass
class TlogWriter:
    """Append (stamp, packet) records to a tlog; use as a context manager."""

    path: Path
    _fh: BinaryIO | None = None
    count: int = 0

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        self._fh = self.path.open("wb")

    def write(self, stamp_us: int, packet: bytes) -> None:
        assert self._fh is not None
        self._fh.write(_STAMP.pack(int(stamp_us)))
        self._fh.write(packet)
        self.count += 1

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def msg_name(msgid: int) -> str:
    """MAVLink common-dialect name of a message id (``MSG_<id>`` when unknown)."""
    table = _names()
    return table.get(msgid, f"MSG_{msgid}")


_NAME_CACHE: dict[int, str] = {}


def _names() -> dict[int, str]:
    if not _NAME_CACHE:
        try:
            from pymavlink.dialects.v20 import common
        except ImportError:  # pragma: no cover - pymavlink is a dependency
            return _NAME_CACHE
        for mid, cls in common.mavlink_map.items():
            _NAME_CACHE[mid] = cls.msgname
    return _NAME_CACHE


__all__ = ["TlogError", "TlogWriter", "iter_tlog", "msg_name", "packet_length",
           "packet_msgid", "read_tlog", "split_packets", "split_stream"]
