//! The writer thread: frames in, JSON messages out, one MCAP file.
use super::scene::SceneBuilder;
use super::{
    FaultEvent, Finish, Frame, Msg, RecordError, RecordStats, ScenarioRecord, TOPIC_FAULTS, TOPIC_LATENCY,
    TOPIC_LATENCY_SUMMARY, TOPIC_METRICS, TOPIC_SCENARIO, TOPIC_SCENE, TOPIC_SUMMARY, TOPIC_UAVS, UavRecord,
};
use columba_world::Scenario;
use mcap::records::MessageHeader;
use serde::Serialize;
use serde_json::json;
use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

/// Per-tick and final messages, each with its channel id.
pub struct McapSink {
    path: String,
    w: mcap::Writer<BufWriter<std::fs::File>>,
    ch: Channels,
    seq: u32,
    buf: Vec<u8>,
    stats: RecordStats,
    scene: SceneBuilder,
    target: [f64; 3],
    r_arrive: f64,
    lost: Vec<bool>,
    last_t: f64,
}

struct Channels {
    uavs: u16,
    metrics: u16,
    latency: u16,
    latency_summary: u16,
    faults: u16,
    summary: u16,
    scene: u16,
}

#[derive(Serialize)]
struct UavStatesOut<'a> {
    tick: u64,
    t: f64,
    uavs: &'a [UavRecord],
}

#[derive(Serialize)]
struct LatencyOut {
    tick: u64,
    t: f64,
    /// Wall time since the previous tick (µs): the whole tick as the host loop ran it.
    tick_wall_us: f64,
}

/// Simulated seconds to MCAP nanoseconds.
pub fn ns(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

fn object(title: &str, description: &str, properties: serde_json::Value) -> serde_json::Value {
    json!({ "title": title, "description": description, "type": "object", "properties": properties })
}

fn xyz() -> serde_json::Value {
    json!({ "type": "object", "properties": {
        "x": { "type": "number" }, "y": { "type": "number" }, "z": { "type": "number" } } })
}

/// The JSON schemas of the columba channels.
pub fn schemas() -> Vec<(&'static str, &'static str, serde_json::Value)> {
    let num = json!({ "type": "number" });
    let int = json!({ "type": "integer" });
    let boolean = json!({ "type": "boolean" });
    let string = json!({ "type": "string" });
    let pct = json!({ "type": "object", "title": "columba.Percentiles", "description": "Microseconds", "properties": {
        "count": int, "p50_us": num, "p99_us": num, "p999_us": num, "max_us": num } });
    let tick_t = |mut p: serde_json::Value| {
        p["tick"] = json!({ "type": "integer", "description": "Control tick after which this was taken" });
        p["t"] = json!({ "type": "number", "description": "Simulated time (s)" });
        p
    };
    let uav = json!({ "type": "object", "properties": {
        "id": int, "position": xyz(), "velocity": xyz(), "speed": num, "heading": num, "climb_rate": num,
        "mode": { "type": "integer", "enum": [0, 1], "description": "0 egalitarian, 1 hierarchical" },
        "temp_target": { "type": "object", "description": "x, y (m) are 0 when not active",
            "properties": { "active": boolean, "x": num, "y": num } },
        "rank": int, "informed": boolean, "lost": boolean } });
    vec![
        (
            TOPIC_SCENARIO,
            "columba.Scenario",
            object(
                "columba.Scenario",
                "The run: scenario TOML (rules applied), seed, controller, mode",
                json!({ "format_version": int, "columba_version": string, "name": string, "toml": string,
                "seed": int, "controller": string, "rules": string, "mode": string, "n_uavs": int,
                "dt_ctrl": num, "t_max": num, "run_id": string,
                "losses": { "type": "array", "items": { "type": "object", "properties": { "uav": int, "t": num } } } }),
            ),
        ),
        (
            TOPIC_UAVS,
            "columba.UavStates",
            object(
                "columba.UavStates",
                "Every UAV's state after a control tick",
                tick_t(json!({ "uavs": { "type": "array", "items": uav } })),
            ),
        ),
        (
            TOPIC_METRICS,
            "columba.TickMetrics",
            object(
                "columba.TickMetrics",
                "Swarm metrics after a control tick (docs/model.md §9)",
                tick_t(json!({ "order": num, "hierarchical_share": num, "mean_distance_m": num,
                "arrived_count": int, "lost_count": int, "min_separation_m": num, "min_clearance_m": num,
                "collisions": int, "penetrations": int, "temp_target_activations": int, "components": int })),
            ),
        ),
        (
            TOPIC_LATENCY,
            "columba.LatencySample",
            object(
                "columba.LatencySample",
                "Wall time of one tick of the loop",
                tick_t(json!({ "tick_wall_us": num })),
            ),
        ),
        (
            TOPIC_LATENCY_SUMMARY,
            "columba.LatencySummary",
            object(
                "columba.LatencySummary",
                "The host's latency percentiles (downlink, compute, uplink, round_trip, tick)",
                json!({ "downlink": pct, "compute": pct, "uplink": pct, "round_trip": pct, "tick": pct }),
            ),
        ),
        (
            TOPIC_FAULTS,
            "columba.FaultEvent",
            object(
                "columba.FaultEvent",
                "A fault: a UAV flagged lost or recovered, an agent loss, a restart, rejected commands",
                json!({ "t": num, "kind": string, "uav": int, "agent": int, "incarnation": int, "path": string,
                "detection_ms": num, "injected": boolean, "uavs": { "type": "array", "items": int }, "state": string,
                "losses": int, "final_incarnation": int, "within_arrival": boolean,
                "rejected": { "type": "array", "items": { "type": "object", "title": "columba.RejectCount",
                    "properties": { "reason": string, "count": int } } } }),
            ),
        ),
        (
            TOPIC_SUMMARY,
            "columba.Summary",
            object(
                "columba.Summary",
                "The result of the run: its --json object as text, and the fields a replay checks",
                json!({ "trajectory_hash": string, "interrupted": boolean, "report": string }),
            ),
        ),
    ]
}

fn io(path: &str) -> impl Fn(std::io::Error) -> RecordError + '_ {
    move |source| RecordError::Io { path: path.to_string(), source }
}

fn mc(path: &str) -> impl Fn(mcap::McapError) -> RecordError + '_ {
    move |source| RecordError::Mcap { path: path.to_string(), source }
}

impl McapSink {
    /// Creates the file, its schemas and channels, and writes `/scenario`.
    pub fn create(path: &Path, scenario: &Scenario, record: &ScenarioRecord) -> Result<McapSink, RecordError> {
        let p = path.display().to_string();
        let f = std::fs::File::create(path).map_err(io(&p))?;
        let opts = mcap::WriteOptions::new()
            .profile("")
            .library(format!("columba {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .compression_threads(0)
            .chunk_size(Some(1 << 20));
        let mut w = opts.create(BufWriter::with_capacity(1 << 20, f)).map_err(mc(&p))?;
        let none = BTreeMap::new();
        let mut ids = BTreeMap::new();
        for (topic, name, schema) in schemas() {
            let data = serde_json::to_vec(&schema).expect("schema serialises");
            let sid = w.add_schema(name, "jsonschema", &data).map_err(mc(&p))?;
            ids.insert(topic, w.add_channel(sid, topic, "json", &none).map_err(mc(&p))?);
        }
        let scene_schema = serde_json::to_vec(&super::scene::schema()).expect("schema serialises");
        let sid = w.add_schema("foxglove.SceneUpdate", "jsonschema", &scene_schema).map_err(mc(&p))?;
        ids.insert(TOPIC_SCENE, w.add_channel(sid, TOPIC_SCENE, "json", &none).map_err(mc(&p))?);
        let ch = Channels {
            uavs: ids[TOPIC_UAVS],
            metrics: ids[TOPIC_METRICS],
            latency: ids[TOPIC_LATENCY],
            latency_summary: ids[TOPIC_LATENCY_SUMMARY],
            faults: ids[TOPIC_FAULTS],
            summary: ids[TOPIC_SUMMARY],
            scene: ids[TOPIC_SCENE],
        };
        let mut sink = McapSink {
            path: p,
            w,
            ch,
            seq: 0,
            buf: Vec::with_capacity(1 << 16),
            stats: RecordStats::default(),
            scene: SceneBuilder::new(scenario),
            target: scenario.mission.target,
            r_arrive: scenario.mission.r_arrive,
            lost: vec![false; scenario.n_uavs()],
            last_t: 0.0,
        };
        sink.put(ids[TOPIC_SCENARIO], 0, record)?;
        Ok(sink)
    }

    fn put<T: Serialize + ?Sized>(&mut self, channel_id: u16, log_time: u64, msg: &T) -> Result<(), RecordError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg)
            .map_err(|e| RecordError::Format { path: self.path.clone(), message: e.to_string() })?;
        self.seq = self.seq.wrapping_add(1);
        let h = MessageHeader { channel_id, sequence: self.seq, log_time, publish_time: log_time };
        self.w.write_to_known_channel(&h, &self.buf).map_err(mc(&self.path))?;
        self.stats.messages += 1;
        Ok(())
    }

    /// The messages of one tick.
    pub fn tick(&mut self, mut f: Frame) -> Result<Frame, RecordError> {
        let t = ns(f.t);
        self.last_t = f.t;
        let (target, r2) = (self.target, self.r_arrive * self.r_arrive);
        let mut arrived = 0;
        let mut lost = 0;
        let mut events = Vec::new();
        for u in &f.uavs {
            let d = [u.position.x - target[0], u.position.y - target[1], u.position.z - target[2]];
            arrived += ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) < r2) as usize;
            lost += u.lost as usize;
            if let Some(was) = self.lost.get_mut(u.id as usize)
                && *was != u.lost
            {
                *was = u.lost;
                let kind = if u.lost { "uav-lost" } else { "uav-recovered" };
                events.push(FaultEvent {
                    t: f.t,
                    kind: kind.into(),
                    uav: Some(u.id as usize),
                    detail: Default::default(),
                });
            }
        }
        f.metrics.arrived_count = arrived;
        f.metrics.lost_count = lost;
        self.put(self.ch.uavs, t, &UavStatesOut { tick: f.tick, t: f.t, uavs: &f.uavs })?;
        self.put(self.ch.metrics, t, &f.metrics)?;
        let lat = LatencyOut { tick: f.tick, t: f.t, tick_wall_us: f.wall_dt_ns as f64 / 1000.0 };
        self.put(self.ch.latency, t, &lat)?;
        for e in &events {
            self.put(self.ch.faults, t, e)?;
        }
        let scene = self.scene.update(f.tick, f.t, &f.uavs);
        self.put(self.ch.scene, t, &scene)?;
        self.stats.ticks += 1;
        Ok(f)
    }

    /// The final messages; closes the file.
    pub fn finish(mut self, end: Option<Finish>) -> Result<RecordStats, RecordError> {
        let t = ns(self.last_t);
        if let Some(end) = end {
            let mut faults = end.faults;
            faults.sort_by(|a, b| a.t.total_cmp(&b.t));
            for e in &faults {
                self.put(self.ch.faults, ns(e.t), e)?;
            }
            if let Some(l) = &end.latency {
                self.put(self.ch.latency_summary, t, l)?;
            }
            if !end.summary.is_null() {
                self.put(self.ch.summary, t, &crate::SummaryRecord::of(&end.summary))?;
            }
        }
        self.w.finish().map_err(mc(&self.path))?;
        let mut inner = self.w.into_inner();
        inner.flush().map_err(io(&self.path))?;
        self.stats.bytes = inner.stream_position().map_err(io(&self.path))?;
        Ok(self.stats)
    }
}

/// The writer thread's loop: until `Finish` or until the recorder is dropped.
pub(super) fn run(
    mut sink: McapSink,
    rx: crossbeam::channel::Receiver<Msg>,
    recycle: crossbeam::channel::Sender<Vec<UavRecord>>,
) -> Result<RecordStats, RecordError> {
    let mut end = None;
    for msg in rx.iter() {
        match msg {
            Msg::Tick(f) => {
                let f = sink.tick(f)?;
                let _ = recycle.try_send(f.uavs);
            }
            Msg::Finish(e) => {
                end = Some(*e);
                break;
            }
        }
    }
    sink.finish(end)
}

#[cfg(test)]
mod tests {
    /// Where `schema` has a `type` that is not one name, or an object without typed properties
    /// (what Foxglove's schema parser drops a channel for), as JSON pointers.
    fn untyped(schema: &serde_json::Value, at: &str, out: &mut Vec<String>) {
        match schema {
            serde_json::Value::Object(m) => {
                if let Some(t) = m.get("type") {
                    if !t.is_string() {
                        out.push(format!("{at}: type {t}"));
                    } else if t == "object"
                        && m.get("properties").and_then(|p| p.as_object()).is_none_or(|p| p.is_empty())
                    {
                        out.push(format!("{at}: an object without properties"));
                    }
                }
                for (k, v) in m {
                    match (k.as_str(), v.as_object()) {
                        // A map of field names to schemas (a field may be named `type`).
                        ("properties", Some(p)) => {
                            p.iter().for_each(|(f, s)| untyped(s, &format!("{at}/properties/{f}"), out));
                        }
                        _ => untyped(v, &format!("{at}/{k}"), out),
                    }
                }
            }
            serde_json::Value::Array(a) => {
                a.iter().enumerate().for_each(|(i, v)| untyped(v, &format!("{at}/{i}"), out))
            }
            _ => {}
        }
    }

    #[test]
    fn every_channel_has_a_typed_schema_of_single_types() {
        let mut all: Vec<(&str, serde_json::Value)> = super::schemas().into_iter().map(|(t, _, s)| (t, s)).collect();
        all.push((crate::TOPIC_SCENE, crate::scene::schema()));
        assert_eq!(all.len(), 8);
        for (topic, schema) in all {
            let mut bad = Vec::new();
            untyped(&schema, "", &mut bad);
            assert!(bad.is_empty(), "{topic}: {bad:?}");
        }
        // The check finds what it looks for.
        let mut bad = Vec::new();
        untyped(
            &serde_json::json!({ "type": "object", "properties": { "a": { "type": ["object", "null"] }, "b": {} } }),
            "",
            &mut bad,
        );
        assert_eq!(bad, vec!["/properties/a: type [\"object\",\"null\"]".to_string()]);
        bad.clear();
        untyped(&serde_json::json!({ "type": "object", "properties": { "d": { "type": "object" } } }), "", &mut bad);
        assert_eq!(bad, vec!["/properties/d: an object without properties".to_string()]);
    }
}
