#!/usr/bin/env python3
"""The live view, as Foxglove sees it: starts `columba run --live 127.0.0.1:0 --mode realtime`
of a shortened `paper` with the built binary (target/release/columba, or $COLUMBA_BIN), connects
a WebSocket client speaking the Foxglove protocol (subprotocol foxglove.sdk.v1, PyPI
`websockets`), subscribes to the scene's channels and decodes what arrives with the protobuf
schemas the server advertised (PyPI `mcap-protobuf-support`). The obstacles and the UAV
entities were sent before the client connected: they must arrive anyway (latched). Exits
non-zero on any failure.
"""
import base64
import json
import os
import re
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory
from websockets.sync.client import connect

ROOT = Path(__file__).resolve().parents[2]
BIN = os.environ.get("COLUMBA_BIN", str(ROOT / "target" / "release" / "columba"))
TOPICS = ["/scene", "/obstacles", "/tf", "/uavs", "/scenario"]


def main():
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    assert "t_max = 300.0" in text, "paper.toml has no `t_max = 300.0` to shorten"
    failures = []
    with tempfile.TemporaryDirectory() as d:
        short = Path(d) / "short.toml"
        short.write_text(text.replace("t_max = 300.0", "t_max = 12.0", 1))
        cmd = [BIN, "run", "--scenario", str(short), "--mode", "realtime", "--live", "127.0.0.1:0", "--json",
               "--run-id", f"live{os.getpid()}"]
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        url = None
        deadline = time.time() + 60
        while time.time() < deadline and url is None:
            line = p.stderr.readline()
            if not line:
                break
            m = re.search(r"live on (ws://\S+)", line)
            if m:
                url = m.group(1)
        if url is None:
            p.kill()
            raise SystemExit(f"no `live on ws://` line from {' '.join(cmd)}")
        got, subs, decoders, first = {}, {}, {}, {}
        with connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None, open_timeout=10) as ws:
            if ws.subprotocol != "foxglove.sdk.v1":
                failures.append(f"subprotocol {ws.subprotocol}")
            end = time.time() + 20
            while time.time() < end and not all(got.get(t) for t in TOPICS):
                try:
                    frame = ws.recv(timeout=10)
                except Exception as e:  # the run ended and closed the connection
                    failures.append(f"the connection ended: {e!r}")
                    break
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] != "advertise":
                        continue
                    sub = []
                    for ch in msg["channels"]:
                        if ch["topic"] not in TOPICS:
                            continue
                        if ch["encoding"] != "protobuf":
                            failures.append(f"{ch['topic']}: encoding {ch['encoding']}")
                            continue
                        sid = len(subs) + 1
                        subs[sid] = ch["topic"]
                        data = base64.b64decode(ch["schema"])
                        schema = Schema(id=sid, name=ch["schemaName"], encoding="protobuf", data=data)
                        decoders[sid] = DecoderFactory().decoder_for("protobuf", schema)
                        sub.append({"id": sid, "channelId": ch["id"]})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": sub}))
                elif frame[0] == 1:  # MessageData: op, u32 subscription, u64 log time, payload
                    sid, log_time = struct.unpack_from("<IQ", frame, 1)
                    decoded = decoders[sid](frame[13:])
                    t = subs[sid]
                    got[t] = got.get(t, 0) + 1
                    first.setdefault(t, (log_time, decoded))
        out, err = p.communicate(timeout=120)
        if p.returncode not in (0, 1):
            failures.append(f"the run exited {p.returncode}: {err[-2000:]}")
        else:
            n = json.loads(out)["n_uavs"]
            if "/scene" in first and len(first["/scene"][1].entities) != n:
                failures.append(f"/scene: {len(first['/scene'][1].entities)} entities, expected {n}")
            if "/tf" in first and len(first["/tf"][1].transforms) != n + 1:
                failures.append(f"/tf: {len(first['/tf'][1].transforms)} transforms, expected {n + 1}")
            if "/obstacles" in first and not any(e.cylinders for e in first["/obstacles"][1].entities):
                failures.append("/obstacles: no cylinders")
            if "/uavs" in first and len(first["/uavs"][1].x) != n:
                failures.append("/uavs: not every UAV")
    for t in TOPICS:
        if not got.get(t):
            failures.append(f"{t}: no message received")
    for t, (lt, _) in first.items():
        if lt < 1_577_836_800 * 10**9:
            failures.append(f"{t}: log time {lt} is not the wall clock")
    print(f"live_ws: received {got}")
    for f in failures:
        print(f"FAIL: {f}", file=sys.stderr)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
