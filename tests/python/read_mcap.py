#!/usr/bin/env python3
"""Reads columba recordings the way Foxglove does: the standard Python `mcap` reader with its
protobuf decoder (PyPI `mcap`, `mcap-protobuf-support`), every message of every channel decoded
by the schema the file carries.

Makes its own recordings with the built binary (target/release/columba, or $COLUMBA_BIN):
`columba sim --record` of `boxes` (box obstacles), `columba run --record` (lockstep) of `paper`
with a shortened t_max (cylinders), and one with agent 3 killed and restarted (faults, the
control log). Checks channels, schemas, counts, the scene (one entity per UAV, frames, the
obstacles), the metadata record and wall-clock log times. Exits non-zero on any failure.
"""
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

ROOT = Path(__file__).resolve().parents[2]
BIN = os.environ.get("COLUMBA_BIN", str(ROOT / "target" / "release" / "columba"))

# Channels every recording has, and the ones that only some have (faults, temporary targets,
# the latency of a distributed run).
ALWAYS = {
    "/scenario": "columba.ScenarioRecord",
    "/uavs": "columba.UavStates",
    "/metrics": "columba.TickMetrics",
    "/latency": "columba.LatencySample",
    "/summary": "columba.SummaryRecord",
    "/obstacles": "foxglove.SceneUpdate",
    "/scene": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransforms",
}
SOMETIMES = {
    "/latency/summary": "columba.LatencySummary",
    "/faults": "columba.FaultEvent",
    "/control": "columba.ControlEvent",
    "/log": "foxglove.Log",
    "/scene/temp_targets": "foxglove.SceneUpdate",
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


def read(path, result, obstacle_kind, distributed, faulted=False):
    name = path.name
    n = result["n_uavs"]
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        check(summary is not None, f"{name}: has a summary section")
        topics = {c.topic: c for c in summary.channels.values()}
        check(set(ALWAYS) <= set(topics), f"{name}: channels {sorted(topics)} hold {sorted(ALWAYS)}")
        check(set(topics) <= set(ALWAYS) | set(SOMETIMES), f"{name}: no unknown channel in {sorted(topics)}")
        for topic, c in topics.items():
            s = summary.schemas[c.schema_id]
            want = ALWAYS.get(topic) or SOMETIMES.get(topic)
            check(s.name == want, f"{name}: {topic} schema {s.name}, expected {want}")
            check(s.encoding == "protobuf", f"{name}: {topic} schema encoding {s.encoding}")
            check(c.message_encoding == "protobuf", f"{name}: {topic} message encoding {c.message_encoding}")
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        check("columba" in meta, f"{name}: a metadata record `columba`")
        m = meta.get("columba", {})
        for k in ["scenario", "seed", "rules", "controller", "columba_version", "command_line"]:
            check(bool(m.get(k)), f"{name}: metadata has {k}")
        check(m.get("seed") == str(result["seed"]), f"{name}: metadata seed {m.get('seed')}")

    counts = {}
    first_time = {}
    last = {}
    ok = {"uavs": True, "tf": True, "scene": True}
    obstacles = 0
    with open(path, "rb") as f:
        for schema, channel, message, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            t = channel.topic
            counts[t] = counts.get(t, 0) + 1
            first_time.setdefault(t, message.log_time)
            last[t] = msg
            if t == "/uavs":
                ok["uavs"] &= len(msg.id) == n and len(msg.x) == n and len(msg.mode) == n and len(msg.lost) == n
            elif t == "/tf":
                frames = [tr.child_frame_id for tr in msg.transforms]
                ok["tf"] &= frames == [f"uav/{i}" for i in range(n)] + ["swarm"]
                ok["tf"] &= all(tr.parent_frame_id == "world" for tr in msg.transforms)
            elif t == "/scene":
                ok["scene"] &= [e.id for e in msg.entities] == [f"uav/{i}" for i in range(n)]
                for e in msg.entities:
                    keys = [kv.key for kv in e.metadata]
                    ok["scene"] &= e.frame_locked and e.frame_id == e.id and len(e.arrows) == 1
                    ok["scene"] &= keys == ["id", "type", "mode", "informed", "lost"]
            elif t == "/obstacles":
                obstacles = sum(len(getattr(e, obstacle_kind)) for e in msg.entities)
    ticks = result["ticks"]
    check(ok["uavs"], f"{name}: every /uavs message has {n} UAVs in every list")
    check(ok["tf"], f"{name}: every /tf message has world -> uav/0..{n - 1} and swarm")
    check(ok["scene"], f"{name}: every /scene message has one frame-locked entity per UAV with its metadata")
    check(counts.get("/scenario") == 1 and counts.get("/obstacles") == 1, f"{name}: one /scenario, one /obstacles")
    for topic in ["/uavs", "/metrics", "/latency", "/tf"]:
        check(counts.get(topic) == ticks, f"{name}: {topic} has {counts.get(topic)} messages, expected {ticks}")
    check(1 <= counts.get("/scene", 0) <= ticks, f"{name}: /scene sent on change ({counts.get('/scene')})")
    check(counts.get("/summary") == 1, f"{name}: one /summary")
    check(obstacles > 0, f"{name}: /obstacles has {obstacle_kind}")
    check(last["/summary"].trajectory_hash == result["trajectory_hash"], f"{name}: summary hash")
    check(last["/scenario"].n_uavs == n, f"{name}: scenario n_uavs")
    # Log times are the wall clock (after 2020), not time since 0.
    check(first_time["/uavs"] > 1_577_836_800 * 10**9, f"{name}: wall-clock log times ({first_time['/uavs']})")
    check(counts.get("/latency/summary", 0) == (1 if distributed else 0), f"{name}: latency summary")
    if faulted:
        check(counts.get("/faults", 0) >= 2, f"{name}: fault events ({counts.get('/faults')})")
        check(counts.get("/log", 0) == counts.get("/faults", 0), f"{name}: a log line per fault")
        check(counts.get("/control", 0) >= 1, f"{name}: the control log ({counts.get('/control')})")
    print(f"{name}: {sum(counts.values())} messages decoded, {ticks} ticks of {n} UAVs, {obstacles} {obstacle_kind}")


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
        killed = d / "killed.mcap"
        args = ["run", "--scenario", str(short), "--run-id", f"pyk{os.getpid()}", "--kill", "3@5"]
        r = record([*args, "--restart", "on-failure"], killed)
        read(killed, r, "cylinders", True, faulted=True)
        out = subprocess.run([BIN, "replay", str(killed)], capture_output=True, text=True, timeout=600)
        check(out.returncode == 0 and out.stdout.startswith("identical"), f"replay of the killed run: {out.stdout}")
    checks = len(CHECKED)
    print(f"read_mcap: {checks - len(failures)} passed, {len(failures)} failed")
    if failures:
        sys.exit(1)


if __name__ == "__main__":
    main()
