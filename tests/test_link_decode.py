"""Framing and decoding: what goes in as MAVLink comes out as validated readings, and
what is invalid is rejected and counted."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest
from test_link_synth import read_tlog_messages, write_turn_tlog

from companion.link.decode import (
    MAX_DATAGRAM_FRAMES,
    DecodeLimits,
    Decoder,
    FrameCounters,
    RawAttitude,
    RawImu,
    RawOrigin,
    RawPosition,
    StreamFramer,
    _frame_at,
    crc16_mcrf4xx,
    iter_tlog,
)
from companion.link.mav import mavlink

NAN, INF = float("nan"), float("inf")


def _pack(msg, sysid: int = 1, compid: int = 1) -> bytes:
    return msg.pack(mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid))


def _imu(t=61_000_000, acc=(0.1, -0.2, -9.8), gyr=(0.01, 0.02, -0.03), fields=0x3F, inst=0):
    return mavlink.MAVLink_highres_imu_message(t, *acc, *gyr, 0, 0, 0, 1013, 0, 0, 20,
                                               fields, inst)


def _decode_one(packet: bytes, decoder: Decoder | None = None):
    decoder = decoder or Decoder(1, 1)
    (frame,) = StreamFramer().feed(packet)
    return decoder.decode(frame), decoder


def test_crc_matches_the_mavlink_check_value() -> None:
    assert crc16_mcrf4xx(b"123456789") == 0x6F91  # CRC-16/MCRF4XX check value


def test_highres_imu_round_trip_float32_exact() -> None:
    r, d = _decode_one(_pack(_imu()))
    assert isinstance(r, RawImu)
    assert r.time_usec == 61_000_000
    expect = np.float32([0.1, -0.2, -9.8, 0.01, 0.02, -0.03]).astype(float)
    assert np.array_equal(np.array(r.accel_body_mps2 + r.gyro_body_radps), expect)
    assert d.accepted["HIGHRES_IMU"] == 1 and not d.counters


@pytest.mark.parametrize(("field", "value"), [
    ("xacc", NAN), ("yacc", INF), ("zacc", -INF), ("zacc", 1000.0),
    ("xgyro", NAN), ("ygyro", 40.0), ("zgyro", -INF),
])
def test_highres_imu_non_finite_or_out_of_range_is_rejected_and_counted(
        field: str, value: float) -> None:
    acc, gyr = [0.0, 0.0, -9.8], [0.0, 0.0, 0.0]
    names = ["xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro"]
    i = names.index(field)
    (acc if i < 3 else gyr)[i % 3] = value
    r, d = _decode_one(_pack(_imu(acc=acc, gyr=gyr)))
    assert r is None
    assert d.counters == {f"HIGHRES_IMU.{field}": 1}


def test_highres_imu_without_acc_and_gyro_bits_is_rejected() -> None:
    r, d = _decode_one(_pack(_imu(fields=0x07)))  # accelerometers only
    assert r is None and d.counters == {"HIGHRES_IMU.fields_updated": 1}


def test_other_imu_instance_is_ignored() -> None:
    r, d = _decode_one(_pack(_imu(inst=1)))
    assert r is None and d.counters == {"HIGHRES_IMU.id": 1}


@pytest.mark.parametrize(("sysid", "compid", "accepted"), [
    (1, 1, True), (2, 1, False), (1, 2, False)])
def test_only_the_configured_vehicle_is_used(sysid: int, compid: int, accepted: bool) -> None:
    r, d = _decode_one(_pack(_imu(), sysid, compid))
    assert (r is not None) == accepted
    assert d.counters["other_vehicle"] == (0 if accepted else 1)


def test_component_zero_accepts_any_component() -> None:
    r, _ = _decode_one(_pack(_imu(), 1, 42), Decoder(1, 0))
    assert isinstance(r, RawImu)


def test_attitude_decodes_and_wraps_yaw() -> None:
    msg = mavlink.MAVLink_attitude_message(1234, 0.5, -0.2, 4.0, 0.1, 0.2, 0.3)
    r, _ = _decode_one(_pack(msg))
    assert isinstance(r, RawAttitude) and r.time_boot_ms == 1234
    assert r.euler_rad[2] == pytest.approx(4.0 - 2 * math.pi, abs=1e-6)
    assert r.euler_rad[0] == pytest.approx(0.5, abs=1e-7)


@pytest.mark.parametrize(("args", "key"), [
    ((NAN, 0, 0, 0, 0, 0), "ATTITUDE.roll"),
    ((0, 2.0, 0, 0, 0, 0), "ATTITUDE.pitch"),
    ((0, 0, INF, 0, 0, 0), "ATTITUDE.yaw"),
    ((0, 0, 0, 0, NAN, 0), "ATTITUDE.pitchspeed"),
])
def test_attitude_bad_fields_are_rejected(args: tuple, key: str) -> None:
    r, d = _decode_one(_pack(mavlink.MAVLink_attitude_message(1, *args)))
    assert r is None and d.counters == {key: 1}


def test_quaternion_gives_the_3_2_1_euler_angles() -> None:
    roll, pitch, yaw = 0.3, -0.4, 2.5
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
         cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
    msg = mavlink.MAVLink_attitude_quaternion_message(500, *q, 0, 0, 0, [0, 0, 0, 0])
    r, _ = _decode_one(_pack(msg))
    assert np.allclose(r.euler_rad, (roll, pitch, yaw), atol=1e-6)


def test_quaternion_is_ignored_once_attitude_arrives() -> None:
    d = Decoder(1, 1)
    framer = StreamFramer()
    att = _pack(mavlink.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 0))
    quat = _pack(mavlink.MAVLink_attitude_quaternion_message(2, 1, 0, 0, 0, 0, 0, 0,
                                                             [0, 0, 0, 0]))
    out = [d.decode(f) for f in framer.feed(quat + att + quat)]
    assert isinstance(out[0], RawAttitude) and isinstance(out[1], RawAttitude)
    assert out[2] is None and d.counters == {"ATTITUDE_QUATERNION.superseded": 1}


def test_non_unit_quaternion_is_rejected() -> None:
    msg = mavlink.MAVLink_attitude_quaternion_message(2, 2.0, 0, 0, 0, 0, 0, 0, [0, 0, 0, 0])
    r, d = _decode_one(_pack(msg))
    assert r is None and d.counters == {"ATTITUDE_QUATERNION.q": 1}


def test_local_position_and_origin() -> None:
    r, _ = _decode_one(_pack(mavlink.MAVLink_local_position_ned_message(
        10, 1.5, -2.5, -100.0, 120.0, 3.0, -1.0)))
    assert isinstance(r, RawPosition)
    assert r.pos_ned_m == (1.5, -2.5, -100.0) and r.vel_ned_mps == (120.0, 3.0, -1.0)
    r, d = _decode_one(_pack(mavlink.MAVLink_local_position_ned_message(
        10, 0, 0, 0, NAN, 0, 0)))
    assert r is None and d.counters == {"LOCAL_POSITION_NED.vx": 1}
    r, _ = _decode_one(_pack(mavlink.MAVLink_gps_global_origin_message(
        473977420, 85455940, 488000, 0)))
    assert isinstance(r, RawOrigin)
    assert r == pytest.approx((47.397742, 8.545594, 488.0))
    r, d = _decode_one(_pack(mavlink.MAVLink_gps_global_origin_message(950000000, 0, 0, 0)))
    assert r is None and d.counters == {"GPS_GLOBAL_ORIGIN.latitude": 1}


def test_stream_framer_joins_split_packets_and_skips_garbage() -> None:
    packets = [_pack(_imu(t=61_000_000 + 5000 * k)) for k in range(20)]
    stream = b"\x00garbage\xfe\x01" + b"".join(packets)
    framer = StreamFramer()
    frames = []
    for i in range(0, len(stream), 7):  # 7-byte chunks, as a serial port may deliver them
        frames += framer.feed(stream[i:i + 7])
    assert [Decoder(1, 1).decode(f).time_usec for f in frames] == \
        [61_000_000 + 5000 * k for k in range(20)]


def test_corrupted_packet_fails_its_crc_and_the_next_one_is_found() -> None:
    good = _pack(_imu(t=62_000_000))
    bad = bytearray(_pack(_imu(t=61_000_000)))
    bad[20] ^= 0xFF
    framer = StreamFramer()
    frames = framer.feed(bytes(bad) + good)
    assert len(frames) == 1 and Decoder(1, 1).decode(frames[0]).time_usec == 62_000_000
    assert framer.counters.bad_crc >= 1


def test_mavlink1_frames_are_decoded() -> None:
    from pymavlink.dialects.v10 import common as v1

    mav1 = v1.MAVLink(None, srcSystem=1, srcComponent=1)
    raw = v1.MAVLink_attitude_message(77, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav1)
    assert raw[0] == 0xFE
    r, _ = _decode_one(raw)
    assert isinstance(r, RawAttitude) and r.time_boot_ms == 77


def test_tlog_walk_matches_pymavlink_and_resyncs_after_damage(tmp_path: Path) -> None:
    path = tmp_path / "turn.tlog"
    write_turn_tlog(path, duration_s=1.0)
    data = path.read_bytes()
    ref = read_tlog_messages(path)
    ours = list(iter_tlog(data))
    assert len(ours) == len(ref)
    assert [f.msgid for _, f in ours] == [m.get_msgId() for m in ref]
    stamps = [s for s, _ in ours]
    assert max(abs(a - m._timestamp * 1e6) for a, m in zip(stamps, ref, strict=True)) < 2
    # Damage one record in the middle: only it is lost.
    damaged = bytearray(data)
    (first_stamp,) = struct.unpack(">Q", data[:8])
    mid = len(data) // 2
    damaged[mid:mid + 3] = b"\x00\x00\x00"
    counters = FrameCounters()
    walked = list(iter_tlog(bytes(damaged), counters))
    assert len(ref) - 3 <= len(walked) < len(ref)
    assert walked[0][0] == first_stamp


def _general_walk(data: bytes, counters: FrameCounters) -> list:
    """The tlog walk through ``_frame_at`` alone (what iter_tlog's inline path shortcuts)."""
    out, n, i = [], len(data), 0
    while i + 9 <= n:
        if data[i + 8] in (0xFD, 0xFE):
            used, frame = _frame_at(data, i + 8, n, counters, check_all=False)
            if used > 0:
                if frame is not None:
                    out.append((struct.unpack_from(">Q", data, i)[0], frame))
                i += 8 + used
                continue
            if used == 0:
                counters.skipped_bytes += n - i
                break
        counters.skipped_bytes += 1
        i += 1
    return out


def test_tlog_fast_walk_gives_the_frames_and_counters_of_the_general_walk(
        tmp_path: Path) -> None:
    from companion.link.encode import Encoder
    from companion.link.signing import KEY_BYTES

    path = tmp_path / "turn.tlog"
    write_turn_tlog(path, duration_s=0.5)
    records = bytearray(path.read_bytes())
    stamp = struct.pack(">Q", 1_767_225_600_000_000)
    signed = Encoder(1, signing_key=bytes(range(KEY_BYTES)), signing_timestamp=1)
    unknown = bytearray(_pack(_imu()))
    unknown[7:10] = b"\xfe\xff\x00"  # a message id the dialect does not know
    for extra in (signed.heartbeat(4), signed.statustext(6, "hi"), bytes(unknown),
                  _imu().pack(mavlink.MAVLink(None, 1, 1), force_mavlink1=True)):
        records += stamp + extra
    rng = np.random.default_rng(8)
    for trial in range(40):
        data = bytearray(records)
        for _ in range(int(rng.integers(0, 6))):  # flipped bytes, cut or inserted runs
            k = int(rng.integers(0, len(data)))
            what = trial % 3
            if what == 0:
                data[k] ^= int(rng.integers(1, 256))
            elif what == 1:
                del data[k:k + int(rng.integers(1, 40))]
            else:
                data[k:k] = rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
        data = bytes(data[:len(data) - int(rng.integers(0, 30))])  # maybe cut short
        fast, general = FrameCounters(), FrameCounters()
        assert list(iter_tlog(data, fast)) == _general_walk(data, general), trial
        assert fast.as_dict() == general.as_dict(), trial
    assert general.signed > 0 and general.unchecked > 0


@pytest.mark.parametrize("inst", [0, 3])
def test_imu_fields_are_pymavlinks_values(inst: int) -> None:
    # inst 0 and zero magnetometer/pressure fields: MAVLink 2 trims the payload's tail
    msg = _imu(t=61_000_123, acc=(1.5, -2.25, -9.75), gyr=(0.125, -0.5, 3.0), inst=inst)
    (frame,) = StreamFramer().feed(_pack(msg))
    ref = mavlink.MAVLink(None).decode(bytearray(_pack(msg)))
    f = Decoder(1, 1, DecodeLimits(imu_instance=inst)).imu_fields(frame)
    assert f == (ref.time_usec, ref.xacc, ref.yacc, ref.zacc, ref.xgyro, ref.ygyro, ref.zgyro,
                 ref.fields_updated, ref.id)


@pytest.mark.parametrize("t", [0, (1 << 53) + 1, (1 << 63), (1 << 64) - 1])
def test_highres_imu_with_an_absurd_time_is_rejected_and_counted(t: int) -> None:
    """0, or past 2255 as UNIX time: no clock; such a stamp must not reach the time ring."""
    r, d = _decode_one(_pack(_imu(t=t)))
    assert r is None and d.counters == {"HIGHRES_IMU.time_usec": 1} and d.rejected == 1


def test_tlog_walk_checks_the_crc_of_messages_it_does_not_read_as_the_live_framer_does(
) -> None:
    """A record of a message the service does not read (VFR_HUD) whose CRC fails is not
    handed on: replay and the live link count the same frames and CRC failures."""
    hud = _pack(mavlink.MAVLink_vfr_hud_message(21.5, 22.0, 90, 40, 120.0, 1.5))
    bad = bytearray(hud)
    bad[12] ^= 0x55  # a payload byte
    packets = [_pack(_imu()), hud, bytes(bad), _pack(_imu(t=61_005_000))]
    stamp = struct.pack(">Q", 1_767_225_600_000_000)
    counters = FrameCounters()
    walked = [f for _, f in iter_tlog(b"".join(stamp + p for p in packets), counters)]
    framer = StreamFramer()
    live = [f for p in packets for f in framer.feed_datagram(p)]
    assert [f.msgid for f in walked] == [mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
                                         mavlink.MAVLINK_MSG_ID_VFR_HUD,
                                         mavlink.MAVLINK_MSG_ID_HIGHRES_IMU]
    assert walked == live
    assert (counters.frames, counters.bad_crc) == (framer.counters.frames,
                                                   framer.counters.bad_crc) == (3, 1)


def _counting_frame_at(monkeypatch) -> list[int]:
    """Count the candidate frame starts the framer examines (calls of ``_frame_at``)."""
    import companion.link.decode as decode

    calls = [0]
    inner = decode._frame_at

    def counted(*args, **kwargs):
        calls[0] += 1
        return inner(*args, **kwargs)

    monkeypatch.setattr(decode, "_frame_at", counted)
    return calls


@pytest.mark.parametrize("garbage", [b"\xfd" * 65507, b"\xfe" * 65507, b"\xfd\x01" * 32753,
                                     np.random.default_rng(3).integers(
                                         0, 256, 65507, dtype=np.uint8).tobytes()],
                         ids=["0xfd", "0xfe", "0xfd01", "random"])
def test_a_garbage_datagram_is_dropped_whole_after_one_candidate_and_counted(
        monkeypatch, garbage: bytes) -> None:
    """A 64 KiB datagram of garbage, even of magic bytes only, costs at most one candidate
    frame start (the byte-wise search tried each magic byte: ~0.15 s of Python for 0xFD);
    it is counted as dropped, and the next datagram's frame is still read."""
    calls = _counting_frame_at(monkeypatch)
    framer = StreamFramer()
    assert framer.feed_datagram(garbage) == []
    assert calls[0] <= 1
    c = framer.counters
    assert (c.skipped_bytes, c.garbage_datagrams, c.frames) == (len(garbage), 1, 0)
    (frame,) = framer.feed_datagram(_pack(_imu(t=62_000_000)))
    assert Decoder(1, 1).decode(frame).time_usec == 62_000_000
    assert (c.skipped_bytes, c.garbage_datagrams, c.frames) == (len(garbage), 1, 1)


def test_a_datagram_of_several_frames_gives_them_all_and_drops_only_the_garbage_after_them(
        monkeypatch) -> None:
    """What legitimate senders put in one datagram: frames back to back, MAVLink 1 and 2,
    signed, of messages we do not read and of ids the dialect does not know (stepped over
    by their length). Garbage after them is dropped from its first byte on; the frames
    before it are kept. One candidate per frame, one for the garbage."""
    from pymavlink.dialects.v10 import common as v1

    from companion.link.encode import Encoder
    from companion.link.signing import KEY_BYTES

    signed = Encoder(1, signing_key=bytes(range(KEY_BYTES)), signing_timestamp=1).heartbeat(4)
    unknown = bytearray(_pack(mavlink.MAVLink_vfr_hud_message(1.0, 2.0, 3, 4, 5.0, 6.0)))
    unknown[7:10] = b"\xfe\xff\x00"  # a message id the dialect does not know
    att_v1 = v1.MAVLink_attitude_message(77, 0.1, 0.2, 0.3, 0, 0, 0).pack(
        v1.MAVLink(None, srcSystem=1, srcComponent=1))
    frames_in = [_pack(_imu(t=61_000_000)), signed, bytes(unknown), att_v1,
                 _pack(mavlink.MAVLink_vfr_hud_message(21.5, 22.0, 90, 40, 120.0, 1.5)),
                 _pack(_imu(t=61_005_000))]
    garbage = b"\xfd\x00garbage" + b"\xfd" * 300
    each_alone = [f for p in frames_in for f in StreamFramer().feed(p)]
    calls = _counting_frame_at(monkeypatch)
    framer = StreamFramer()
    got = framer.feed_datagram(b"".join(frames_in) + garbage)
    assert [f.msgid for f in got] == [mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
                                      mavlink.MAVLINK_MSG_ID_HEARTBEAT,
                                      mavlink.MAVLINK_MSG_ID_ATTITUDE,
                                      mavlink.MAVLINK_MSG_ID_VFR_HUD,
                                      mavlink.MAVLINK_MSG_ID_HIGHRES_IMU]
    assert got == each_alone
    c = framer.counters
    assert (c.frames, c.signed, c.unchecked) == (5, 1, 1)
    assert (c.skipped_bytes, c.garbage_datagrams) == (len(garbage), 1)
    assert calls[0] <= len(frames_in) + 1


@pytest.mark.parametrize("frame", [b"\xfd\x00\x00\x00\x00\x01\x01\xff\xff\xff\x00\x00",
                                   _pack(mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3))],
                         ids=["unknown_id", "heartbeat"])
def test_a_datagram_of_thousands_of_short_frames_is_read_up_to_its_bound(
        monkeypatch, frame: bytes) -> None:
    """The shortest frames, back to back over 64 KiB (~5000, ~15 ms of Python to walk):
    the first ``MAX_DATAGRAM_FRAMES`` are read (more than a 1500-byte datagram can hold),
    the rest is dropped as garbage."""
    data = frame * (65507 // len(frame))
    calls = _counting_frame_at(monkeypatch)
    framer = StreamFramer()
    got = framer.feed_datagram(data)
    assert calls[0] == MAX_DATAGRAM_FRAMES
    c = framer.counters
    assert c.frames + c.unchecked == MAX_DATAGRAM_FRAMES and len(got) == c.frames
    assert (c.skipped_bytes, c.garbage_datagrams) == (
        len(data) - MAX_DATAGRAM_FRAMES * len(frame), 1)
