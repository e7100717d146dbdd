//! The host process (`columba host`, and the engine of `columba run`): owns world time, the UAV
//! dynamics, the obstacles, the communication model and the record of the run, and supervises
//! the agent processes that run the controllers. Views go out and commands come back through
//! iceoryx2 shared memory.
pub mod faults;
mod host;
pub mod latency;
pub mod placement;
pub mod shard;
pub mod supervisor;
pub mod validate;

use anyhow::Result;
/// Agent threads at most (`--agent-threads`).
pub use columba_agent::MAX_THREADS as MAX_AGENT_THREADS;
use columba_transport::Wait;
use columba_transport::ipc::RunSpace;
pub use columba_transport::link::{AgentEnd, LossPath};
use columba_world::Scenario;
use columba_world::{Summary, Variant, World};
pub use faults::{Chaos, Kill, Restart, RestartPolicy};
use latency::LatencyReport;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// How world time advances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// A tick waits for every live agent's command: deterministic, the same bits as `columba sim`.
    Lockstep,
    /// The host ticks at wall rate `factor`/dt_ctrl with the latest command of each UAV.
    Realtime { factor: f64 },
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime { .. } => "realtime",
        }
    }
}

/// How views and commands travel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// iceoryx2 zero-copy shared memory (the default).
    Iceoryx2,
    /// Unix domain sockets with bincode frames: the copy-through-the-kernel baseline.
    Uds,
    /// Agents as threads of the host, crossbeam channels: the no-process-boundary lower bound.
    Inproc,
    /// Eclipse Zenoh sessions (`HostConfig::zenoh`): agents on this or other machines.
    Zenoh,
}

impl Transport {
    pub fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Uds => "uds",
            Transport::Inproc => "inproc",
            Transport::Zenoh => "zenoh",
        }
    }
}

/// How a lockstep tick wakes the iceoryx2 agents and the host (other transports wake through
/// their own channels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// The futex tick gate of `columba_transport::gate` (spawned agents only).
    Gate,
    /// The iceoryx2 event services (`agent/<a>/wake`, `agent/<a>/done`).
    Events,
}

impl Wake {
    pub fn name(self) -> &'static str {
        match self {
            Wake::Gate => "gate",
            Wake::Events => "events",
        }
    }
}

/// Who starts the agents.
#[derive(Debug, Clone, PartialEq)]
pub enum Agents {
    /// The host spawns `exe agent …` processes.
    Spawn { exe: PathBuf },
    /// The user starts them (`columba agent --run RUN-ID --uav I`).
    External,
}

/// A validated host configuration.
#[derive(Debug, Clone)]
pub struct HostConfig {
    pub scenario: Scenario,
    pub seed: u64,
    pub variant: Variant,
    pub mode: Mode,
    pub wait: Wait,
    pub transport: Transport,
    /// iceoryx2 only; agents started by hand always use [`Wake::Events`].
    pub wake: Wake,
    pub uavs_per_agent: usize,
    pub agents: Agents,
    pub space: RunSpace,
    /// Lockstep: an agent that has not answered a tick within this is lost.
    pub tick_timeout: Duration,
    /// How long to wait for every agent's hello.
    pub ready_timeout: Duration,
    /// Ticks excluded from `ticks_per_s` and the latency histograms (benchmarks).
    pub warmup_ticks: u64,
    /// Agents killed (SIGKILL) at given simulated times.
    pub kills: Vec<Kill>,
    /// Random kills.
    pub chaos: Option<Chaos>,
    pub restart: Restart,
    /// Agents started misbehaving on purpose (test doubles): (agent, kind).
    pub misbehave: Vec<(usize, String)>,
    /// CPU placement of the host and its spawned agents (lockstep only; see `placement`).
    pub placement: placement::PlacementPolicy,
    /// Host threads at most (0: one per core of a spread plan, see `shard`; 1: one thread).
    pub host_threads: usize,
    /// Threads each agent runs its controllers on (`columba agent --threads`).
    pub agent_threads: usize,
    /// Zenoh (a whole run, or the remote agents of a mixed one): where the host's session
    /// listens, and a Zenoh configuration file.
    pub zenoh: columba_transport::zenoh::ZenohOpts,
    /// iceoryx2 only: agents served over Zenoh instead (a mixed run); started by hand on their
    /// machines unless `spawn_remote`.
    pub remote_agents: Vec<usize>,
    /// The host spawns the remote agents too, on its own machine (over its Zenoh endpoint).
    pub spawn_remote: bool,
    /// iceoryx2 only: agents started by hand (in any language) over shared memory while the host
    /// spawns the others; they wake over events, so the run has no tick gate.
    pub external_agents: Vec<usize>,
    /// A command the host runs each Zenoh agent it spawns under (e.g. `ip netns exec NS`); it
    /// must exec the agent in its own process.
    pub zenoh_launcher: Vec<String>,
}

/// One agent as reported in the result (its last incarnation).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct AgentInfo {
    pub agent: usize,
    /// Its process (the host's for threads; none for an agent started by hand).
    pub pid: Option<u32>,
    pub uavs: Vec<usize>,
    pub incarnation: u32,
    /// How the process ended (`exit 0`, `signal 9`, … ; `external` if started by hand).
    pub exit: AgentEnd,
    /// The cores it was allowed to run on (read back from the kernel after the spawn).
    pub cpus: Vec<usize>,
    /// The transport it was served over (`iceoryx2`, `zenoh`, ...).
    pub transport: String,
    /// Its controller's compute time and its UAVs' round trips over the run.
    pub latency: latency::AgentLatency,
}

/// A UAV whose agent was lost.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Loss {
    pub uav: usize,
    pub agent: usize,
    pub incarnation: u32,
    pub t_s: f64,
    /// Which detection fired.
    pub path: LossPath,
    /// From the injected kill (or, for faults not injected, from the last valid command) to
    /// detection.
    pub detection_ms: f64,
    /// Whether this loss followed a kill injected by `--kill` or `--chaos`.
    pub injected: bool,
}

/// A restarted agent.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RestartEvent {
    pub agent: usize,
    pub uavs: Vec<usize>,
    pub incarnation: u32,
    /// Simulated time the new incarnation said hello.
    pub t_s: f64,
}

/// Where a UAV whose agent was lost ended up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum UavFate {
    /// Flying under a new incarnation of its agent at the end.
    Restarted,
    /// Under the loss policy at the end.
    Lost,
}

/// What became of a UAV whose agent was lost.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Outcome {
    pub uav: usize,
    pub losses: usize,
    pub state: UavFate,
    pub final_incarnation: u32,
    /// Within R_arrive of the target at the end.
    pub within_arrival: bool,
}

#[derive(Debug, Clone, Serialize, PartialEq, Default)]
pub struct Faults {
    pub injected_kills: u32,
    pub losses: Vec<Loss>,
    pub restarts: Vec<RestartEvent>,
    /// Rejected commands by reason ([`validate::Reject::name`]).
    pub rejected: std::collections::BTreeMap<String, u64>,
    /// The first [`MAX_REJECT_DETAIL`] judged commands rejected, each with what failed.
    pub rejected_detail: Vec<RejectDetail>,
    pub outcomes: Vec<Outcome>,
    /// Dead nodes named like a spawned agent but made by another process: not believed.
    pub impostor_nodes: u32,
}

/// How many rejections `faults.rejected_detail` keeps (the counts in `faults.rejected` are whole).
pub const MAX_REJECT_DETAIL: usize = 64;

/// A rejected command: whose, when, why, and the field that failed with its value and the range
/// it had to be in (`[lo, hi]`; a single allowed value as `[v, v]`; none for a value with no
/// range, such as a NaN).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RejectDetail {
    pub reason: String,
    pub uav: usize,
    pub agent: usize,
    /// The host's tick when it was judged.
    pub tick: u64,
    pub field: String,
    pub value: f64,
    pub limit: Option<[f64; 2]>,
}

impl std::fmt::Display for RejectDetail {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "UAV {} (agent {}) at tick {}: {}: {} = {}",
            self.uav, self.agent, self.tick, self.reason, self.field, self.value
        )?;
        match self.limit {
            Some([lo, hi]) if lo == hi => write!(f, ", expected {lo}"),
            Some([lo, hi]) => write!(f, ", allowed [{lo}, {hi}]"),
            None => Ok(()),
        }
    }
}

impl Faults {
    /// Counts one rejected command.
    pub fn count_rejected(&mut self, r: validate::Reject) {
        *self.rejected.entry(r.name().to_string()).or_default() += 1;
    }
}

/// Realtime statistics.
#[derive(Debug, Clone, Serialize, PartialEq, Default)]
pub struct Realtime {
    /// UAV-ticks integrated without a command for that tick.
    pub deadline_misses: u64,
    /// Mean and max age (ticks) of the command applied at a tick.
    pub command_age_mean_ticks: f64,
    pub command_age_max_ticks: u64,
    /// Ticks whose processing overran the period.
    pub overruns: u64,
}

/// The result of a distributed run.
#[derive(Debug, Clone, Serialize)]
pub struct HostReport {
    #[serde(flatten)]
    pub summary: Summary,
    pub run_id: String,
    pub mode: String,
    pub transport: String,
    /// `gate`, `events` (iceoryx2) or the transport's own channel (`socket`, `channel`).
    pub wake: String,
    pub wait: String,
    /// `spread` when the host and its agents were pinned (see `placement`), else `none`.
    pub placement: String,
    /// The core the host ran on under `spread`.
    pub host_cpu: Option<usize>,
    /// Host threads that served agents: one per core when the tick was sharded (`shard`), else 1.
    pub host_threads: usize,
    /// Threads each agent ran its controllers on (`--agent-threads`).
    pub agent_threads: usize,
    pub agents: Vec<AgentInfo>,
    pub latency: LatencyReport,
    /// Where the host's ticks went (means over the timed ticks).
    pub host_phases: HostPhases,
    pub ticks_per_s: f64,
    pub faults: Faults,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub realtime: Option<Realtime>,
    /// Set when the run was interrupted (SIGINT/SIGTERM).
    pub interrupted: bool,
    /// What made the run's ticks differ from the in-process tick (losses, returns, commands not
    /// applied or not of the tick's view): `columba_world::replay::run_logged` with it flies the
    /// run bit for bit. Empty for a lockstep run without faults; not part of the JSON report.
    #[serde(skip)]
    pub control_log: columba_world::replay::ControlLog,
}

/// Mean wall time per tick of each phase of the host's tick loop (µs), over the ticks after the
/// warm-up. They add up to the tick: what the host's core does besides the host (agents placed
/// there, other processes) counts in the phase it interrupts.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct HostPhases {
    /// Ticks averaged over.
    pub ticks: u64,
    /// Fault injection and the world's snapshot (bodies, delay, neighbour grid).
    pub prepare_us: f64,
    /// Each UAV's neighbourhood, view and publish, and the agents' wake-ups.
    pub publish_us: f64,
    /// Until the last live agent answered (draining commands as they come), or the deadline.
    pub wait_us: f64,
    /// Loss checks, the tick latency, the commands handed to the world.
    pub apply_us: f64,
    /// The dynamics, metrics and trajectory hash of the tick, and the `on_tick` hook.
    pub step_us: f64,
    /// Commands still to collect, per tick, when the host woke to its tick's last answer (with
    /// blocking waits; the others it collected while agents still computed: the tick gate wakes
    /// it every few answers, and it looks while it publishes).
    pub last_batch: f64,
}

/// Runs the host to the end of the scenario; `on_tick` sees the world after every tick.
pub fn run(cfg: &HostConfig, stop: Arc<AtomicBool>, on_tick: impl FnMut(&World)) -> Result<HostReport> {
    host::run(cfg, stop, on_tick)
}
