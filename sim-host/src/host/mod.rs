//! The host's control loop and its supervision of agents, one responsibility per file: the run's
//! set-up and state (here), [`start`] (spawn and hellos), [`tick`] (the tick loop), [`collect`]
//! (each command's bookkeeping), [`supervise`] (losses, restarts, fault injection) and [`report`]
//! (a stop that leaves nothing behind, and the report).
use crate::faults::{ChaosProcess, RestartPolicy};
use crate::latency::Latencies;
use crate::shard::{AgentTick, LaneOut, Pass, ShardPass, UavTick};
use crate::supervisor::Supervisor;
use crate::validate::{Received, Reject, counts_as_answer, reject};
use crate::{
    AgentEnd, AgentInfo, Agents, Faults, HostConfig, HostPhases, HostReport, Loss, LossPath, Mode, Outcome, Realtime,
    RestartEvent, Transport, UavFate, Wake,
};
use anyhow::{Context, Result, anyhow};
use columba_model::wire::Command;
use columba_model::wire::{READY_TICK, WIRE_VERSION};
use columba_os::mono_ns;
use columba_transport::Wait;
use columba_transport::iox::host::{GateSpec, with_link};
use columba_transport::ipc::{RunClaim, RunSpace, cleanup_dead_nodes};
use columba_transport::link::Packing;
use columba_transport::link::{AgentConfig, HostLink, LaneLink};
use columba_world::pool::{Job, Pool};
use columba_world::replay::{Applied, ControlRecorder, Phase};
use columba_world::tick::{Control, Lanes, Ticker};
use columba_world::{Frozen, Lists, World};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The host's link (out of its place only while it drains a UAV's commands into the host).
macro_rules! link {
    ($h:expr) => {
        $h.link.as_deref_mut().expect("the link is in place")
    };
}

mod collect;
mod info;
mod report;
mod settings;
mod start;
mod supervise;
#[cfg(test)]
mod tests;
mod tick;

/// Invalid commands in a row after which an agent is faulty.
const FAULTY_STREAK: u32 = 3;
/// Realtime: an agent without a fresh command for this many control periods is lost.
const REALTIME_MISSED_PERIODS: u64 = 2;
/// How often the host asks its link for dead agents (iceoryx2: what the link's dead-node watch
/// thread found; uds: closed sockets; inproc: finished threads).
const NODE_CHECK: Duration = Duration::from_millis(100);
/// Views published per tick-gate wake-up (agents packing fewer UAVs share one `FUTEX_WAKE`).
const GATE_WAKE_UAVS: usize = 8;
/// Answers per wake-up of the host by the tick gate (agents packing more UAVs wake it after fewer).
const GATE_ANSWER_UAVS: usize = 16;
/// The host's ask for dead agents waits at least this many times its own last duration, so it
/// costs at most 1/NODE_CHECK_DUTY of the host's time whatever the transport does for it.
const NODE_CHECK_DUTY: u32 = 20;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Status {
    /// Spawned (or expected), hello not yet received.
    Starting,
    Live,
    /// Lost, waiting for a restart at the given instant.
    Restarting(Instant),
    /// Lost for good.
    Lost,
}

struct AgentSlot {
    uavs: std::ops::Range<usize>,
    incarnation: u32,
    status: Status,
    restarts: u32,
    /// When we injected a kill into the current incarnation.
    killed_at: Option<Instant>,
    /// Last valid command or hello.
    last_seen: Instant,
    invalid_streak: u32,
    pid: u32,
    /// Hellos still missing from the current incarnation.
    hello_missing: usize,
    /// When the current incarnation was started (or, for agents started by hand, the host).
    started: Instant,
    /// What its info entry says besides its status: the last hello verdict, the last rejection.
    told: columba_model::info::AgentInfo,
    /// Changed since its entry was last written.
    info_dirty: bool,
}

#[derive(Clone, Copy)]
struct UavSlot {
    agent: usize,
    /// Its agent is live and said hello.
    live: bool,
    answered: bool,
    sent_ns: u64,
    publisher: Option<u128>,
    /// Last tick for which a valid command was applied.
    last_tick: Option<u64>,
    /// A view of this tick was published to it.
    viewed: bool,
    /// Tick at which it (re)joined.
    since_tick: u64,
    lost_count: usize,
}

/// The run's claim on its id; removes the run's files when dropped (after every port and
/// process is gone), then releases the id.
struct FilesGuard(RunClaim);

impl Drop for FilesGuard {
    fn drop(&mut self) {
        let _ = cleanup_dead_nodes(&self.0.space().config());
        self.0.space().remove_files();
    }
}

/// The host threads' tick: each pool worker owns its lane of the transport (`shard.rs`).
type HostTicker = Ticker<Box<dyn LaneLink>>;

struct Host<'a> {
    /// The configuration, resolved once.
    set: settings::Settings,
    link: Option<&'a mut dyn HostLink>,
    /// Agents lost while the link drained commands, whose thread or process the link ends next.
    unended: Vec<usize>,
    sup: Supervisor,
    agents: Vec<AgentSlot>,
    uavs: Vec<UavSlot>,
    faults: Faults,
    lat: Latencies,
    rt: Realtime,
    age_sum: u64,
    age_count: u64,
    pending: usize,
    reaped: Arc<AtomicBool>,
    last_node_check: Instant,
    node_check_every: Duration,
    kills_done: Vec<bool>,
    chaos: Option<ChaosProcess>,
    woken: Vec<usize>,
    /// Per agent: live at the tick's start (what the link arms its wake-ups for).
    live_agents: Vec<bool>,
    last_cmd_ns: u64,
    /// Each UAV's own parameters (type limits) for command validation.
    own: Vec<columba_model::wire::OwnParams>,
    /// The CPU plan in force (empty: nothing pinned).
    plan: crate::placement::Plan,
    /// Nanoseconds spent in each phase of a tick (`HostPhases`), and the ticks counted.
    phase_ns: [u64; PHASES],
    phase_ticks: u64,
    /// Commands collected by the poll that completed each tick (`HostPhases::last_batch`).
    last_batch_sum: u64,
    /// A host thread per core (`shard.rs`), when the tick is sharded, and its CPU plan.
    shard: Option<Sharding>,
    sharded_plan: Option<crate::placement::Plan>,
    /// What the host reads of the world while the world is borrowed by the tick: the tick, its
    /// time, each UAV's height (to check commands) and whether it is informed.
    now: Now,
    z: Vec<f64>,
    informed: Vec<bool>,
    /// Losses and returns for the world, in order, applied before the tick's commands.
    lost_changes: Vec<(usize, bool)>,
    /// What made this run's ticks differ from the in-process tick (`HostReport::control_log`).
    control_log: ControlRecorder,
    /// The tick's: when its first view went out, its deadline, a publishing error.
    first_pub: u64,
    published_ns: u64,
    deadline: Instant,
    next_tick_at: Instant,
    lane_error: Option<anyhow::Error>,
    /// Agents whose info entry is to be written again.
    info_dirty: Vec<usize>,
    /// Agents ready, and the port of their hello, whose liveness the link is to watch.
    binds: Vec<(usize, u128)>,
    /// Hello refusals already logged (the first of each reason is).
    refusals_logged: Vec<info::Refusal>,
    /// The run is over (every entry says so).
    finished: bool,
}

/// The world's clock as the host last synchronised it.
#[derive(Debug, Clone, Copy, Default)]
struct Now {
    tick: u64,
    t_s: f64,
}

/// The sharded tick's threads and per-thread state (`shard.rs`). Lane `l` of the gate is served by
/// `workers[l]`; the last lane by the main thread.
struct Sharding {
    /// Per lane: its agents and its UAVs.
    lane_agents: Vec<std::ops::Range<usize>>,
    lane_uavs: Vec<std::ops::Range<usize>>,
    agent_uavs: Vec<std::ops::Range<usize>>,
    agent_ticks: Vec<AgentTick>,
    uav_ticks: Vec<UavTick>,
    /// What each lane's last pass found.
    out: Vec<LaneOut>,
}

/// The plan of a sharded host for this run, with the first agent of each lane, or None.
fn shard_plan(cfg: &HostConfig, n_agents: usize, k: usize) -> Option<(crate::placement::Plan, Vec<usize>)> {
    let eligible = cfg.host_threads != 1
        && cfg.transport == Transport::Iceoryx2
        && cfg.remote_agents.is_empty()
        && cfg.external_agents.is_empty()
        && cfg.wake == Wake::Gate
        && cfg.wait == Wait::Block
        && cfg.mode == Mode::Lockstep
        && matches!(cfg.agents, Agents::Spawn { .. })
        && cfg.placement.spreads(n_agents, k);
    if !eligible {
        return None;
    }
    let mut cpus = crate::placement::allowed_cpus();
    let most = if cfg.host_threads == 0 { columba_transport::gate::MAX_LANES } else { cfg.host_threads };
    cpus.truncate(most.min(columba_transport::gate::MAX_LANES));
    let plan = crate::placement::spread_with(&cpus, n_agents, crate::placement::SHARDED_HOST_CORE_SHARE);
    let host = plan.host_cpu?;
    // Lanes: the plan's blocks of agents per core, in order (the host's core's block last).
    let mut starts = vec![0];
    for a in 1..n_agents {
        if plan.agent_cpu[a] != plan.agent_cpu[a - 1] {
            starts.push(a);
        }
    }
    // Every core must have agents, the host's too (else one thread does as well).
    if starts.len() != cpus.len() || plan.agent_cpu[n_agents - 1] != host {
        return None;
    }
    Some((plan, starts))
}

/// prepare, publish, wait, apply, step (`HostPhases`).
const PHASES: usize = 5;

pub fn run(cfg: &HostConfig, stop: Arc<AtomicBool>, mut on_tick: impl FnMut(&World)) -> Result<HostReport> {
    let t_start = Instant::now();
    let n = cfg.scenario.n_uavs();
    let k = cfg.uavs_per_agent.clamp(1, n);
    let n_agents = n.div_ceil(k);
    let mut set = settings::Settings::resolve(cfg, n_agents, k)?;
    columba_os::raise_fd_limit();
    let world = World::new(&cfg.scenario, cfg.seed, cfg.variant).map_err(|e| anyhow!("{e}"))?;
    let own = (0..n).map(|i| *world.own_params(i)).collect();
    // The id is this run's alone from here (or the run touches nothing and says why).
    let _files = FilesGuard(cfg.space.claim().map_err(anyhow::Error::msg)?);
    set.secret = *_files.0.secret();
    // Stale resources of dead nodes of this namespace (a previous crashed run with this id).
    cleanup_dead_nodes(&cfg.space.config());
    match cfg.transport {
        Transport::Iceoryx2 => {
            let sharded = shard_plan(cfg, n_agents, k);
            let lanes = sharded.as_ref().map_or(vec![0], |(_, l)| l.clone());
            // The main thread owns the ports of the last lane's agents; each worker its lane's.
            let lane_uavs: Vec<std::ops::Range<usize>> = (0..lanes.len())
                .map(|l| {
                    let end = lanes.get(l + 1).map_or(n, |&a| a * k);
                    lanes[l] * k..end
                })
                .collect();
            // Agents started by hand wake over events (they have no gate): so does everyone then.
            let gate = match (&cfg.agents, cfg.wake) {
                _ if !cfg.external_agents.is_empty() => None,
                // About GATE_WAKE_UAVS views per FUTEX_WAKE: fewer system calls, and the first
                // agents still start while the host publishes to the rest. The host is woken
                // about every GATE_ANSWER_UAVS answers, to collect them while the rest still
                // compute.
                (Agents::Spawn { .. }, Wake::Gate) => Some(GateSpec {
                    group: (GATE_WAKE_UAVS / k).max(1),
                    step: (GATE_ANSWER_UAVS / k).max(1) as u32,
                    lanes: lanes.clone(),
                }),
                _ => None,
            };
            // A mixed run: Zenoh's callbacks end the host's waits on iceoryx2 through this.
            let nudge = match cfg.remote_agents.is_empty() {
                true => None,
                false => Some(Arc::new(columba_os::EventFd::new().context("the mixed run's nudge descriptor")?)),
            };
            with_link(&cfg.space, Packing::new(n, k), gate, nudge.clone(), |link| {
                if let Some(ev) = nudge {
                    return fly_mixed(cfg, set, link, ev, world, own, stop, t_start, &mut on_tick);
                }
                let (ticker, shard) = match sharded {
                    Some((plan, lanes)) => sharded_tick(cfg, &world, &*link, plan, &lanes, lane_uavs)?,
                    None => (one_thread(&world), None),
                };
                fly_over(cfg, set, link, world, ticker, own, stop, t_start, &mut on_tick, shard)
            })
        }
        Transport::Uds => {
            let mut link = columba_transport::uds::host::UdsHost::create(&cfg.space, Packing::new(n, k))?;
            let ticker = one_thread(&world);
            fly_over(cfg, set, &mut link, world, ticker, own, stop, t_start, &mut on_tick, None)
        }
        Transport::Zenoh => {
            let mut link =
                columba_transport::zenoh::host::ZenohHost::create(&cfg.space.run_id, Packing::new(n, k), &cfg.zenoh)?;
            let ticker = one_thread(&world);
            fly_over(cfg, set, &mut link, world, ticker, own, stop, t_start, &mut on_tick, None)
        }
        Transport::Inproc => {
            let agents = inproc_agents(cfg, n, k, &set.secret)?;
            let mut link = columba_transport::inproc::host::InprocHost::new(agents, n, columba_agent::inproc_thread);
            let ticker = one_thread(&world);
            fly_over(cfg, set, &mut link, world, ticker, own, stop, t_start, &mut on_tick, None)
        }
    }
}

/// The tick of a sharded host over `link`'s lanes: `lanes` (their first agents) as `plan` has them,
/// lane `l` with the UAVs `lane_uavs[l]`, every lane but the last served by a pool thread pinned to
/// its core, which opens its lane there.
fn sharded_tick(
    cfg: &HostConfig,
    world: &World,
    link: &dyn HostLink,
    plan: crate::placement::Plan,
    lanes: &[usize],
    lane_uavs: Vec<std::ops::Range<usize>>,
) -> Result<(HostTicker, Option<(crate::placement::Plan, Sharding)>)> {
    let n = world.n_uavs();
    let k = cfg.uavs_per_agent.clamp(1, n);
    let n_agents = n.div_ceil(k);
    let open = link.lane_opener().ok_or_else(|| anyhow!("the {} transport has no lanes", link.name()))?;
    let cpus: Vec<usize> = lanes.iter().map(|&a| plan.agent_cpu[a]).collect();
    // Pool worker `l` serves lane `l - 1`.
    let pool = Pool::with_state(lanes.len(), "host-shard", move |l| {
        let _ = crate::placement::pin_self(&[cpus[l - 1]]);
        open(l - 1).with_context(|| format!("host thread {l}"))
    })?;
    let cuts = lane_uavs[1..].iter().map(|r| r.start).collect();
    let ticker = Ticker::with_pool(world, pool, cuts, false);
    let sharding = Sharding {
        out: (0..lanes.len()).map(|_| LaneOut::default()).collect(),
        lane_agents: (0..lanes.len()).map(|l| lanes[l]..lanes.get(l + 1).copied().unwrap_or(n_agents)).collect(),
        lane_uavs,
        agent_ticks: vec![AgentTick { live: false, incarnation: 0 }; n_agents],
        uav_ticks: (0..n).map(|i| UavTick { agent: i / k, ..Default::default() }).collect(),
        agent_uavs: (0..n_agents).map(|a| a * k..((a + 1) * k).min(n)).collect(),
    };
    Ok((ticker, Some((plan, sharding))))
}

/// A mixed run over `local` (iceoryx2) and a Zenoh link for the remote agents, whose callbacks
/// signal `ev` and nudge the tick gate's host word.
#[allow(clippy::too_many_arguments)]
fn fly_mixed(
    cfg: &HostConfig,
    set: settings::Settings,
    local: &mut columba_transport::iox::host::IoxLink<'_>,
    ev: Arc<columba_os::EventFd>,
    world: World,
    own: Vec<columba_model::wire::OwnParams>,
    stop: Arc<AtomicBool>,
    t_start: Instant,
    on_tick: &mut impl FnMut(&World),
) -> Result<HostReport> {
    let n = world.n_uavs();
    let packing = Packing::new(n, cfg.uavs_per_agent.clamp(1, n));
    let gate = local.gate();
    let nudge: columba_transport::zenoh::host::Nudge = Arc::new(move || {
        ev.signal();
        if let Some(g) = &gate {
            g.nudge_lane(0);
        }
    });
    let remote = columba_transport::zenoh::host::ZenohHost::create_for(
        &cfg.space.run_id,
        packing,
        &cfg.zenoh,
        &set.remote,
        Some(nudge),
    )?;
    let is_remote = set.remote.clone();
    let mut link = columba_transport::mixed::MixedLink::new(local, remote, packing, is_remote);
    let ticker = one_thread(&world);
    fly_over(cfg, set, &mut link, world, ticker, own, stop, t_start, on_tick, None)
}

/// The tick of an unsharded host: every UAV on this thread.
fn one_thread(world: &World) -> HostTicker {
    Ticker::with_pool(world, Pool::caller_only(), Vec::new(), false)
}

/// The configurations of the in-process agents (threads) of `cfg`: `k` UAVs each.
fn inproc_agents(
    cfg: &HostConfig,
    n: usize,
    k: usize,
    secret: &columba_model::wire::Secret,
) -> Result<Vec<AgentConfig>> {
    (0..n.div_ceil(k))
        .map(|a| {
            let misbehave = match cfg.misbehave.iter().find(|(ma, _)| *ma == a) {
                Some((_, kind)) => Some(kind.parse().map_err(anyhow::Error::msg)?),
                None => None,
            };
            Ok(AgentConfig {
                space: cfg.space.clone(),
                agent: a,
                uavs: (a * k..((a + 1) * k).min(n)).collect(),
                wait: cfg.wait,
                incarnation: 0,
                incarnation_from_host: false,
                open_timeout: Duration::from_secs(10),
                watchdog: Duration::from_millis(250),
                misbehave,
                spawned: true,
                secret: *secret,
                threads: cfg.agent_threads.max(1),
            })
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn fly_over<'a>(
    cfg: &'a HostConfig,
    set: settings::Settings,
    link: &'a mut dyn HostLink,
    mut world: World,
    mut ticker: HostTicker,
    own: Vec<columba_model::wire::OwnParams>,
    stop: Arc<AtomicBool>,
    t_start: Instant,
    on_tick: &mut impl FnMut(&World),
    shard: Option<(crate::placement::Plan, Sharding)>,
) -> Result<HostReport> {
    let n = cfg.scenario.n_uavs();
    let k = cfg.uavs_per_agent.clamp(1, n);
    let n_agents = n.div_ceil(k);
    let reaped = Arc::new(AtomicBool::new(false));
    let sigchld = signal_hook::flag::register(signal_hook::consts::SIGCHLD, reaped.clone())?;
    let now = Instant::now();
    let mut h = Host {
        set,
        link: Some(link),
        unended: Vec::new(),
        sup: Supervisor::default(),
        agents: (0..n_agents)
            .map(|a| {
                let uavs = a * k..((a + 1) * k).min(n);
                AgentSlot {
                    hello_missing: uavs.len(),
                    uavs,
                    incarnation: 0,
                    status: Status::Starting,
                    restarts: 0,
                    killed_at: None,
                    last_seen: now,
                    invalid_streak: 0,
                    pid: 0,
                    started: now,
                    told: columba_model::info::AgentInfo::zeroed(),
                    info_dirty: false,
                }
            })
            .collect(),
        uavs: (0..n)
            .map(|i| UavSlot {
                agent: i / k,
                live: false,
                answered: false,
                sent_ns: 0,
                publisher: None,
                last_tick: None,
                viewed: false,
                since_tick: 0,
                lost_count: 0,
            })
            .collect(),
        faults: Faults::default(),
        lat: Latencies::new(n_agents),
        live_agents: vec![false; n_agents],
        rt: Realtime::default(),
        age_sum: 0,
        age_count: 0,
        pending: 0,
        reaped,
        last_node_check: now,
        node_check_every: NODE_CHECK,
        kills_done: vec![false; cfg.kills.len()],
        chaos: cfg.chaos.map(ChaosProcess::new),
        woken: Vec::new(),
        last_cmd_ns: 0,
        own,
        plan: crate::placement::Plan::default(),
        phase_ns: [0; PHASES],
        last_batch_sum: 0,
        phase_ticks: 0,
        sharded_plan: shard.as_ref().map(|(p, _)| p.clone()),
        shard: shard.map(|(_, s)| s),
        now: Now::default(),
        z: vec![0.0; n],
        informed: (0..n).map(|i| world.is_informed(i)).collect(),
        lost_changes: Vec::new(),
        control_log: ControlRecorder::new(n),
        first_pub: 0,
        published_ns: 0,
        deadline: now,
        next_tick_at: now,
        lane_error: None,
        info_dirty: Vec::new(),
        binds: Vec::new(),
        refusals_logged: Vec::new(),
        finished: false,
    };
    h.sync_world(&mut world);
    let result = h.fly(&mut world, &mut ticker, &stop, t_start, on_tick);
    // Whatever happened: stop every agent, then the files go with `_files`.
    h.stop_agents(&mut ticker);
    signal_hook::low_level::unregister(sigchld);
    result
}
