#!/usr/bin/env python3
"""Reads columba recordings with the standard Python `mcap` reader (PyPI `mcap`).

Makes its own recordings with the built binary (target/release/columba, or $COLUMBA_BIN):
`columba sim --record` of `boxes` (box obstacles) and `columba run --record` (lockstep) of
`paper` with a shortened t_max (cylinders). Reads every message of each, decodes every one as
JSON, and checks the channels, their schemas (a `foxglove.SceneUpdate` JSON schema on /scene)
and the message counts. Exits non-zero on any failure.
"""
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[2]
BIN = os.environ.get("COLUMBA_BIN", str(ROOT / "target" / "release" / "columba"))

EXPECTED = {
    "/scenario": "columba.Scenario",
    "/uavs": "columba.UavStates",
    "/metrics": "columba.TickMetrics",
    "/latency": "columba.LatencySample",
    "/latency/summary": "columba.LatencySummary",
    "/faults": "columba.FaultEvent",
    "/summary": "columba.Summary",
    "/scene": "foxglove.SceneUpdate",
}

failures = []
CHECKED = []


def check(cond, what):
    CHECKED.append(what)
    if not cond:
        failures.append(what)
        print(f"FAIL: {what}", file=sys.stderr)
    return cond


def record(args, path):
    cmd = [BIN, *args, "--json", "--record", str(path)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if out.returncode not in (0, 1):
        print(out.stderr, file=sys.stderr)
        raise SystemExit(f"{' '.join(cmd)} exited {out.returncode}")
    return json.loads(out.stdout)


def read(path, result, obstacle_kind, distributed):
    name = path.name
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        check(summary is not None, f"{name}: has a summary section")
        topics = {c.topic: c for c in summary.channels.values()}
        check(set(topics) == set(EXPECTED), f"{name}: channels {sorted(topics)}")
        for topic, schema_name in EXPECTED.items():
            c = topics.get(topic)
            if c is None:
                continue
            s = summary.schemas[c.schema_id]
            check(s.name == schema_name, f"{name}: {topic} schema {s.name}")
            check(s.encoding == "jsonschema", f"{name}: {topic} schema encoding {s.encoding}")
            check(c.message_encoding == "json", f"{name}: {topic} message encoding {c.message_encoding}")
            check(isinstance(json.loads(s.data), dict), f"{name}: {topic} schema is a JSON object")
        scene = json.loads(summary.schemas[topics["/scene"].schema_id].data)
        check(scene.get("title") == "foxglove.SceneUpdate", f"{name}: scene schema title")
        entity = scene["properties"]["entities"]["items"]
        for field in ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "arrows", "cubes", "cylinders"]:
            check(field in entity["properties"], f"{name}: SceneEntity schema has {field}")
        arrow = entity["properties"]["arrows"]["items"]["properties"]
        for field in ["pose", "shaft_length", "shaft_diameter", "head_length", "head_diameter", "color"]:
            check(field in arrow, f"{name}: ArrowPrimitive schema has {field}")

    counts = {t: 0 for t in EXPECTED}
    last = {}
    obstacles = 0
    arrows_ok = True
    n = result["n_uavs"]
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            msg = json.loads(message.data)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            last[channel.topic] = msg
            if channel.topic == "/uavs":
                arrows_ok &= len(msg["uavs"]) == n
                u = msg["uavs"][0]
                arrows_ok &= all(k in u for k in ["position", "velocity", "heading", "mode", "temp_target",
                                                   "rank", "informed", "lost"])
            if channel.topic == "/scene":
                arrows_ok &= schema.name == "foxglove.SceneUpdate"
                for e in msg["entities"]:
                    if e["id"] == "uavs":
                        arrows_ok &= len(e["arrows"]) == n
                    if e["id"] == "obstacles":
                        obstacles = max(obstacles, len(e[obstacle_kind]))
    ticks = result["ticks"]
    check(arrows_ok, f"{name}: every /uavs and /scene (foxglove.SceneUpdate) message has {n} UAVs")
    check(counts["/scenario"] == 1, f"{name}: one /scenario")
    for topic in ["/uavs", "/metrics", "/latency", "/scene"]:
        check(counts[topic] == ticks, f"{name}: {topic} has {counts[topic]} messages, expected {ticks}")
    check(counts["/summary"] == 1, f"{name}: one /summary")
    check(obstacles > 0, f"{name}: the scene has {obstacle_kind}")
    check(last["/summary"]["trajectory_hash"] == result["trajectory_hash"], f"{name}: summary hash")
    check(last["/scenario"]["n_uavs"] == n, f"{name}: scenario n_uavs")
    check(counts["/latency/summary"] == (1 if distributed else 0), f"{name}: latency summary")
    print(f"{name}: {sum(counts.values())} messages read, {ticks} ticks of {n} UAVs, {obstacles} {obstacle_kind}")


def main():
    if not Path(BIN).exists():
        raise SystemExit(f"{BIN}: build it first (cargo build --release)")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        sim = d / "boxes.mcap"
        r = record(["sim", "--scenario", "boxes"], sim)
        read(sim, r, "cubes", False)
        text = (ROOT / "scenarios" / "paper.toml").read_text()
        assert "t_max = 300.0" in text, "paper.toml has no `t_max = 300.0` to shorten"
        text = text.replace("t_max = 300.0", "t_max = 20.0", 1)
        short = d / "short.toml"
        short.write_text(text)
        run = d / "run.mcap"
        r = record(["run", "--scenario", str(short), "--run-id", f"py{os.getpid()}"], run)
        read(run, r, "cylinders", True)
    checks = len(CHECKED)
    print(f"read_mcap: {checks - len(failures)} passed, {len(failures)} failed")
    if failures:
        sys.exit(1)


if __name__ == "__main__":
    main()
