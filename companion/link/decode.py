"""MAVLink frames in, validated raw readings out, with counters of what was rejected.

Two framers share one decoder, so the daemon and the replay see the same values:
``StreamFramer`` splits a byte stream (serial, TCP) or a UDP datagram into frames;
``iter_tlog`` walks a .tlog (8-byte big-endian UNIX µs stamp + raw packet per record).
Both check the CRC (with the message's CRC_EXTRA) of every message they hand on.

``Decoder.decode`` unpacks the few messages the service reads with precomputed
``struct`` layouts (pymavlink's wire order), keeps only the configured vehicle, and
rejects a message whose fields are not finite or out of range: the message is dropped
whole and ``counters["MSG.field"]`` counts why. Nothing here raises for bad data.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

from companion.geometry.rotations import euler_from_quat_floats
from companion.link.mav import mavlink
from companion.link.timebase import MAX_TIME_US

try:  # a C CRC; the pure-Python table below gives the same numbers, slower
    from fastcrc.crc16 import mcrf4xx as _fast_crc
except ImportError:  # pragma: no cover - depends on the environment
    _fast_crc = None


def _make_crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table.append(crc)
    return table


_CRC_TABLE = _make_crc_table()


def crc16_mcrf4xx(data: bytes | memoryview, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX (X.25) of ``data``, MAVLink's checksum."""
    if _fast_crc is not None:
        return _fast_crc(bytes(data), crc)
    table = _CRC_TABLE
    for b in bytes(data):
        crc = (crc >> 8) ^ table[(crc ^ b) & 0xFF]
    return crc


_BYTE = [bytes((b,)) for b in range(256)]


_crc16 = _fast_crc if _fast_crc is not None else crc16_mcrf4xx  # (data, crc) -> crc


def packet_crc(data: bytes, crc_extra: int) -> int:
    """MAVLink's checksum of a packet's ``data`` (header after the magic byte, payload)
    followed by the message's CRC_EXTRA byte, in one pass."""
    return _crc16(data + _BYTE[crc_extra], 0xFFFF)

MSG_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_HIGHRES_IMU = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
MSG_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
MSG_ATTITUDE_QUATERNION = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
MSG_LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MSG_GPS_GLOBAL_ORIGIN = mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN

# CRC_EXTRA of every message the dialect knows (frames of others cannot be checked).
CRC_EXTRA: dict[int, int] = {mid: cls.crc_extra for mid, cls in mavlink.mavlink_map.items()}
# The messages the decoder reads: msgid -> (unpacker, full payload length).
_LAYOUT: dict[int, tuple[struct.Struct, int]] = {
    mid: (mavlink.mavlink_map[mid].unpacker, mavlink.mavlink_map[mid].unpacker.size)
    for mid in (MSG_HEARTBEAT, MSG_HIGHRES_IMU, MSG_ATTITUDE, MSG_ATTITUDE_QUATERNION,
                MSG_LOCAL_POSITION_NED, MSG_GPS_GLOBAL_ORIGIN)
}

# Frames read from one datagram at most; the rest of it is dropped as garbage. More than a
# 1500-byte datagram can hold (122 of the shortest MAVLink 2 frames, 184 of MAVLink 1), so
# no real sender reaches it; it bounds the work a 64 KiB datagram of the shortest frames
# costs (~5000 of them, ~15 ms) to ~1 ms.
MAX_DATAGRAM_FRAMES = 256

HIGHRES_IMU_ACC_GYRO_BITS = 0x3F  # HIGHRES_IMU_UPDATED_{X,Y,Z}ACC | {X,Y,Z}GYRO
# The HIGHRES_IMU fields the decoder reads, in wire order: time_usec, x/y/zacc, x/y/zgyro,
# (magnetometer, pressures, temperature: skipped), fields_updated, id.
_IMU_READ = struct.Struct("<Q6f28xHB")
assert _IMU_READ.size == _LAYOUT[MSG_HIGHRES_IMU][1] and mavlink.mavlink_map[
    MSG_HIGHRES_IMU].ordered_fieldnames[-2:] == ["fields_updated", "id"]


def _fit(payload: bytes, size: int) -> bytes:
    """A payload of exactly ``size`` bytes: MAVLink 2 trims trailing zero bytes."""
    n = len(payload)
    if n < size:
        return payload + bytes(size - n)
    return payload[:size] if n > size else payload


class FrameCounters:
    """What the framers saw: accepted frames, CRC failures, bytes skipped to resync or
    dropped as garbage, datagrams that held garbage."""

    __slots__ = ("bad_crc", "frames", "garbage_datagrams", "signed", "skipped_bytes",
                 "unchecked")

    def __init__(self) -> None:
        self.frames = 0
        self.bad_crc = 0
        self.skipped_bytes = 0
        self.unchecked = 0  # frames of message ids the dialect does not know
        self.signed = 0
        self.garbage_datagrams = 0  # datagrams dropped from a byte that starts no frame

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__slots__}


class Frame(NamedTuple):
    msgid: int
    sysid: int
    compid: int
    payload: bytes


_new_frame = tuple.__new__  # Frame(...) without NamedTuple's Python-level __new__
_RECORD = struct.Struct(">QBBBBBBB")  # tlog stamp; MAVLink 2 magic, len, flags x2, seq,
# sysid, compid


def _frame_at(buf: bytes, i: int, n: int, counters: FrameCounters,
              check_all: bool) -> tuple[int, Frame | None]:
    """Try to read one frame starting at ``buf[i]`` (a magic byte).

    Returns (length consumed or 0 if the frame is incomplete, frame or None if it is
    not valid/not checkable). A CRC failure consumes one byte so the caller resyncs.
    The CRC of every frame of a known message id is checked, read or not, so that the
    live link and a replay count the same frames. ``check_all``: a byte stream, where
    a frame that cannot be checked (unknown id) is not trusted for its length either;
    without it (a tlog record, a datagram) the frame is stepped over by its length."""
    magic = buf[i]
    if magic == 0xFD:
        if i + 10 > n:
            return 0, None
        plen = buf[i + 1]
        incompat = buf[i + 2]
        total = 12 + plen + (13 if incompat & 0x01 else 0)
        if i + total > n:
            return 0, None
        msgid = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
        hdr = 10
        sysid, compid = buf[i + 5], buf[i + 6]
    else:  # 0xFE, MAVLink 1
        if i + 6 > n:
            return 0, None
        plen = buf[i + 1]
        total = 8 + plen
        incompat = 0
        if i + total > n:
            return 0, None
        msgid = buf[i + 5]
        hdr = 6
        sysid, compid = buf[i + 3], buf[i + 4]
    extra = CRC_EXTRA.get(msgid)
    if extra is None:
        counters.unchecked += 1
        # a stream cannot trust the length of a frame it cannot check: garbage that looks
        # like one would swallow the real frames after it, so resync on the next byte
        return (-1 if check_all else total), None
    end = i + hdr + plen
    if packet_crc(buf[i + 1:end], extra) != buf[end] | (buf[end + 1] << 8):
        counters.bad_crc += 1
        return -1, None
    if incompat & 0x01:
        counters.signed += 1
    counters.frames += 1
    return total, Frame(msgid, sysid, compid, buf[i + hdr:i + hdr + plen])


class StreamFramer:
    """Frames from a byte stream; keeps an incomplete tail for the next ``feed``.

    ``checker`` (a ``companion.link.signing.SignatureChecker``): every CRC-valid frame
    also passes its signature check (and, with ``require_signed``, must be signed);
    a frame it refuses is dropped and counted there (``rejected_signing`` here)."""

    def __init__(self, checker=None) -> None:
        self.counters = FrameCounters()
        self._tail = b""
        self.checker = checker
        self.rejected_signing = 0

    def feed(self, data: bytes) -> list[Frame]:
        buf = self._tail + data if self._tail else bytes(data)
        n = len(buf)
        i = 0
        out: list[Frame] = []
        counters = self.counters
        checker = self.checker
        while i < n:
            b = buf[i]
            if b != 0xFD and b != 0xFE:
                j = _next_magic(buf, i + 1)
                counters.skipped_bytes += j - i
                i = j
                continue
            used, frame = _frame_at(buf, i, n, counters, check_all=True)
            if used == 0:
                break
            if used < 0:
                counters.skipped_bytes += 1
                i += 1
                continue
            if frame is not None:
                if checker is not None and not checker.check(
                        buf, i, used, b == 0xFD and bool(buf[i + 2] & 0x01)):
                    self.rejected_signing += 1
                else:
                    out.append(frame)
            i += used
        self._tail = buf[i:] if i < n else b""
        if len(self._tail) > 300:  # no frame is that long: garbage
            counters.skipped_bytes += len(self._tail)
            self._tail = b""
        return out

    def feed_datagram(self, data: bytes) -> list[Frame]:
        """Frames of one UDP datagram, read frame by frame from its first byte.

        A datagram holds whole frames back to back (pymavlink, MAVProxy, mavlink-router and
        the autopilots never split one across datagrams), so from the first byte that does
        not start a valid frame (no magic, incompat flags MAVLink 2 does not define, a CRC
        failure, a frame cut short) the rest of the datagram is garbage: dropped whole and
        counted (``skipped_bytes``, ``garbage_datagrams``), not searched byte by byte as a
        stream is, where each magic byte was a candidate frame (~0.15 s for a 64 KiB
        datagram of 0xFD). A frame of an id the dialect does not know (``unchecked``) is
        stepped over by its length, so that the frames after it are read; past
        ``MAX_DATAGRAM_FRAMES`` frames the rest is dropped too. So the work per datagram
        is bounded whatever its content. A frame cut short is never joined with the next
        datagram: a truncated packet followed by another could pass the 16-bit CRC by
        chance."""
        buf = data if type(data) is bytes else bytes(data)
        n = len(buf)
        i = 0
        out: list[Frame] = []
        counters = self.counters
        checker = self.checker
        frames_left = MAX_DATAGRAM_FRAMES
        while i < n and frames_left:
            frames_left -= 1
            magic = buf[i]
            if magic == 0xFD:
                # MAVLink 2 defines only the signed flag: a receiver drops other flags
                if i + 2 < n and buf[i + 2] & 0xFE:
                    break
            elif magic != 0xFE:
                break
            used, frame = _frame_at(buf, i, n, counters, check_all=False)
            if used <= 0:
                break
            if frame is not None:
                if checker is not None and not checker.check(
                        buf, i, used, magic == 0xFD and bool(buf[i + 2] & 0x01)):
                    self.rejected_signing += 1
                else:
                    out.append(frame)
            i += used
        if i < n:
            counters.skipped_bytes += n - i
            counters.garbage_datagrams += 1
        return out

    def reset(self) -> None:
        self._tail = b""


def _next_magic(buf: bytes, start: int) -> int:
    a = buf.find(b"\xfd", start)
    b = buf.find(b"\xfe", start)
    if a < 0:
        return b if b >= 0 else len(buf)
    return a if b < 0 or a < b else b


def iter_tlog(data: bytes, counters: FrameCounters | None = None
              ) -> Iterator[tuple[int, Frame]]:
    """(stamp UNIX µs, frame) for every valid frame of a tlog held in memory.

    A record whose packet fails its CRC or is cut short is skipped; the walk resyncs on
    the next position where a stamp is followed by a magic byte. A whole MAVLink 2 frame
    of a known message is read inline (what ``_frame_at`` does, without the call);
    anything else goes through ``_frame_at``."""
    counters = counters if counters is not None else FrameCounters()
    n = len(data)
    i = 0
    unpack_record = _RECORD.unpack_from
    crc_extra = CRC_EXTRA.get
    crc = _crc16
    new_frame = _new_frame
    while i + 9 <= n:
        j = i + 8
        magic = data[j]
        if magic == 0xFD and j + 12 <= n:
            stamp, _, plen, incompat, _, _, sysid, compid = unpack_record(data, i)
            end = j + 10 + plen  # the CRC's first byte
            total = plen + 25 if incompat & 0x01 else plen + 12
            msgid = data[j + 7] | (data[j + 8] << 8) | (data[j + 9] << 16)
            extra = crc_extra(msgid)
            if j + total <= n and extra is not None and crc(
                    _BYTE[extra], crc(data[j + 1:end], 0xFFFF)) == data[end] | (
                    data[end + 1] << 8):
                if incompat & 0x01:
                    counters.signed += 1
                counters.frames += 1
                yield stamp, new_frame(Frame, (msgid, sysid, compid, data[j + 10:end]))
                i = j + total
                continue
        if magic == 0xFD or magic == 0xFE:
            used, frame = _frame_at(data, j, n, counters, check_all=False)
            if used > 0:
                if frame is not None:
                    yield unpack_record(data, i)[0], frame
                i += 8 + used
                continue
            if used == 0:  # cut short at the end of the file
                counters.skipped_bytes += n - i
                return
        counters.skipped_bytes += 1
        i += 1


# --- decoded readings ---------------------------------------------------------------


class RawImu(NamedTuple):
    time_usec: int
    accel_body_mps2: tuple[float, float, float]
    gyro_body_radps: tuple[float, float, float]


class RawAttitude(NamedTuple):
    time_boot_ms: int
    euler_rad: tuple[float, float, float]  # roll, pitch, yaw (yaw wrapped to [-pi, pi])


class RawPosition(NamedTuple):
    time_boot_ms: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]


class RawOrigin(NamedTuple):
    lat_deg: float
    lon_deg: float
    alt_msl_m: float


class RawHeartbeat(NamedTuple):
    mav_type: int
    autopilot: int
    system_status: int


@dataclass(frozen=True, slots=True)
class DecodeLimits:
    """Physical plausibility bounds; a reading outside them is rejected (config ``imu``)."""

    max_accel_mps2: float = 160.0
    max_gyro_radps: float = 35.0
    max_pos_m: float = 1.0e7
    max_vel_mps: float = 1500.0
    imu_instance: int = 0


_ATT_TOL_RAD = 1e-3


class Decoder:
    """Validated readings of the configured vehicle's messages.

    ``decode`` returns a ``RawImu``, ``RawAttitude``, ``RawPosition``, ``RawOrigin`` or
    ``RawHeartbeat``, or None (not ours, not read, or rejected: see ``counters``).
    ``readers[msgid](frame)`` is the same for one message id, without the look-up;
    ``imu_fields(frame)`` is the HIGHRES_IMU reading as its validated wire fields (no
    RawImu), for the per-sample path of the engine."""

    def __init__(self, system_id: int, component_id: int,
                 limits: DecodeLimits | None = None) -> None:
        if not 1 <= system_id <= 255:
            raise ValueError(f"system_id must be within [1, 255], got {system_id}")
        if not 0 <= component_id <= 255:
            raise ValueError(f"component_id must be within [0, 255], got {component_id}")
        self.system_id = system_id
        self.component_id = component_id
        self.limits = limits or DecodeLimits()
        self._amax = self.limits.max_accel_mps2
        self._gmax = self.limits.max_gyro_radps
        self.counters: Counter[str] = Counter()
        self.accepted: Counter[str] = Counter()
        self.rejected = 0  # readings of our vehicle rejected as bad (sum of _reject calls)
        self.last_reject = ""
        self._use_quaternion = True  # until an ATTITUDE arrives
        self._imu_instance = self.limits.imu_instance
        self._imu_size = _IMU_READ.size
        self._imu_pad = [bytes(self._imu_size - k) for k in range(self._imu_size)]
        self.readers = {
            MSG_HIGHRES_IMU: self.read_imu,
            MSG_ATTITUDE: self._reader(self._attitude),
            MSG_ATTITUDE_QUATERNION: self._reader(self._attitude_quaternion),
            MSG_LOCAL_POSITION_NED: self._reader(self._position),
            MSG_GPS_GLOBAL_ORIGIN: self._reader(self._origin),
            MSG_HEARTBEAT: self._reader(self._heartbeat),
        }

    def reset(self) -> None:
        self._use_quaternion = True

    def decode(self, frame: Frame):
        reader = self.readers.get(frame.msgid)
        return None if reader is None else reader(frame)

    def _reader(self, check: Callable[[tuple], Any]) -> Callable[[Frame], Any]:
        """frame -> ``check(wire fields)`` for a message of our vehicle, else None."""
        system_id, component_id, counters = self.system_id, self.component_id, self.counters

        def read(frame: Frame):
            msgid, sysid, compid, payload = frame
            if sysid != system_id or (component_id and compid != component_id):
                counters["other_vehicle"] += 1
                return None
            unpacker, size = _LAYOUT[msgid]
            if len(payload) != size:
                payload = _fit(payload, size)
            return check(unpacker.unpack(payload))

        return read

    def read_imu(self, frame: Frame) -> RawImu | None:
        f = self.imu_fields(frame)
        return None if f is None else RawImu(f[0], (f[1], f[2], f[3]), (f[4], f[5], f[6]))

    def imu_fields(self, frame: Frame) -> tuple | None:
        """The validated HIGHRES_IMU fields ``(time_usec, xacc, yacc, zacc, xgyro, ygyro,
        zgyro, fields_updated, id)`` of a frame of our vehicle, or None."""
        _, sysid, compid, payload = frame
        if sysid != self.system_id or (self.component_id and compid != self.component_id):
            self.counters["other_vehicle"] += 1
            return None
        n = len(payload)
        if n != self._imu_size:  # MAVLink 2 trims trailing zero bytes
            payload = payload + self._imu_pad[n] if n < self._imu_size else _fit(
                payload, self._imu_size)
        t, ax, ay, az, gx, gy, gz, updated, instance = f = _IMU_READ.unpack(payload)
        if instance != self._imu_instance:
            self.counters["HIGHRES_IMU.id"] += 1
            return None
        if updated & HIGHRES_IMU_ACC_GYRO_BITS != HIGHRES_IMU_ACC_GYRO_BITS:
            self._reject("HIGHRES_IMU.fields_updated")
            return None
        amax = self._amax
        gmax = self._gmax
        # NaN fails every comparison, so "not (|v| <= max)" rejects NaN and Inf too.
        if not (-amax <= ax <= amax and -amax <= ay <= amax and -amax <= az <= amax
                and -gmax <= gx <= gmax and -gmax <= gy <= gmax and -gmax <= gz <= gmax):
            if self._first_out_of_range("HIGHRES_IMU.", (
                    ("xacc", ax, amax), ("yacc", ay, amax), ("zacc", az, amax),
                    ("xgyro", gx, gmax), ("ygyro", gy, gmax), ("zgyro", gz, gmax))):
                return None
        if t == 0 or t > MAX_TIME_US:
            self._reject("HIGHRES_IMU.time_usec")
            return None
        self.accepted["HIGHRES_IMU"] += 1
        return f

    def reject(self, key: str) -> None:
        """Count a reading of our vehicle rejected as bad under ``key`` ("MSG.field")."""
        self.counters[key] += 1
        self.rejected += 1
        self.last_reject = key

    _reject = reject

    def _first_out_of_range(self, prefix: str, checks) -> bool:
        """Reject, under ``prefix + name``, the first of ``checks`` (name, value, limit)
        whose value is beyond +-limit (or NaN); True when one was (the slow path of a
        range check that failed as a whole)."""
        for name, v, lim in checks:
            if not -lim <= v <= lim:
                self._reject(prefix + name)
                return True
        return False

    def _attitude(self, f: tuple):
        ms, roll, pitch, yaw, p, q, r = f
        pi = math.pi
        if not -pi - _ATT_TOL_RAD <= roll <= pi + _ATT_TOL_RAD:
            self._reject("ATTITUDE.roll")
            return None
        if not -pi / 2 - _ATT_TOL_RAD <= pitch <= pi / 2 + _ATT_TOL_RAD:
            self._reject("ATTITUDE.pitch")
            return None
        if not -2 * pi <= yaw <= 2 * pi:
            self._reject("ATTITUDE.yaw")
            return None
        gmax = self._gmax
        if not (-gmax <= p <= gmax and -gmax <= q <= gmax and -gmax <= r <= gmax) \
                and self._first_out_of_range("ATTITUDE.", (
                    ("rollspeed", p, gmax), ("pitchspeed", q, gmax), ("yawspeed", r, gmax))):
            return None
        self._use_quaternion = False
        self.accepted["ATTITUDE"] += 1
        if yaw > pi or yaw < -pi:
            yaw = math.remainder(yaw, 2 * pi)
        return RawAttitude(ms, (roll, pitch, yaw))

    def _attitude_quaternion(self, f: tuple):
        if not self._use_quaternion:  # ATTITUDE is there: one attitude stream only
            self.counters["ATTITUDE_QUATERNION.superseded"] += 1
            return None
        ms, w, x, y, z = f[0], f[1], f[2], f[3], f[4]
        norm2 = w * w + x * x + y * y + z * z
        if not 0.81 <= norm2 <= 1.21:  # also rejects NaN, Inf
            self._reject("ATTITUDE_QUATERNION.q")
            return None
        gmax = self._gmax
        if self._first_out_of_range("ATTITUDE_QUATERNION.", (
                ("rollspeed", f[5], gmax), ("pitchspeed", f[6], gmax), ("yawspeed", f[7], gmax))):
            return None
        k = 1.0 / math.sqrt(norm2)
        self.accepted["ATTITUDE_QUATERNION"] += 1
        return RawAttitude(ms, euler_from_quat_floats(w * k, x * k, y * k, z * k))

    def _position(self, f: tuple):
        ms, x, y, z, vx, vy, vz = f
        pmax = self.limits.max_pos_m
        vmax = self.limits.max_vel_mps
        if not (-pmax <= x <= pmax and -pmax <= y <= pmax and -pmax <= z <= pmax
                and -vmax <= vx <= vmax and -vmax <= vy <= vmax and -vmax <= vz <= vmax):
            if self._first_out_of_range("LOCAL_POSITION_NED.", (
                    ("x", x, pmax), ("y", y, pmax), ("z", z, pmax),
                    ("vx", vx, vmax), ("vy", vy, vmax), ("vz", vz, vmax))):
                return None
        self.accepted["LOCAL_POSITION_NED"] += 1
        return RawPosition(ms, (x, y, z), (vx, vy, vz))

    def _origin(self, f: tuple):
        fields = dict(zip(mavlink.mavlink_map[MSG_GPS_GLOBAL_ORIGIN].ordered_fieldnames, f,
                          strict=True))
        lat, lon, alt = fields["latitude"], fields["longitude"], fields["altitude"]
        if not -900_000_000 <= lat <= 900_000_000:
            self._reject("GPS_GLOBAL_ORIGIN.latitude")
            return None
        if not -1_800_000_000 <= lon <= 1_800_000_000:
            self._reject("GPS_GLOBAL_ORIGIN.longitude")
            return None
        if not -1_000_000 <= alt <= 100_000_000:
            self._reject("GPS_GLOBAL_ORIGIN.altitude")
            return None
        self.accepted["GPS_GLOBAL_ORIGIN"] += 1
        return RawOrigin(lat * 1e-7, lon * 1e-7, alt * 1e-3)

    def _heartbeat(self, f: tuple):
        fields = dict(zip(mavlink.mavlink_map[MSG_HEARTBEAT].ordered_fieldnames, f, strict=True))
        self.accepted["HEARTBEAT"] += 1
        return RawHeartbeat(fields["type"], fields["autopilot"], fields["system_status"])
