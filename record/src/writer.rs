//! The writer thread: frames in, protobuf messages out, through one Foxglove context to its
//! sinks (the MCAP file, the live server).
use super::live::Live;
use super::scene::{SceneBuilder, stamp};
use super::{
    FaultEvent, Finish, Frame, Msg, Outputs, RecordError, RecordStats, ScenarioRecord, SummaryRecord, TOPIC_CONTROL,
    TOPIC_FAULTS, TOPIC_LATENCY, TOPIC_LATENCY_SUMMARY, TOPIC_LOG, TOPIC_METRICS, TOPIC_OBSTACLES, TOPIC_SCENARIO,
    TOPIC_SCENE, TOPIC_SUMMARY, TOPIC_TEMP_TARGETS, TOPIC_TF, TOPIC_UAVS, UavRecord, UavStates, proto,
};
use columba_world::Scenario;
use foxglove::messages::{FrameTransforms, Log, SceneUpdate};
use foxglove::{Context, Encode, McapWriterHandle, PartialMetadata, RawChannel};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::sync::{Arc, Mutex};

/// The file under the MCAP sink. It keeps the first write error: the sink logs it and then
/// reports only that a write had failed.
struct Kept {
    f: BufWriter<File>,
    first: Arc<Mutex<Option<std::io::Error>>>,
}

impl Kept {
    fn keep(&self, e: std::io::Error) -> std::io::Error {
        let copy = std::io::Error::new(e.kind(), e.to_string());
        self.first.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(e);
        copy
    }
}

impl Write for Kept {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.f.write(b).map_err(|e| self.keep(e))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.f.flush().map_err(|e| self.keep(e))
    }
}

impl Seek for Kept {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        self.f.seek(to).map_err(|e| self.keep(e))
    }
}

/// `/latency`: the wall time of one tick of the loop.
#[derive(foxglove::Encode)]
pub struct LatencySample {
    pub tick: u64,
    pub t: f64,
    /// Wall time since the previous tick (µs): the whole tick as the loop ran it.
    pub tick_wall_us: f64,
}

/// Simulated seconds to nanoseconds.
pub fn ns(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

/// The wall clock now, in ns since the Unix epoch.
pub fn unix_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// Every channel with its schema: (topic, schema).
pub fn channel_schemas() -> Vec<(&'static str, foxglove::Schema)> {
    use super::{ControlEvent, LatencySummary, TickMetrics};
    let fox = |s: Option<foxglove::Schema>| s.expect("a Foxglove message has a schema");
    vec![
        (TOPIC_SCENARIO, proto::schema::<ScenarioRecord>()),
        (TOPIC_UAVS, proto::schema::<UavStates>()),
        (TOPIC_METRICS, proto::schema::<TickMetrics>()),
        (TOPIC_LATENCY, proto::schema::<LatencySample>()),
        (TOPIC_LATENCY_SUMMARY, proto::schema::<LatencySummary>()),
        (TOPIC_FAULTS, proto::schema::<FaultEvent>()),
        (TOPIC_CONTROL, proto::schema::<ControlEvent>()),
        (TOPIC_SUMMARY, proto::schema::<SummaryRecord>()),
        (TOPIC_LOG, fox(Log::get_schema())),
        (TOPIC_OBSTACLES, fox(SceneUpdate::get_schema())),
        (TOPIC_SCENE, fox(SceneUpdate::get_schema())),
        (TOPIC_TEMP_TARGETS, fox(SceneUpdate::get_schema())),
        (TOPIC_TF, fox(FrameTransforms::get_schema())),
    ]
}

struct Channels {
    scenario: Arc<RawChannel>,
    uavs: Arc<RawChannel>,
    metrics: Arc<RawChannel>,
    latency: Arc<RawChannel>,
    latency_summary: Arc<RawChannel>,
    faults: Arc<RawChannel>,
    control: Arc<RawChannel>,
    summary: Arc<RawChannel>,
    log: Arc<RawChannel>,
    obstacles: Arc<RawChannel>,
    scene: Arc<RawChannel>,
    temp_targets: Arc<RawChannel>,
    tf: Arc<RawChannel>,
}

/// Encodes and logs, counting what was written.
struct Out {
    buf: Vec<u8>,
    stats: RecordStats,
    live: Option<Live>,
}

impl Out {
    /// Logs `msg` on `ch`; a latched one is kept for live clients that subscribe later, even
    /// when no sink takes it now.
    fn log<T: Encode>(&mut self, ch: &Arc<RawChannel>, log_time: u64, msg: &T, latch: bool) {
        let keep = latch && self.live.is_some();
        if !ch.has_sinks() && !keep {
            return;
        }
        proto::encode(msg, &mut self.buf);
        if ch.has_sinks() {
            ch.log_with_meta(&self.buf, PartialMetadata::with_log_time(log_time));
            self.stats.messages += 1;
        }
        if keep && let Some(l) = &self.live {
            l.latched.keep(ch, &self.buf, log_time);
        }
    }
}

/// The sinks of one run and what the messages are made from.
pub struct Sink {
    path: Option<String>,
    _ctx: Arc<Context>,
    mcap: Option<McapWriterHandle<Kept>>,
    /// The file's first write error.
    io_error: Arc<Mutex<Option<std::io::Error>>>,
    ch: Channels,
    out: Out,
    scene: SceneBuilder,
    start_ns: u64,
    target: [f64; 3],
    r_arrive: f64,
    lost: Vec<bool>,
    states: UavStates,
    last_t: f64,
}

fn io(path: &str) -> impl Fn(std::io::Error) -> RecordError + '_ {
    move |source| RecordError::Io { path: path.to_string(), source }
}

fn fx(what: &str) -> impl Fn(foxglove::FoxgloveError) -> RecordError + '_ {
    move |source| RecordError::Foxglove { what: what.to_string(), source }
}

/// Creates `path` for writing, owner-only, without following a link at its name.
fn create_file(path: &std::path::Path) -> std::io::Result<File> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
}

impl Sink {
    /// Opens the outputs, creates the channels and writes `/scenario`, the metadata record and
    /// `/obstacles`.
    pub fn create(out: &Outputs, scenario: &Scenario, record: &ScenarioRecord) -> Result<Sink, RecordError> {
        let ctx = Context::new();
        let path = out.file.as_ref().map(|p| p.display().to_string());
        let mut mcap = None;
        let io_error = Arc::new(Mutex::new(None));
        if let (Some(file), Some(p)) = (&out.file, &path) {
            let f = create_file(file).map_err(io(p))?;
            let opts = foxglove::McapWriteOptions::new()
                .profile("")
                .compression(Some(foxglove::McapCompression::Zstd))
                .compression_level(1)
                .compression_threads(0)
                .chunk_size(Some(1 << 20));
            let kept = Kept { f: BufWriter::with_capacity(1 << 20, f), first: io_error.clone() };
            let w = ctx.mcap_writer_with_options(opts).create(kept).map_err(fx(p))?;
            mcap = Some(w);
        }
        let live = match out.live {
            Some(addr) => Some(Live::start(&ctx, addr, &format!("columba {}", record.name))?),
            None => None,
        };
        let mut chs = BTreeMap::new();
        for (topic, schema) in channel_schemas() {
            let ch = ctx.channel_builder(topic).message_encoding("protobuf").schema(schema).build_raw();
            chs.insert(topic, ch.map_err(fx(topic))?);
        }
        let take = |t: &str| chs[t].clone();
        let ch = Channels {
            scenario: take(TOPIC_SCENARIO),
            uavs: take(TOPIC_UAVS),
            metrics: take(TOPIC_METRICS),
            latency: take(TOPIC_LATENCY),
            latency_summary: take(TOPIC_LATENCY_SUMMARY),
            faults: take(TOPIC_FAULTS),
            control: take(TOPIC_CONTROL),
            summary: take(TOPIC_SUMMARY),
            log: take(TOPIC_LOG),
            obstacles: take(TOPIC_OBSTACLES),
            scene: take(TOPIC_SCENE),
            temp_targets: take(TOPIC_TEMP_TARGETS),
            tf: take(TOPIC_TF),
        };
        let n = scenario.n_uavs();
        let mut sink = Sink {
            path,
            _ctx: ctx,
            mcap,
            io_error,
            ch,
            out: Out { buf: Vec::with_capacity(1 << 16), stats: RecordStats::default(), live },
            scene: SceneBuilder::new(scenario),
            start_ns: record.start_unix_ns,
            target: scenario.mission.target,
            r_arrive: scenario.mission.r_arrive,
            lost: vec![false; n],
            states: UavStates::default(),
            last_t: 0.0,
        };
        if let Some(m) = &sink.mcap {
            let p = sink.path.clone().unwrap_or_default();
            m.write_metadata("columba", metadata(record)).map_err(fx(&p))?;
        }
        let t0 = sink.start_ns;
        sink.out.log(&sink.ch.scenario, t0, record, true);
        let obstacles = sink.scene.obstacles(t0);
        sink.out.log(&sink.ch.obstacles, t0, obstacles, true);
        Ok(sink)
    }

    /// The live server's address, when there is one.
    pub fn live_addr(&self) -> Option<std::net::SocketAddr> {
        self.out.live.as_ref().map(|l| l.addr)
    }

    /// The file's first write error, if there was one.
    fn io_failed(&self) -> Result<(), RecordError> {
        match self.io_error.lock().unwrap_or_else(|p| p.into_inner()).take() {
            Some(source) => Err(RecordError::Io { path: self.path.clone().unwrap_or_default(), source }),
            None => Ok(()),
        }
    }

    /// The messages of one tick.
    pub fn tick(&mut self, mut f: Frame) -> Result<Frame, RecordError> {
        self.io_failed()?;
        let t = self.start_ns + ns(f.t);
        self.last_t = f.t;
        let (target, r2) = (self.target, self.r_arrive * self.r_arrive);
        let (mut arrived, mut lost) = (0, 0);
        for u in &f.uavs {
            let d = [u.position.x - target[0], u.position.y - target[1], u.position.z - target[2]];
            arrived += ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) < r2) as u64;
            lost += u.lost as u64;
            if let Some(was) = self.lost.get_mut(u.id as usize)
                && *was != u.lost
            {
                *was = u.lost;
                let kind = if u.lost { "uav-lost" } else { "uav-recovered" };
                let e = FaultEvent { t: f.t, kind: kind.into(), uav: Some(u.id as u64), detail: Default::default() };
                self.out.log(&self.ch.faults, t, &e, false);
                self.log_line(t, &e);
            }
        }
        f.metrics.arrived_count = arrived;
        f.metrics.lost_count = lost;
        self.states.fill(f.tick, f.t, &f.uavs);
        self.out.log(&self.ch.uavs, t, &self.states, false);
        self.out.log(&self.ch.metrics, t, &f.metrics, false);
        let lat = LatencySample { tick: f.tick, t: f.t, tick_wall_us: f.wall_dt_ns as f64 / 1000.0 };
        self.out.log(&self.ch.latency, t, &lat, false);
        let tf = self.scene.transforms(t, &f.uavs);
        self.out.log(&self.ch.tf, t, tf, false);
        if let Some(s) = self.scene.uavs(t, &f.uavs) {
            self.out.log(&self.ch.scene, t, s, true);
        }
        if let Some(s) = self.scene.temp_targets(t, &f.uavs) {
            self.out.log(&self.ch.temp_targets, t, s, true);
        }
        self.out.stats.ticks += 1;
        Ok(f)
    }

    /// A fault as a line of `/log`.
    fn log_line(&mut self, t: u64, e: &FaultEvent) {
        let uav = e.uav.map_or(String::new(), |u| format!(" UAV {u}"));
        let detail = e.detail.to_string();
        let sep = if detail.is_empty() { "" } else { ": " };
        let level = match e.kind.as_str() {
            "uav-recovered" | "restart" | "outcome" => foxglove::messages::log::Level::Info,
            _ => foxglove::messages::log::Level::Warning,
        };
        let line = Log {
            timestamp: Some(stamp(t)),
            level: level as i32,
            message: format!("t = {:.1} s: {}{uav}{sep}{detail}", e.t, e.kind),
            name: "columba".into(),
            ..Default::default()
        };
        self.out.log(&self.ch.log, t, &line, false);
    }

    /// The final messages; closes the file and stops the live server.
    pub fn finish(mut self, end: Option<Finish>) -> Result<RecordStats, RecordError> {
        let t = self.start_ns + ns(self.last_t);
        if let Some(end) = end {
            let mut faults = end.faults;
            faults.sort_by(|a, b| a.t.total_cmp(&b.t));
            for e in &faults {
                let at = self.start_ns + ns(e.t);
                self.out.log(&self.ch.faults, at, e, false);
                self.log_line(at, e);
            }
            for e in &end.control {
                let at = self.start_ns + ns(e.t);
                self.out.log(&self.ch.control, at, e, false);
            }
            if let Some(l) = &end.latency {
                self.out.log(&self.ch.latency_summary, t, l, true);
            }
            if !end.summary.is_null() {
                self.out.log(&self.ch.summary, t, &SummaryRecord::of(&end.summary), true);
            }
        }
        if let Some(l) = self.out.live.as_mut() {
            l.stop();
        }
        if let Some(m) = self.mcap.take() {
            let p = self.path.clone().unwrap_or_default();
            let closed = m.close();
            self.io_failed()?;
            let mut inner = closed.map_err(fx(&p))?;
            inner.flush().map_err(io(&p))?;
            self.out.stats.bytes = inner.stream_position().map_err(io(&p))?;
        }
        Ok(self.out.stats)
    }
}

/// The MCAP metadata record `columba`: what the run was.
fn metadata(r: &ScenarioRecord) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_string(), v);
    };
    put("scenario", r.name.clone());
    put("seed", r.seed.to_string());
    put("rules", r.rules.clone());
    put("controller", r.controller.clone());
    put("mode", r.mode.clone());
    put("n_uavs", r.n_uavs.to_string());
    put("columba_version", r.columba_version.clone());
    put("format_version", r.format_version.to_string());
    put("command_line", r.command_line.clone());
    put("start_unix_ns", r.start_unix_ns.to_string());
    if let Some(id) = &r.run_id {
        put("run_id", id.clone());
    }
    m
}

/// The writer thread's loop: until `Finish` or until the recorder is dropped.
pub(super) fn run(
    mut sink: Sink,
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
    use super::*;

    /// Every message path `/topic.field` of the shipped Foxglove layout names a channel the
    /// recorder writes and a field of its schema; the 3-D view follows a frame that exists and
    /// shows only scene channels.
    #[test]
    fn the_foxglove_layout_names_real_channels_fields_and_frames() {
        let text = include_str!("../../docs/foxglove-layout.json");
        let layout: serde_json::Value = serde_json::from_str(text).unwrap();
        let schemas: BTreeMap<&str, foxglove::Schema> = channel_schemas().into_iter().collect();
        let field_of = |topic: &str, field: &str| {
            let s = &schemas[topic];
            let pool = prost_reflect::DescriptorPool::decode(&s.data[..]).unwrap();
            pool.get_message_by_name(&s.name).unwrap().get_field_by_name(field).is_some()
        };
        let mut paths = 0;
        for (id, panel) in layout["configById"].as_object().unwrap() {
            for p in panel["paths"].as_array().into_iter().flatten() {
                let v = p["value"].as_str().unwrap();
                let (topic, field) = v.split_once('.').unwrap();
                assert!(schemas.contains_key(topic), "{id}: {v}: no channel {topic}");
                assert!(field_of(topic, field), "{id}: {v}: {topic} has no field {field}");
                paths += 1;
            }
            if id.starts_with("3D!") {
                assert_eq!(panel["followTf"], crate::scene::SWARM_FRAME);
                for t in panel["topics"].as_object().unwrap().keys() {
                    assert_eq!(schemas[t.as_str()].name, "foxglove.SceneUpdate", "{t}");
                }
            }
            if id.starts_with("RosOut!") {
                assert_eq!(panel["topicToRender"], TOPIC_LOG);
            }
        }
        assert!(paths >= 4);
        assert!(!field_of(TOPIC_METRICS, "no_such_field"), "the check can fail");
    }

    /// Every channel is protobuf with a schema that decodes and names its message.
    #[test]
    fn every_channel_has_a_protobuf_schema_naming_its_message() {
        let all = channel_schemas();
        assert_eq!(all.len(), crate::TOPICS.len());
        for (topic, s) in all {
            assert_eq!(s.encoding, "protobuf", "{topic}");
            let pool = prost_reflect::DescriptorPool::decode(&s.data[..]).unwrap();
            let m = pool.get_message_by_name(&s.name).unwrap_or_else(|| panic!("{topic}: no {}", s.name));
            assert!(m.fields().len() > 0, "{topic}");
            assert!(s.name.starts_with("columba.") || s.name.starts_with("foxglove."), "{topic}: {}", s.name);
        }
    }
}
