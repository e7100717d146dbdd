//! Recording a run to an MCAP file (`--record FILE.mcap`), reading it back (`columba inspect`)
//! and re-running it in process (`columba replay`).
//!
//! The hot path only copies plain numbers: [`Recorder::on_tick`] snapshots every UAV's state
//! into a recycled buffer and sends it over a bounded channel to a writer thread
//! ([`writer`]) that serialises JSON and writes MCAP. Every channel has a JSON schema; the
//! `/scene` channel is a `foxglove.SceneUpdate` ([`scene`]), so the file opens as a 3-D scene
//! in Foxglove. Floats are written with serde_json's shortest round-trip output and read back
//! with its exact parser, so the recorded states are bit-exact and [`read::replay`] compares
//! them to a fresh in-process run bit for bit.
//!
//! Channels (topic: schema), all `jsonschema` / `json`, log time = simulated time in ns:
//! - `/scenario`: `columba.Scenario`: once, the scenario (TOML, rules applied), seed, controller.
//! - `/uavs`: `columba.UavStates`: per tick, every UAV's position, velocity, heading, mode (a number), temporary target, rank, informed, lost.
//! - `/metrics`: `columba.TickMetrics`: per tick (docs/model.md §9 metrics as of that tick).
//! - `/latency`: `columba.LatencySample`: per tick, wall time since the previous tick.
//! - `/latency/summary`: `columba.LatencySummary`: once at the end of a distributed run.
//! - `/faults`: `columba.FaultEvent`: a UAV flagged lost or recovered, the host's losses, restarts, rejected commands.
//! - `/summary`: `columba.Summary`: once at the end, the `--json` object of the command as text.
//! - `/scene`: `foxglove.SceneUpdate`: per tick, UAVs as arrows coloured by mode, target, temporary targets; obstacles every 10 ticks.
pub mod read;
pub mod scene;
pub mod writer;

use columba_world::Scenario;
use columba_world::world::{Variant, World};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// Topics, in the order their channels are created.
pub const TOPIC_SCENARIO: &str = "/scenario";
pub const TOPIC_UAVS: &str = "/uavs";
pub const TOPIC_METRICS: &str = "/metrics";
pub const TOPIC_LATENCY: &str = "/latency";
pub const TOPIC_LATENCY_SUMMARY: &str = "/latency/summary";
pub const TOPIC_FAULTS: &str = "/faults";
pub const TOPIC_SUMMARY: &str = "/summary";
pub const TOPIC_SCENE: &str = "/scene";

/// Version of the recording layout (in `/scenario`).
pub const FORMAT_VERSION: u32 = 1;

/// Frames in flight between the simulation and the writer thread.
const QUEUE: usize = 128;
/// The writer thread's nice value: the run's own threads and agents come first; when the
/// writer falls `QUEUE` ticks behind, the loop waits for it (nothing is dropped).
const WRITER_NICE: i32 = 10;

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: MCAP: {source}")]
    Mcap { path: String, source: mcap::McapError },
    #[error("{path}: {message}")]
    Format { path: String, message: String },
    #[error("recording writer thread failed")]
    WriterGone,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Xyz {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl From<[f64; 3]> for Xyz {
    fn from(v: [f64; 3]) -> Self {
        Xyz { x: v[0], y: v[1], z: v[2] }
    }
}

/// A UAV's interaction mode, a number on the wire (`0` egalitarian, `1` hierarchical: the
/// schema's name table), so that a plot can draw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Egalitarian = 0,
    Hierarchical = 1,
}

impl Serialize for Mode {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u8(*self as u8)
    }
}

impl<'de> Deserialize<'de> for Mode {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match u8::deserialize(d)? {
            0 => Ok(Mode::Egalitarian),
            1 => Ok(Mode::Hierarchical),
            m => Err(serde::de::Error::custom(format!("mode {m}: expected 0 (egalitarian) or 1 (hierarchical)"))),
        }
    }
}

/// A UAV's temporary target: `active`, and where (m, horizontal; 0, 0 when not active).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TempTarget {
    pub active: bool,
    pub x: f64,
    pub y: f64,
}

/// One UAV at one tick: the element of `/uavs`. Plain data, copied in the hot path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UavRecord {
    pub id: u32,
    /// ENU position (m).
    pub position: Xyz,
    /// Velocity (m/s).
    pub velocity: Xyz,
    /// Airspeed (m/s).
    pub speed: f64,
    /// Heading (rad, from +x towards +y).
    pub heading: f64,
    /// Climb rate ż (m/s).
    pub climb_rate: f64,
    pub mode: Mode,
    /// The temporary target.
    pub temp_target: TempTarget,
    pub rank: u32,
    pub informed: bool,
    pub lost: bool,
}

impl UavRecord {
    /// The record of UAV `i` of the world as it is now.
    #[inline]
    pub fn of(w: &World, i: usize, point_mass: bool) -> UavRecord {
        let s = w.uav_state(i);
        let c = w.controller_state(i);
        UavRecord {
            id: i as u32,
            position: s.pos.into(),
            velocity: s.velocity(point_mass).into(),
            speed: s.speed,
            heading: s.heading,
            climb_rate: s.zdot,
            mode: if w.mode_h(i) { Mode::Hierarchical } else { Mode::Egalitarian },
            temp_target: match c.temp_active != 0 {
                true => TempTarget { active: true, x: c.temp_target[0], y: c.temp_target[1] },
                false => TempTarget { active: false, x: 0.0, y: 0.0 },
            },
            rank: w.rank(i),
            informed: w.is_informed(i),
            lost: w.is_lost(i),
        }
    }
}

/// Per-tick metrics (`/metrics`), taken from the world's accumulators after the tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct TickMetrics {
    pub tick: u64,
    pub t: f64,
    /// Polarisation |Σv| / Σ|v| at this tick.
    pub order: f64,
    /// Share of UAVs in hierarchical mode at this tick.
    pub hierarchical_share: f64,
    /// Mean distance to the target at this tick (m).
    pub mean_distance_m: f64,
    /// UAVs within R_arrive of the target.
    pub arrived_count: usize,
    pub lost_count: usize,
    /// Minimum separation and clearance so far (m; -1 while none was measured).
    pub min_separation_m: f64,
    pub min_clearance_m: f64,
    /// Collision pairs, penetrations and temporary-target activations so far.
    pub collisions: usize,
    pub penetrations: u64,
    pub temp_target_activations: u64,
    /// Connected components of the communication graph (last measured).
    pub components: u32,
}

/// What the writer thread gets per tick.
pub struct Frame {
    pub tick: u64,
    /// Simulated time (s).
    pub t: f64,
    /// Wall time since the previous tick (or since the recorder was created) in ns.
    pub wall_dt_ns: u64,
    pub metrics: TickMetrics,
    pub uavs: Vec<UavRecord>,
}

/// An event of `/faults`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultEvent {
    /// Simulated time (s).
    pub t: f64,
    /// `uav-lost` / `uav-recovered` (the world's flag changed at this tick), `agent-loss`,
    /// `restart`, `rejected` (the host's report).
    pub kind: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uav: Option<usize>,
    /// The host's record of the event (fields of `faults` in `columba run --json`), each field
    /// only where the kind has it: `agent-loss` agent, incarnation, path, detection_ms, injected;
    /// `restart` agent, uavs, incarnation; `outcome` state, losses, final_incarnation,
    /// within_arrival; `rejected` the counts by reason.
    #[serde(flatten)]
    pub detail: FaultDetail,
}

/// The typed fields of a [`FaultEvent`] (absent where its kind has none).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FaultDetail {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agent: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub incarnation: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detection_ms: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub injected: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uavs: Option<Vec<u64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub losses: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_incarnation: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub within_arrival: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rejected: Option<Vec<RejectCount>>,
}

/// Rejected commands of one reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RejectCount {
    pub reason: String,
    pub count: u64,
}

impl FaultDetail {
    /// The fields of a host record `e` (one entry of `faults.losses`, `.restarts`, `.outcomes`).
    fn of(e: &serde_json::Value) -> FaultDetail {
        let u = |k: &str| e[k].as_u64();
        FaultDetail {
            agent: u("agent"),
            incarnation: u("incarnation"),
            path: e["path"].as_str().map(str::to_string),
            detection_ms: e["detection_ms"].as_f64(),
            injected: e["injected"].as_bool(),
            uavs: e["uavs"].as_array().map(|a| a.iter().filter_map(|v| v.as_u64()).collect()),
            state: e["state"].as_str().map(str::to_string),
            losses: u("losses"),
            final_incarnation: u("final_incarnation"),
            within_arrival: e["within_arrival"].as_bool(),
            rejected: None,
        }
    }
}

impl std::fmt::Display for FaultDetail {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut parts = Vec::new();
        let mut put = |k: &str, v: Option<String>| {
            if let Some(v) = v {
                parts.push(format!("{k} {v}"));
            }
        };
        put("agent", self.agent.map(|v| v.to_string()));
        put("incarnation", self.incarnation.map(|v| v.to_string()));
        put("path", self.path.clone());
        put("detected in ms", self.detection_ms.map(|v| format!("{v:.1}")));
        put("injected", self.injected.map(|v| v.to_string()));
        put("uavs", self.uavs.as_ref().map(|v| format!("{v:?}")));
        put("state", self.state.clone());
        put("losses", self.losses.map(|v| v.to_string()));
        put("final incarnation", self.final_incarnation.map(|v| v.to_string()));
        put("within arrival", self.within_arrival.map(|v| v.to_string()));
        let rejected = self
            .rejected
            .as_ref()
            .map(|r| r.iter().map(|c| format!("{} {}", c.count, c.reason)).collect::<Vec<_>>().join(", "));
        put("rejected", rejected);
        write!(f, "{}", parts.join(", "))
    }
}

/// `/summary`: the run's result, its `--json` object as text (its shape differs between `sim`
/// and `run`), with the fields a replay checks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SummaryRecord {
    pub trajectory_hash: String,
    pub interrupted: bool,
    /// The `--json` object of the command.
    pub report: String,
}

impl SummaryRecord {
    pub fn of(report: &serde_json::Value) -> SummaryRecord {
        SummaryRecord {
            trajectory_hash: report["trajectory_hash"].as_str().unwrap_or_default().to_string(),
            interrupted: report["interrupted"].as_bool().unwrap_or(false),
            report: report.to_string(),
        }
    }
}

/// `/scenario`: what a replay needs to rebuild the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioRecord {
    pub format_version: u32,
    pub columba_version: String,
    /// The scenario's name.
    pub name: String,
    /// The scenario as TOML, after `--rules` and `-n` were applied: what the world ran.
    pub toml: String,
    pub seed: u64,
    pub controller: Variant,
    /// `scale` or `spec` (already applied in `toml`).
    pub rules: String,
    /// `sim` (in process), `lockstep` or `realtime` (host and agents).
    pub mode: String,
    pub n_uavs: usize,
    /// Control period (s): the spacing of the per-tick messages.
    pub dt_ctrl: f64,
    pub t_max: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_id: Option<String>,
    /// UAVs lost on purpose (`columba sim --lose UAV@T`): replayed the same way.
    #[serde(default)]
    pub losses: Vec<LossRecord>,
}

/// A scripted loss: UAV `uav` is lost from simulated time `t` (s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LossRecord {
    pub uav: u32,
    pub t: f64,
}

impl From<columba_world::compare::Loss> for LossRecord {
    fn from(l: columba_world::compare::Loss) -> Self {
        LossRecord { uav: l.uav, t: l.t }
    }
}

impl From<LossRecord> for columba_world::compare::Loss {
    fn from(l: LossRecord) -> Self {
        columba_world::compare::Loss { uav: l.uav, t: l.t }
    }
}

impl ScenarioRecord {
    /// Describes a run of `scenario` (exactly what the world is built from).
    pub fn new(scenario: &Scenario, seed: u64, controller: Variant, rules: &str, mode: &str) -> ScenarioRecord {
        ScenarioRecord {
            format_version: FORMAT_VERSION,
            columba_version: env!("CARGO_PKG_VERSION").to_string(),
            name: scenario.name.clone(),
            toml: toml::to_string(scenario).unwrap_or_else(|e| format!("# the scenario did not serialise: {e}")),
            seed,
            controller,
            rules: rules.to_string(),
            mode: mode.to_string(),
            n_uavs: scenario.n_uavs(),
            dt_ctrl: scenario.params.dt_ctrl,
            t_max: scenario.mission.t_max,
            run_id: None,
            losses: vec![],
        }
    }

    /// The scenario back from its TOML (validated).
    pub fn scenario(&self) -> Result<Scenario, columba_world::scenario::ScenarioError> {
        columba_world::scenario::parse_str(&self.toml, &format!("{} (recorded)", self.name))
    }
}

/// What the end of a run adds to the recording.
#[derive(Debug, Clone, Default)]
pub struct Finish {
    /// The `--json` object of the command (`/summary`).
    pub summary: serde_json::Value,
    /// The host's latency percentiles (`/latency/summary`), for distributed runs.
    pub latency: Option<serde_json::Value>,
    /// The host's fault events (`/faults`).
    pub faults: Vec<FaultEvent>,
}

impl Finish {
    /// The end of a distributed run from its `--json` object (`columba run --json`): the whole
    /// object as `/summary`, its `latency` as `/latency/summary`, its `faults` as events.
    pub fn from_report(report: serde_json::Value) -> Finish {
        let t_end = report["sim_time_s"].as_f64().unwrap_or(0.0);
        let faults = fault_events(&report["faults"], t_end);
        let latency = report.get("latency").cloned();
        Finish { summary: report, latency, faults }
    }
}

/// The host's `faults` object as events: `agent-loss` and `restart` at their times,
/// `rejected` (counts by reason, when any) and each `outcome` at the end.
pub fn fault_events(faults: &serde_json::Value, t_end: f64) -> Vec<FaultEvent> {
    let mut out = Vec::new();
    let uav = |v: &serde_json::Value| v["uav"].as_u64().map(|u| u as usize);
    for (key, kind) in [("losses", "agent-loss"), ("restarts", "restart"), ("outcomes", "outcome")] {
        for e in faults[key].as_array().into_iter().flatten() {
            let t = e["t_s"].as_f64().unwrap_or(t_end);
            out.push(FaultEvent { t, kind: kind.into(), uav: uav(e), detail: FaultDetail::of(e) });
        }
    }
    let rejected = &faults["rejected"];
    if rejected.as_object().is_some_and(|m| m.values().any(|v| v.as_u64().unwrap_or(0) > 0)) {
        let counts = rejected.as_object().into_iter().flatten();
        let rejected = counts.map(|(k, v)| RejectCount { reason: k.clone(), count: v.as_u64().unwrap_or(0) }).collect();
        let detail = FaultDetail { rejected: Some(rejected), ..Default::default() };
        out.push(FaultEvent { t: t_end, kind: "rejected".into(), uav: None, detail });
    }
    out.sort_by(|a, b| a.t.total_cmp(&b.t));
    out
}

/// What was written.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RecordStats {
    pub ticks: u64,
    pub messages: u64,
    pub bytes: u64,
    /// CPU time the writer thread used (s).
    pub writer_cpu_s: f64,
}

/// CPU time of the calling thread (s).
fn thread_cpu_s() -> f64 {
    columba_os::thread_cpu_ns() as f64 * 1e-9
}

enum Msg {
    Tick(Frame),
    Finish(Box<Finish>),
}

/// Feeds a writer thread from the simulation loop. Create it before the run, call
/// [`Recorder::on_tick`] from the `on_tick` hook, then [`Recorder::finish`].
pub struct Recorder {
    tx: Option<crossbeam::channel::Sender<Msg>>,
    recycle: crossbeam::channel::Receiver<Vec<UavRecord>>,
    handle: Option<std::thread::JoinHandle<Result<RecordStats, RecordError>>>,
    point_mass: bool,
    last_wall: Instant,
    /// The world's accumulated sums at the previous tick (per-tick values are differences).
    prev_order: f64,
    prev_h: f64,
    prev_dist: f64,
    failed: bool,
}

impl Recorder {
    /// Creates `path` and starts the writer thread; writes `/scenario` first.
    pub fn create(path: &Path, scenario: &Scenario, record: ScenarioRecord) -> Result<Recorder, RecordError> {
        let (tx, rx) = crossbeam::channel::bounded(QUEUE);
        let (recycle_tx, recycle) = crossbeam::channel::bounded(QUEUE + 4);
        let w = writer::McapSink::create(path, scenario, &record)?;
        let handle = std::thread::Builder::new()
            .name("columba-record".into())
            .spawn(move || {
                columba_os::set_thread_nice(WRITER_NICE);
                let mut stats = writer::run(w, rx, recycle_tx)?;
                stats.writer_cpu_s = thread_cpu_s();
                Ok(stats)
            })
            .map_err(|e| RecordError::Io { path: path.display().to_string(), source: e })?;
        Ok(Recorder {
            tx: Some(tx),
            recycle,
            handle: Some(handle),
            point_mass: scenario.dynamics == columba_world::scenario::Dynamics::PointMass,
            last_wall: Instant::now(),
            prev_order: 0.0,
            prev_h: 0.0,
            prev_dist: 0.0,
            failed: false,
        })
    }

    /// Snapshots the world after a tick and hands it to the writer (blocks only when the
    /// writer is `QUEUE` ticks behind).
    pub fn on_tick(&mut self, w: &World) {
        if self.failed {
            return;
        }
        let now = Instant::now();
        let wall_dt_ns = now.duration_since(self.last_wall).as_nanos() as u64;
        self.last_wall = now;
        let n = w.n_uavs();
        let mut uavs = self.recycle.try_recv().unwrap_or_else(|_| Vec::with_capacity(n));
        uavs.clear();
        uavs.extend((0..n).map(|i| UavRecord::of(w, i, self.point_mass)));
        let m = &w.metrics;
        let finite = |v: f64| if v.is_finite() { v } else { -1.0 };
        let metrics = TickMetrics {
            tick: w.tick(),
            t: w.time(),
            order: m.order_sum - self.prev_order,
            hierarchical_share: m.h_share_sum - self.prev_h,
            mean_distance_m: m.mean_distance_sum - self.prev_dist,
            arrived_count: 0,
            lost_count: 0,
            min_separation_m: finite(m.min_separation),
            min_clearance_m: finite(m.min_clearance),
            collisions: m.collision_pairs.len(),
            penetrations: m.penetrations,
            temp_target_activations: m.activations,
            components: m.components_last,
        };
        (self.prev_order, self.prev_h, self.prev_dist) = (m.order_sum, m.h_share_sum, m.mean_distance_sum);
        let frame = Frame { tick: w.tick(), t: w.time(), wall_dt_ns, metrics, uavs };
        if self.tx.as_ref().is_none_or(|tx| tx.send(Msg::Tick(frame)).is_err()) {
            self.failed = true;
        }
    }

    /// Writes the end of the run, closes the file and returns what was written.
    pub fn finish(mut self, end: Finish) -> Result<RecordStats, RecordError> {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(Msg::Finish(Box::new(end)));
        }
        self.join()
    }

    fn join(&mut self) -> Result<RecordStats, RecordError> {
        self.tx = None;
        match self.handle.take() {
            Some(h) => h.join().map_err(|_| RecordError::WriterGone)?,
            None => Err(RecordError::WriterGone),
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // Without finish: close the channel so the writer ends the file as it is.
        if self.handle.is_some() {
            let _ = self.join();
        }
    }
}

/// Records an in-process run (`columba sim --record`): the loop of [`columba_world::compare::run_one`]
/// (that is [`columba_world::sim::run`] without losses).
pub fn record_sim(
    path: &Path,
    scn: &Scenario,
    seed: u64,
    variant: Variant,
    rules: &str,
    losses: &[columba_world::compare::Loss],
    mut on_tick: impl FnMut(&World),
) -> Result<(columba_world::world::Summary, RecordStats), RecordError> {
    let mut meta = ScenarioRecord::new(scn, seed, variant, rules, "sim");
    meta.losses = losses.iter().map(|&l| l.into()).collect();
    let mut rec = Recorder::create(path, scn, meta)?;
    let summary = columba_world::compare::run_one(scn, seed, variant, losses, |w| {
        rec.on_tick(w);
        on_tick(w);
    })
    .map_err(|e| RecordError::Format { path: path.display().to_string(), message: e.to_string() })?;
    let stats =
        rec.finish(Finish { summary: serde_json::to_value(&summary).unwrap_or_default(), ..Default::default() })?;
    Ok((summary, stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenario_toml_round_trips_exactly() {
        for name in ["paper", "forest", "boxes", "swarm30"] {
            let mut s = columba_world::scenario::load(name).unwrap();
            s.to_spec_rules();
            let r = ScenarioRecord::new(&s, 3, Variant::Pigeon, "spec", "sim");
            assert_eq!(r.scenario().unwrap(), s, "{name}");
        }
    }

    #[test]
    fn floats_round_trip_through_json_bit_for_bit() {
        let mut x = 0.1f64;
        for k in 0..10_000 {
            x = (x * 1.618_033_988_749_895 + k as f64 * 1e-7).sin() * 10f64.powi(k % 9 - 3);
            let r = Xyz { x, y: -x, z: x * 1e-300 };
            let back: Xyz = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
            assert_eq!(
                [back.x.to_bits(), back.y.to_bits(), back.z.to_bits()],
                [x.to_bits(), (-x).to_bits(), (x * 1e-300).to_bits()]
            );
        }
    }
}
