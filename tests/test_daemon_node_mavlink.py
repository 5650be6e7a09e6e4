"""A third-party MAVLink implementation decodes what we send: node-mavlink (npm) reads
the STATUSTEXT, HEARTBEAT and message 332 of a ``companion replay --out`` tlog, with
its own framing and CRC tables, and gets the values of our prediction log. node-mavlink
is not a dependency of the project: the test runs where ``node`` is installed and
COMPANION_NODE_MODULES names a node_modules folder holding node-mavlink
(``npm install node-mavlink``)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_link_synth import write_turn_tlog

from companion.service.config import load_config
from companion.service.replay import replay_file

NODE = shutil.which("node")
MODULES = os.environ.get("COMPANION_NODE_MODULES")
ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(
    not (NODE and MODULES and (Path(MODULES) / "node-mavlink").is_dir()),
    reason="node and COMPANION_NODE_MODULES with node-mavlink needed")

DECODE_JS = r"""
const fs = require('fs');
const { Readable } = require('stream');
const { MavLinkPacketSplitter, MavLinkPacketParser, minimal, common } = require('node-mavlink');
const REGISTRY = { ...minimal.REGISTRY, ...common.REGISTRY };
const data = fs.readFileSync(process.argv[2]);
const chunks = [];
let i = 0;
while (i + 9 <= data.length) {
  const magic = data[i + 8];
  const plen = data[i + 9];
  const n = magic === 0xfd ? 12 + plen + ((data[i + 10] & 1) ? 13 : 0) : 8 + plen;
  chunks.push(data.subarray(i + 8, i + 8 + n));
  i += 8 + n;
}
const out = [];
Readable.from(chunks).pipe(new MavLinkPacketSplitter()).pipe(new MavLinkPacketParser())
  .on('data', packet => {
    const clazz = REGISTRY[packet.header.msgid];
    if (!clazz) return;
    const d = packet.protocol.data(packet.payload, clazz);
    const rec = { msgid: packet.header.msgid, sysid: packet.header.sysid,
                  compid: packet.header.compid, name: clazz.MSG_NAME };
    for (const k of Object.keys(d)) {
      const v = d[k];
      const clean = x => (typeof x === 'number' && isNaN(x) ? null : x);
      rec[k] = typeof v === 'bigint' ? v.toString()
        : Array.isArray(v) ? v.map(clean) : clean(v);
    }
    out.push(rec);
  })
  .on('end', () => { for (const r of out) console.log(JSON.stringify(r)); });
"""


def test_node_mavlink_decodes_our_statustext_heartbeat_and_waypoints(tmp_path: Path) -> None:
    log, out, preds = tmp_path / "turn.tlog", tmp_path / "out.tlog", tmp_path / "p.jsonl"
    write_turn_tlog(log, duration_s=4.0, seed=41)
    replay_file(log, load_config(ROOT / "config" / "f16.yaml"), preds, out)
    script = tmp_path / "decode.js"
    script.write_text(DECODE_JS)
    proc = subprocess.run([NODE, str(script), str(out)], capture_output=True, text=True,
                          timeout=60, env=dict(os.environ, NODE_PATH=MODULES))
    assert proc.returncode == 0, proc.stderr
    msgs = [json.loads(x) for x in proc.stdout.splitlines()]
    assert all((m["sysid"], m["compid"]) == (1, 191) for m in msgs)
    by = {}
    for m in msgs:
        by.setdefault(m["name"], []).append(m)
    assert by["HEARTBEAT"][0]["type"] == 18  # MAV_TYPE_ONBOARD_CONTROLLER
    assert [m["text"] for m in by["STATUSTEXT"]] == ["companion: predicting"]
    assert by["STATUSTEXT"][0]["severity"] == 6
    lines = [json.loads(x) for x in preds.read_text().splitlines()]
    wps = by["TRAJECTORY_REPRESENTATION_WAYPOINTS"]
    assert len(wps) == len(lines)
    for m, r in zip(wps, lines, strict=True):
        assert int(m["timeUsec"]) == r["t0_us"]
        if r["status"] == "ok":
            assert m["validPoints"] == 5
            pred = np.column_stack([m["posX"], m["posY"], m["posZ"]])
            assert np.allclose(pred, r["pred_ned_m"], rtol=1e-6, atol=1e-3)
        else:
            assert m["validPoints"] == 0 and m["posX"] == [None] * 5
