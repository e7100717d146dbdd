//! Recording a run to an MCAP file (`--record FILE.mcap`), serving it live to Foxglove
//! (`--live [ADDR]`), reading it back (`columba inspect`) and re-running it in process
//! (`columba replay`).
//!
//! The hot path only copies plain numbers: [`Recorder::on_tick`] snapshots every UAV's state
//! into a recycled buffer and sends it over a bounded channel to a writer thread ([`writer`])
//! that encodes protobuf and logs it through the Foxglove SDK to its sinks: the MCAP file and
//! the live WebSocket server ([`live`]). Every channel is protobuf with a typed schema: the
//! columba channels' schemas are derived from the record types below (package `columba`,
//! [`proto`]), the scene's are Foxglove's own. Floats are written as IEEE doubles, so the
//! recorded states are bit-exact and [`read::replay`] compares them to a fresh in-process run
//! bit for bit.
//!
//! Channels (topic: schema); log times are the wall clock at the start plus simulated time:
//! - `/scenario`: `columba.ScenarioRecord`: once, the scenario (TOML, rules applied), seed, controller.
//! - `/uavs`: `columba.UavStates`: per tick, every UAV's position, velocity, heading, mode, temporary target, rank, informed, lost.
//! - `/metrics`: `columba.TickMetrics`: per tick (docs/model.md §9 metrics as of that tick).
//! - `/latency`: `columba.LatencySample`: per tick, wall time since the previous tick.
//! - `/latency/summary`: `columba.LatencySummary`: once at the end of a distributed run.
//! - `/faults`: `columba.FaultEvent`: a UAV flagged lost or recovered, the host's losses, restarts, rejected commands.
//! - `/control`: `columba.ControlEvent`: where the host's tick differed from an in-process one (what a replay re-applies).
//! - `/summary`: `columba.SummaryRecord`: once at the end, the `--json` object of the command as text.
//! - `/log`: `foxglove.Log`: the faults as lines for Foxglove's log panel.
//! - `/obstacles`: `foxglove.SceneUpdate`: once, the obstacles and the target (sent again to every live client).
//! - `/scene`: `foxglove.SceneUpdate`: one entity per UAV in its own frame, when one's look changed.
//! - `/scene/temp_targets`: `foxglove.SceneUpdate`: the active temporary targets.
//! - `/tf`: `foxglove.FrameTransforms`: per tick, `world` to `swarm` (the centroid) and to `uav/I`.
pub mod live;
pub mod proto;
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
pub const TOPIC_CONTROL: &str = "/control";
pub const TOPIC_LOG: &str = "/log";
pub const TOPIC_OBSTACLES: &str = "/obstacles";
pub const TOPIC_SCENE: &str = "/scene";
pub const TOPIC_TEMP_TARGETS: &str = "/scene/temp_targets";
pub const TOPIC_TF: &str = "/tf";
/// Every topic.
pub const TOPICS: [&str; 13] = [
    TOPIC_SCENARIO,
    TOPIC_UAVS,
    TOPIC_METRICS,
    TOPIC_LATENCY,
    TOPIC_LATENCY_SUMMARY,
    TOPIC_FAULTS,
    TOPIC_CONTROL,
    TOPIC_SUMMARY,
    TOPIC_LOG,
    TOPIC_OBSTACLES,
    TOPIC_SCENE,
    TOPIC_TEMP_TARGETS,
    TOPIC_TF,
];

/// Version of the recording layout (in `/scenario`): 2 is protobuf on every channel.
pub const FORMAT_VERSION: u32 = 2;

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
    #[error("{what}: {source}")]
    Foxglove { what: String, source: foxglove::FoxgloveError },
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, foxglove::Encode)]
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

/// One UAV at one tick (index `i` of each list of `/uavs`). Plain data, copied in the hot path.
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

/// `/uavs`: every UAV after a tick, one list per field (UAV `i` at index `i` of each), so a
/// plot takes `/uavs.x[3]` and encoding needs no message per UAV.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, foxglove::Encode)]
pub struct UavStates {
    /// The control tick after which this was taken.
    pub tick: u64,
    /// Simulated time (s).
    pub t: f64,
    pub id: Vec<u32>,
    /// ENU position (m).
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub z: Vec<f64>,
    /// Velocity (m/s).
    pub vx: Vec<f64>,
    pub vy: Vec<f64>,
    pub vz: Vec<f64>,
    /// Airspeed (m/s).
    pub speed: Vec<f64>,
    /// Heading (rad, from +x towards +y).
    pub heading: Vec<f64>,
    /// Climb rate ż (m/s).
    pub climb_rate: Vec<f64>,
    pub mode: Vec<Mode>,
    /// The temporary target: active, and where (m; 0, 0 when not active).
    pub temp_active: Vec<bool>,
    pub temp_x: Vec<f64>,
    pub temp_y: Vec<f64>,
    pub rank: Vec<u32>,
    pub informed: Vec<bool>,
    pub lost: Vec<bool>,
}

impl UavStates {
    /// The message of `uavs` after tick `tick` (time `t`), reusing the lists' memory.
    pub fn fill(&mut self, tick: u64, t: f64, uavs: &[UavRecord]) {
        (self.tick, self.t) = (tick, t);
        macro_rules! lists {
            ($($f:ident = $e:expr),* $(,)?) => {
                $( self.$f.clear(); self.$f.extend(uavs.iter().map($e)); )*
            };
        }
        lists!(
            id = |u| u.id,
            x = |u| u.position.x,
            y = |u| u.position.y,
            z = |u| u.position.z,
            vx = |u| u.velocity.x,
            vy = |u| u.velocity.y,
            vz = |u| u.velocity.z,
            speed = |u| u.speed,
            heading = |u| u.heading,
            climb_rate = |u| u.climb_rate,
            mode = |u| u.mode,
            temp_active = |u| u.temp_target.active,
            temp_x = |u| u.temp_target.x,
            temp_y = |u| u.temp_target.y,
            rank = |u| u.rank,
            informed = |u| u.informed,
            lost = |u| u.lost,
        );
    }

    /// How many UAVs (the lists must all be this long).
    pub fn len(&self) -> usize {
        self.id.len()
    }

    /// How many UAVs, when every list has as many.
    pub fn checked_len(&self) -> Option<usize> {
        let n = self.id.len();
        let f = [&self.x, &self.y, &self.z, &self.vx, &self.vy, &self.vz, &self.speed, &self.heading];
        let g = [&self.climb_rate, &self.temp_x, &self.temp_y];
        let b = [&self.temp_active, &self.informed, &self.lost];
        let same = f.iter().chain(&g).all(|v| v.len() == n)
            && b.iter().all(|v| v.len() == n)
            && self.mode.len() == n
            && self.rank.len() == n;
        same.then_some(n)
    }

    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// UAV at index `i`, when every list has it.
    pub fn get(&self, i: usize) -> Option<UavRecord> {
        Some(UavRecord {
            id: *self.id.get(i)?,
            position: Xyz { x: *self.x.get(i)?, y: *self.y.get(i)?, z: *self.z.get(i)? },
            velocity: Xyz { x: *self.vx.get(i)?, y: *self.vy.get(i)?, z: *self.vz.get(i)? },
            speed: *self.speed.get(i)?,
            heading: *self.heading.get(i)?,
            climb_rate: *self.climb_rate.get(i)?,
            mode: *self.mode.get(i)?,
            temp_target: TempTarget {
                active: *self.temp_active.get(i)?,
                x: *self.temp_x.get(i)?,
                y: *self.temp_y.get(i)?,
            },
            rank: *self.rank.get(i)?,
            informed: *self.informed.get(i)?,
            lost: *self.lost.get(i)?,
        })
    }
}

/// Per-tick metrics (`/metrics`), taken from the world's accumulators after the tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default, foxglove::Encode)]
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
    pub arrived_count: u64,
    pub lost_count: u64,
    /// Minimum separation and clearance so far (m; -1 while none was measured).
    pub min_separation_m: f64,
    pub min_clearance_m: f64,
    /// Collision pairs, penetrations and temporary-target activations so far.
    pub collisions: u64,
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, foxglove::Encode)]
pub struct FaultEvent {
    /// Simulated time (s).
    pub t: f64,
    /// `uav-lost` / `uav-recovered` (the world's flag changed at this tick), `agent-loss`,
    /// `restart`, `rejected` (the host's report).
    pub kind: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uav: Option<u64>,
    /// The host's record of the event (fields of `faults` in `columba run --json`), each field
    /// only where the kind has it: `agent-loss` agent, incarnation, path, detection_ms, injected;
    /// `restart` agent, uavs, incarnation; `outcome` state, losses, final_incarnation,
    /// within_arrival; `rejected` the counts by reason.
    #[serde(default)]
    pub detail: FaultDetail,
}

/// The typed fields of a [`FaultEvent`] (absent or empty where its kind has none).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, foxglove::Encode)]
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
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub uavs: Vec<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub losses: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_incarnation: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub within_arrival: Option<bool>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rejected: Vec<RejectCount>,
}

/// Rejected commands of one reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, foxglove::Encode)]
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
            uavs: e["uavs"].as_array().map_or(vec![], |a| a.iter().filter_map(|v| v.as_u64()).collect()),
            state: e["state"].as_str().map(str::to_string),
            losses: u("losses"),
            final_incarnation: u("final_incarnation"),
            within_arrival: e["within_arrival"].as_bool(),
            rejected: vec![],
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
        put("uavs", (!self.uavs.is_empty()).then(|| format!("{:?}", self.uavs)));
        put("state", self.state.clone());
        put("losses", self.losses.map(|v| v.to_string()));
        put("final incarnation", self.final_incarnation.map(|v| v.to_string()));
        put("within arrival", self.within_arrival.map(|v| v.to_string()));
        let rejected = self.rejected.iter().map(|c| format!("{} {}", c.count, c.reason)).collect::<Vec<_>>();
        put("rejected", (!rejected.is_empty()).then(|| rejected.join(", ")));
        write!(f, "{}", parts.join(", "))
    }
}

/// `/summary`: the run's result, its `--json` object as text (its shape differs between `sim`
/// and `run`), with the fields a replay checks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, foxglove::Encode)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, foxglove::Encode)]
pub struct ScenarioRecord {
    pub format_version: u32,
    pub columba_version: String,
    /// The scenario's name.
    pub name: String,
    /// The scenario as TOML, after `--rules` and `-n` were applied: what the world ran.
    pub toml: String,
    pub seed: u64,
    /// The controller's name (`--controller`).
    pub controller: String,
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
    /// The command line that made the recording.
    #[serde(default)]
    pub command_line: String,
    /// The wall clock at the start (ns since the Unix epoch): log time = this + simulated time.
    #[serde(default)]
    pub start_unix_ns: u64,
}

/// A scripted loss: UAV `uav` is lost from simulated time `t` (s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, foxglove::Encode)]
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
            controller: variant_name(controller),
            rules: rules.to_string(),
            mode: mode.to_string(),
            n_uavs: scenario.n_uavs(),
            dt_ctrl: scenario.params.dt_ctrl,
            t_max: scenario.mission.t_max,
            run_id: None,
            losses: vec![],
            command_line: std::env::args().collect::<Vec<_>>().join(" "),
            start_unix_ns: 0,
        }
    }

    /// The recorded controller.
    pub fn variant(&self) -> Result<Variant, String> {
        serde_json::from_value(serde_json::Value::String(self.controller.clone()))
            .map_err(|_| format!("unknown controller `{}` in the recording", self.controller))
    }

    /// The scenario back from its TOML (validated).
    pub fn scenario(&self) -> Result<Scenario, columba_world::scenario::ScenarioError> {
        columba_world::scenario::parse_str(&self.toml, &format!("{} (recorded)", self.name))
    }
}

/// The name `--controller` takes for `v`.
pub fn variant_name(v: Variant) -> String {
    serde_json::to_value(v).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default()
}

/// Latency percentiles in microseconds (of `/latency/summary`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, foxglove::Encode)]
pub struct Percentiles {
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

/// `/latency/summary`: the host's latency percentiles of a distributed run.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, foxglove::Encode)]
pub struct LatencySummary {
    pub downlink: Percentiles,
    pub compute: Percentiles,
    pub uplink: Percentiles,
    pub round_trip: Percentiles,
    pub tick: Percentiles,
}

/// What the end of a run adds to the recording.
#[derive(Debug, Clone, Default)]
pub struct Finish {
    /// The `--json` object of the command (`/summary`).
    pub summary: serde_json::Value,
    /// The host's latency percentiles (`/latency/summary`), for distributed runs.
    pub latency: Option<LatencySummary>,
    /// The host's fault events (`/faults`).
    pub faults: Vec<FaultEvent>,
    /// Where the host's ticks differed from in-process ones (`/control`).
    pub control: Vec<ControlEvent>,
}

impl Finish {
    /// The end of a distributed run from its `--json` object (`columba run --json`): the whole
    /// object as `/summary`, its `latency` as `/latency/summary`, its `faults` as events.
    pub fn from_report(report: serde_json::Value) -> Finish {
        let t_end = report["sim_time_s"].as_f64().unwrap_or(0.0);
        let faults = fault_events(&report["faults"], t_end);
        let latency = report.get("latency").and_then(|l| serde_json::from_value(l.clone()).ok());
        Finish { summary: report, latency, faults, control: vec![] }
    }
}

/// The host's `faults` object as events: `agent-loss` and `restart` at their times,
/// `rejected` (counts by reason, when any) and each `outcome` at the end.
pub fn fault_events(faults: &serde_json::Value, t_end: f64) -> Vec<FaultEvent> {
    let mut out = Vec::new();
    let uav = |v: &serde_json::Value| v["uav"].as_u64();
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
        let detail = FaultDetail { rejected, ..Default::default() };
        out.push(FaultEvent { t: t_end, kind: "rejected".into(), uav: None, detail });
    }
    out.sort_by(|a, b| a.t.total_cmp(&b.t));
    out
}

/// The kind of a [`ControlEvent`] (a number on the wire: the schema's name table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, foxglove::Encode)]
pub enum ControlKind {
    /// The host set the world's lost flag of the UAV (`lost`) at `tick`, in `phase`.
    #[default]
    LostFlag = 0,
    /// The host applied no command of the UAV at `tick..=last_tick`, the UAV not flagged lost.
    Skipped = 1,
    /// The UAV flew at `tick..=last_tick` a command computed from tick `computed_at`'s view.
    Substituted = 2,
}

/// When in a host tick a lost flag changed (a number on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, foxglove::Encode)]
pub enum ControlPhase {
    /// Before the tick's views: they show it.
    #[default]
    BeforeViews = 0,
    /// After the tick's commands were gathered, before they were applied.
    AfterGather = 1,
}

macro_rules! serde_as_u8 {
    ($t:ty, $($v:path = $n:literal),*) => {
        impl Serialize for $t {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_u8(*self as u8)
            }
        }
        impl<'de> Deserialize<'de> for $t {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                match u8::deserialize(d)? {
                    $($n => Ok($v),)*
                    v => Err(serde::de::Error::custom(format!("{}: {v} is none of its values", stringify!($t)))),
                }
            }
        }
    };
}
serde_as_u8!(ControlKind, ControlKind::LostFlag = 0, ControlKind::Skipped = 1, ControlKind::Substituted = 2);
serde_as_u8!(ControlPhase, ControlPhase::BeforeViews = 0, ControlPhase::AfterGather = 1);

/// `/control`: an event of the host's control log, where its tick differed from an in-process
/// tick ([`columba_world::replay`]); a replay re-applies them.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, foxglove::Encode)]
pub struct ControlEvent {
    pub kind: ControlKind,
    pub uav: u32,
    /// The tick, or the first of a run of ticks.
    pub tick: u64,
    /// The last tick of a run (`tick` for a lost flag).
    pub last_tick: u64,
    /// Simulated time at `tick` (s).
    pub t: f64,
    /// Of a lost flag: when in the tick, and set or cleared.
    pub phase: ControlPhase,
    pub lost: bool,
    /// Of a substituted command: the tick whose view it was computed from, and what it commanded
    /// (speed m/s, heading rad, altitude m, the force).
    pub computed_at: u64,
    pub v_c: f64,
    pub psi_c: f64,
    pub h_c: f64,
    pub u: [f64; 3],
    /// Of a substituted command: the whole command as JSON (what a replay applies); else empty.
    pub command: String,
}

impl ControlEvent {
    /// The recorded form of a log's event (`dt`: the control period).
    pub fn of(e: &columba_world::replay::ControlEvent, dt: f64) -> ControlEvent {
        use columba_world::replay::{ControlEvent as E, Phase};
        let mut out = ControlEvent {
            uav: e.uav(),
            tick: e.tick(),
            last_tick: e.last_tick(),
            t: e.tick() as f64 * dt,
            ..Default::default()
        };
        match e {
            E::LostFlag(f) => {
                out.kind = ControlKind::LostFlag;
                out.lost = f.lost;
                out.phase = match f.phase {
                    Phase::BeforeViews => ControlPhase::BeforeViews,
                    Phase::AfterGather => ControlPhase::AfterGather,
                };
            }
            E::Skipped(_) => out.kind = ControlKind::Skipped,
            E::Substituted(s) => {
                out.kind = ControlKind::Substituted;
                out.computed_at = s.computed_at;
                (out.v_c, out.psi_c, out.h_c, out.u) = (s.v_c(), s.psi_c(), s.h_c(), s.u());
                // Only the command: the run's fields are this event's own.
                out.command = serde_json::to_value(**s).map_or(String::new(), |v| v["command"].to_string());
            }
        }
        out
    }

    /// Every event of `log`.
    pub fn all(log: &columba_world::replay::ControlLog, dt: f64) -> Vec<ControlEvent> {
        log.events.iter().map(|e| ControlEvent::of(e, dt)).collect()
    }

    /// The log's event back.
    pub fn to_log_event(&self) -> Result<columba_world::replay::ControlEvent, String> {
        use columba_world::replay::{ControlEvent as E, LostFlag, Phase, Skipped, Substituted};
        let (uav, from, to) = (self.uav, self.tick, self.last_tick);
        Ok(match self.kind {
            ControlKind::LostFlag => E::LostFlag(LostFlag {
                tick: from,
                uav,
                lost: self.lost,
                phase: match self.phase {
                    ControlPhase::BeforeViews => Phase::BeforeViews,
                    ControlPhase::AfterGather => Phase::AfterGather,
                },
            }),
            ControlKind::Skipped => E::Skipped(Skipped { uav, from, to }),
            ControlKind::Substituted => {
                let v = serde_json::json!({ "uav": uav, "from": from, "to": to, "computed_at": self.computed_at,
                    "command": serde_json::from_str::<serde_json::Value>(&self.command)
                        .map_err(|e| format!("control event of UAV {uav} at tick {from}: its command: {e}"))? });
                let s: Substituted = serde_json::from_value(v)
                    .map_err(|e| format!("control event of UAV {uav} at tick {from}: its command: {e}"))?;
                E::Substituted(Box::new(s))
            }
        })
    }
}

/// What was written.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RecordStats {
    pub ticks: u64,
    pub messages: u64,
    /// Bytes of the file (0 without one).
    pub bytes: u64,
    /// Ticks not sent to a live-only writer that was behind (the run never waits for a viewer).
    pub dropped_ticks: u64,
    /// CPU time the writer thread used (s).
    pub writer_cpu_s: f64,
}

/// Where a recorder's messages go: a file, a live server, or both.
#[derive(Debug, Clone, Default)]
pub struct Outputs {
    /// `--record FILE.mcap`.
    pub file: Option<std::path::PathBuf>,
    /// `--live ADDR`.
    pub live: Option<std::net::SocketAddr>,
}

impl Outputs {
    pub fn is_empty(&self) -> bool {
        self.file.is_none() && self.live.is_none()
    }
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
    /// Without a file the writer may fall behind: ticks are then dropped, never waited for.
    lossy: bool,
    dropped: u64,
    live_addr: Option<std::net::SocketAddr>,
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
        Recorder::start(&Outputs { file: Some(path.to_path_buf()), live: None }, scenario, record)
    }

    /// Opens the outputs (the file, the live server) and starts the writer thread; writes
    /// `/scenario` first. The log times start at the wall clock now.
    pub fn start(out: &Outputs, scenario: &Scenario, mut record: ScenarioRecord) -> Result<Recorder, RecordError> {
        let (tx, rx) = crossbeam::channel::bounded(QUEUE);
        let (recycle_tx, recycle) = crossbeam::channel::bounded(QUEUE + 4);
        record.start_unix_ns = writer::unix_ns();
        let w = writer::Sink::create(out, scenario, &record)?;
        let live_addr = w.live_addr();
        let what = out.file.as_ref().map_or_else(|| "--live".to_string(), |p| p.display().to_string());
        let handle = std::thread::Builder::new()
            .name("columba-record".into())
            .spawn(move || {
                columba_os::set_thread_nice(WRITER_NICE);
                let mut stats = writer::run(w, rx, recycle_tx)?;
                stats.writer_cpu_s = thread_cpu_s();
                Ok(stats)
            })
            .map_err(|e| RecordError::Io { path: what, source: e })?;
        Ok(Recorder {
            tx: Some(tx),
            lossy: out.file.is_none(),
            dropped: 0,
            live_addr,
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
            collisions: m.collision_pairs.len() as u64,
            penetrations: m.penetrations,
            temp_target_activations: m.activations,
            components: m.components_last,
        };
        (self.prev_order, self.prev_h, self.prev_dist) = (m.order_sum, m.h_share_sum, m.mean_distance_sum);
        let frame = Frame { tick: w.tick(), t: w.time(), wall_dt_ns, metrics, uavs };
        let Some(tx) = self.tx.as_ref() else {
            self.failed = true;
            return;
        };
        let sent = match self.lossy {
            false => tx.send(Msg::Tick(frame)).map_err(|_| true),
            true => tx.try_send(Msg::Tick(frame)).map_err(|e| e.is_disconnected()),
        };
        match sent {
            Ok(()) => {}
            Err(true) => self.failed = true,
            Err(false) => self.dropped += 1,
        }
    }

    /// The live server's address (`--live`; the port chosen when 0 was asked for).
    pub fn live_addr(&self) -> Option<std::net::SocketAddr> {
        self.live_addr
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
        let mut stats = match self.handle.take() {
            Some(h) => h.join().map_err(|_| RecordError::WriterGone)??,
            None => return Err(RecordError::WriterGone),
        };
        stats.dropped_ticks = self.dropped;
        Ok(stats)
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
