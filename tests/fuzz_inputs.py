"""Bad inputs for the decode-and-validate path, and the differential check behind the fuzz
tests (tests/test_fuzz_decode.py) and bench/fuzz_decode.py.

A clean synthetic stream (tests/test_link_synth.py, a steady turn) is run once through
bytes -> StreamFramer -> Engine (decoder, validation, time base, pipeline). Then bad
inputs are injected between its packets, each one datagram (or chunk of a byte stream):
random bytes, truncated and corrupted copies of real packets, packets of other systems,
packets of our vehicle with NaN / Inf / absurd values in a field we read, duplicated
and late (out-of-order) packets. Every one of them must be rejected, so the run must
give exactly the clean run's predictions and alerts: any difference is an output
computed from bad data. Counters must add up: each injected packet with a valid CRC is
dropped under exactly one counter.

Packets are packed with pymavlink, never with companion.link, so a framing error in
our code cannot hide behind a shared table.
"""

from __future__ import annotations

import bisect
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import common as mavlink2
from test_link_synth import write_turn_tlog

from companion.link.decode import StreamFramer
from companion.service.config import load_config
from companion.service.engine import Engine, make_pipeline
from sitl_replay.tlog import read_tlog

ROOT = Path(__file__).resolve().parents[1]

# Kinds of bad input.
RANDOM, TRUNCATED, CORRUPTED, OTHER_SYSTEM, BAD_VALUE, DUPLICATE = range(6)
KIND_NAMES = ("random_bytes", "truncated", "corrupted", "other_system", "bad_value",
              "duplicate")
WANTED_TYPES = ("HIGHRES_IMU", "ATTITUDE", "LOCAL_POSITION_NED", "GPS_GLOBAL_ORIGIN",
                "ATTITUDE_QUATERNION")




@dataclass
class Outcome:
    """What a run gave: predictions (status, t0, path) and alerts, counters."""

    preds: list[tuple[str, int, tuple | None, str]] = field(default_factory=list)
    non_finite_ok: int = 0
    drops: int = 0
    frames: int = 0
    bad_crc: int = 0
    counters: dict = field(default_factory=dict)


class Harness:
    """The clean stream, its reference outcome and a reusable pipeline."""

    def __init__(self, duration_s: float = 2.0, seed: int = 1) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "turn.tlog"
            write_turn_tlog(path, duration_s=duration_s, seed=seed)
            self.records = read_tlog(path)
        self.config = load_config(ROOT / "config" / "f16.yaml")
        self.pipeline = make_pipeline(self.config)
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        self.messages = [parser.decode(bytearray(raw)) for _, raw in self.records]
        self.wanted_idx = [k for k, m in enumerate(self.messages)
                           if m.get_type() in ("HIGHRES_IMU", "ATTITUDE", "LOCAL_POSITION_NED")]
        self._ours = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.clean = self.run([])

    # --- bad inputs ---------------------------------------------------------------

    def make(self, kind: int, at: int, a: int, b: int, x: float, blob: bytes) -> tuple[bytes, bool]:
        """One bad input near record ``at`` (``a``, ``b``, ``x``, ``blob`` pick its details).
        Returns (bytes, whether it is a packet with a valid CRC of a message we read)."""
        n = len(self.records)
        raw = self.records[at % n][1]
        if kind == RANDOM:
            return blob, False
        if kind == TRUNCATED:
            return raw[:1 + a % (len(raw) - 1)], False
        if kind == CORRUPTED:
            # one byte of flags/seq/sysid/compid or payload/CRC: a burst of <= 8 bits, which
            # CRC-16 always detects (length, incompat flags and msgid would change the span
            # or the CRC_EXTRA, where detection is only probabilistic)
            positions = [3, 4, 5, 6, *range(10, len(raw))]
            pos = positions[a % len(positions)]
            buf = bytearray(raw)
            buf[pos] ^= 1 + b % 255
            return bytes(buf), False
        # the newest IMU / attitude / position packet already sent before record ``at``
        j = max(0, bisect.bisect_left(self.wanted_idx, at % n) - 1)
        msg = self.messages[self.wanted_idx[j]]
        if kind == DUPLICATE:
            back = a % 12  # that packet again, or one up to ~60 ms older
            src = self.wanted_idx[max(0, j - back)]
            if src >= at % n:  # nothing sent yet: a packet of another system instead
                return msg.pack(mavlink2.MAVLink(None, srcSystem=9)), True
            return self.records[src][1], True
        if kind == OTHER_SYSTEM:
            sysid = 2 + a % 254
            compid = b % 256
            other = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
            return msg.pack(other, force_mavlink1=bool(b & 0x100)), True
        return self._bad_value(msg, a, b, x), True

    def _bad_value(self, msg, a: int, b: int, x: float) -> bytes:
        """``msg`` of our vehicle with one field we read made non-finite or absurd."""
        t = msg.get_type()
        which = a % 4
        big = 1.0 + abs(x) if math.isfinite(x) else 2.0
        specials = (math.nan, math.inf, -math.inf)

        def bad(limit: float) -> float:
            if which < 3:
                return specials[which]
            return math.copysign(min(limit * big * 1.01, 3.0e38), x if x != 0 else 1.0)

        if t == "HIGHRES_IMU":
            fields = ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "time_usec",
                      "fields_updated", "id")
            name = fields[b % len(fields)]
            vals = dict(time_usec=msg.time_usec, xacc=msg.xacc, yacc=msg.yacc, zacc=msg.zacc,
                        xgyro=msg.xgyro, ygyro=msg.ygyro, zgyro=msg.zgyro)
            fu, iid = 0x3F, 0
            if name in ("xacc", "yacc", "zacc"):
                vals[name] = bad(160.0)
            elif name.endswith("gyro"):
                vals[name] = bad(35.0)
            elif name == "time_usec":
                vals[name] = 0
            elif name == "fields_updated":
                fu = 0x3F & ~(1 << (a % 6))
            else:
                iid = 1 + a % 255
            return mavlink2.MAVLink_highres_imu_message(
                vals["time_usec"], vals["xacc"], vals["yacc"], vals["zacc"], vals["xgyro"],
                vals["ygyro"], vals["zgyro"], 0.0, 0.0, 0.0, 1013.0, 0.0, 0.0, 20.0, fu,
                iid).pack(self._ours)
        if t == "ATTITUDE":
            v = [msg.time_boot_ms, msg.roll, msg.pitch, msg.yaw, msg.rollspeed,
                 msg.pitchspeed, msg.yawspeed]
            i = b % 7
            if i == 0:  # a time far from the IMU clock (> 1 s), future or past
                off = 1000 + int(abs(x) * 1e3) % 4_000_000_000 if math.isfinite(x) else 10**9
                v[0] = (v[0] + off) % (1 << 32) if a & 1 else max(0, v[0] - off)
                if abs(v[0] - msg.time_boot_ms) < 1000:
                    v[0] = msg.time_boot_ms + 5000
            else:
                v[i] = bad((math.pi + 0.01, math.pi / 2 + 0.01, 2 * math.pi + 0.01,
                            35.0, 35.0, 35.0)[i - 1])
            return mavlink2.MAVLink_attitude_message(*v).pack(self._ours)
        if t == "LOCAL_POSITION_NED":
            v = [msg.time_boot_ms, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz]
            i = b % 7
            if i == 0:
                off = 1000 + int(abs(x) * 1e3) % 4_000_000_000 if math.isfinite(x) else 10**9
                v[0] = (v[0] + off) % (1 << 32) if a & 1 else max(0, v[0] - off)
                if abs(v[0] - msg.time_boot_ms) < 1000:
                    v[0] = msg.time_boot_ms + 5000
            else:
                v[i] = bad(1.0e7 if i <= 3 else 1500.0)
            return mavlink2.MAVLink_local_position_ned_message(*v).pack(self._ours)
        raise AssertionError(t)  # pragma: no cover

    def extra(self, a: int, b: int, x: float) -> bytes:
        """Bad ATTITUDE_QUATERNION / GPS_GLOBAL_ORIGIN packets of our vehicle."""
        if a & 1:
            q = [1.0, 0.0, 0.0, 0.0]
            q[b % 4] = (math.nan, math.inf, 5.0, 0.1)[a % 4 // 1 % 4]
            if a % 4 == 3:
                q = [0.1, 0.1, 0.1, 0.1]
            return mavlink2.MAVLink_attitude_quaternion_message(
                60_000, *q, 0.0, 0.0, 0.0).pack(self._ours)
        lat, lon, alt = 350_000_000, -1_170_000_000, 1_500_000
        j = b % 3
        if j == 0:
            lat = 900_000_001 + a % 1_000_000_000
        elif j == 1:
            lon = -(1_800_000_001 + a % 300_000_000)
        else:
            alt = -(1_000_001 + a % 1_000_000_000)
        return mavlink2.MAVLink_gps_global_origin_message(lat, lon, alt, 0).pack(self._ours)

    # --- one run ------------------------------------------------------------------

    def run(self, injections: list[tuple[int, bytes]], *, datagrams: bool = True) -> Outcome:
        """Run the stream with ``injections`` [(before record index, bytes)] fed between
        the packets (each its own datagram / chunk). The outcome is what the engine sent:
        TRAJECTORY_REPRESENTATION_WAYPOINTS (t0, points) and COLLISION packets."""
        self.pipeline.reset()
        engine = Engine(self.config, pipeline=self.pipeline, outputs=True)
        framer = StreamFramer()
        feed = framer.feed_datagram if datagrams else framer.feed
        out = Outcome()
        by_pos: dict[int, list[bytes]] = {}
        for pos, data in injections:
            by_pos.setdefault(pos, []).append(data)
        handle = engine.handle
        reader = mavlink2.MAVLink(None)
        reader.robust_parsing = True
        preds = out.preds
        for k, (stamp, raw) in enumerate(self.records):
            for data in by_pos.get(k, ()):
                for frame in feed(data):
                    handle(frame, stamp)
            for frame in feed(raw):
                handle(frame, stamp)
            engine.poll(stamp)
            for pkt in engine.drain():
                m = reader.decode(bytearray(pkt))
                t = m.get_type()
                if t == "TRAJECTORY_REPRESENTATION_WAYPOINTS":
                    n = m.valid_points
                    path = tuple(v for i in range(n) for v in
                                 (m.pos_x[i], m.pos_y[i], m.pos_z[i],
                                  m.vel_x[i], m.vel_y[i], m.vel_z[i]))
                    preds.append(("ok" if n else "none", m.time_usec, path, ""))
                    if n and not all(math.isfinite(v) for v in path):
                        out.non_finite_ok += 1
                elif t == "COLLISION":
                    preds.append(("collision", m.threat_level, (), ""))
        out.counters = engine.counters()
        out.drops = sum(engine.decoder.counters.values())
        out.frames = framer.counters.frames
        out.bad_crc = framer.counters.bad_crc
        return out


def compare(clean: Outcome, fuzzed: Outcome) -> int:
    """Outputs of ``fuzzed`` that differ from the clean run (missing, extra or changed):
    outputs computed from bad data."""
    a, b = clean.preds, fuzzed.preds
    diff = abs(len(a) - len(b))
    for p, q in zip(a, b, strict=False):
        if p != q:
            diff += 1
    return diff
