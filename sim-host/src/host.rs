//! The host's control loop and its supervision of agents: spawn, hello, ticks, detection of lost
//! agents on three paths (deadline, process exit, dead iceoryx2 node), loss policy, restarts,
//! command validation, fault injection, and a stop that leaves nothing behind.
use crate::faults::{ChaosProcess, RestartPolicy};
use crate::latency::Latencies;
use crate::shard::{AgentTick, Pass, ShardPass, UavTick, Worker};
use crate::supervisor::Supervisor;
use crate::validate::{Reject, counts_as_answer, reject};
use crate::{
    AgentEnd, AgentInfo, Agents, Faults, HostConfig, HostPhases, HostReport, Loss, LossPath, Mode, Outcome, Realtime,
    RestartEvent, Transport, UavFate, Wake,
};
use anyhow::{Context, Result, anyhow};
use columba_model::wire::Command;
use columba_model::wire::READY_TICK;
use columba_os::mono_ns;
use columba_transport::Wait;
use columba_transport::gate::Gate;
use columba_transport::iox::host::{DoneWaiter, IoxHost, IoxLink, PortSet};
use columba_transport::ipc::{RunSpace, Svc, cleanup_dead_nodes};
use columba_transport::link::{AgentConfig, HostLink};
use columba_world::World;
use iceoryx2::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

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
/// Commands kept per drain of one UAV (the subscriber buffers 2).
const INBOX: usize = 4;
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

/// Removes the run's shared-memory files when dropped (after every port and process is gone).
struct FilesGuard(RunSpace);

impl Drop for FilesGuard {
    fn drop(&mut self) {
        let _ = cleanup_dead_nodes(&self.0.config());
        self.0.remove_files();
    }
}

struct Host<'a> {
    cfg: &'a HostConfig,
    world: World,
    link: &'a mut dyn HostLink,
    sup: Supervisor,
    agents: Vec<AgentSlot>,
    uavs: Vec<UavSlot>,
    cmds: Vec<Command>,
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
    last_cmd_ns: u64,
    /// Each UAV's own parameters (type limits) for command validation.
    own: Vec<columba_model::wire::OwnParams>,
    /// Commands drained from one UAV's subscriber (INBOX slots, reused: no allocation per poll).
    inbox: Vec<(Command, u128)>,
    /// The CPU plan in force (empty: nothing pinned).
    plan: crate::placement::Plan,
    /// Nanoseconds spent in each phase of a tick (`HostPhases`), and the ticks counted.
    phase_ns: [u64; PHASES],
    phase_ticks: u64,
    /// Commands collected by the poll that completed each tick (`HostPhases::last_batch`).
    last_batch_sum: u64,
    /// A host thread per core (`shard.rs`), when the tick is sharded, and its CPU plan.
    shard: Option<Sharding<'a>>,
    sharded_plan: Option<crate::placement::Plan>,
}

/// The sharded tick's threads and per-thread state (`shard.rs`). Lane `l` of the gate is served by
/// `workers[l]`; the last lane by the main thread.
struct Sharding<'a> {
    workers: Vec<Worker>,
    /// The main thread's ports (its lane's UAVs).
    ports: &'a PortSet,
    gate: Arc<Gate>,
    /// Per lane: its agents and its UAVs.
    lane_agents: Vec<std::ops::Range<usize>>,
    lane_uavs: Vec<std::ops::Range<usize>>,
    /// The UAV ranges' starts after the first (`World::split`).
    cuts: Vec<usize>,
    agent_uavs: Vec<std::ops::Range<usize>>,
    agent_ticks: Vec<AgentTick>,
    uav_ticks: Vec<UavTick>,
    taken: Vec<Vec<u64>>,
    /// The main thread's last view of the tick out.
    published_ns: u64,
}

/// The plan of a sharded host for this run, with the first agent of each lane, or None.
fn shard_plan(cfg: &HostConfig, n_agents: usize, k: usize) -> Option<(crate::placement::Plan, Vec<usize>)> {
    let eligible = cfg.host_threads != 1
        && cfg.transport == Transport::Iceoryx2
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
    columba_os::raise_fd_limit();
    let world = World::new(&cfg.scenario, cfg.seed, cfg.variant).map_err(|e| anyhow!("{e}"))?;
    let own = (0..n).map(|i| *world.own_params(i)).collect();
    // Stale resources of dead nodes of this namespace (a previous crashed run with this id).
    cleanup_dead_nodes(&cfg.space.config());
    let _files = FilesGuard(cfg.space.clone());
    let uav_agent: Vec<usize> = (0..n).map(|i| i / k).collect();
    match cfg.transport {
        Transport::Iceoryx2 => {
            let sharded = shard_plan(cfg, n_agents, k);
            let lanes = sharded.as_ref().map_or(vec![0], |(_, l)| l.clone());
            // The main thread owns the ports of the last lane's UAVs; each worker its lane's.
            let lane_uavs: Vec<std::ops::Range<usize>> = (0..lanes.len())
                .map(|l| {
                    let end = lanes.get(l + 1).map_or(n, |&a| a * k);
                    lanes[l] * k..end
                })
                .collect();
            let iox = IoxHost::create(&cfg.space, n, n_agents, lane_uavs[lanes.len() - 1].clone())?;
            let waitset = WaitSetBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<Svc>()?;
            let waiter = DoneWaiter::new(&waitset, &iox)?;
            let gate = match (&cfg.agents, cfg.wake) {
                (Agents::Spawn { .. }, Wake::Gate) => {
                    // About GATE_WAKE_UAVS views per FUTEX_WAKE: fewer system calls, and the first
                    // agents still start while the host publishes to the rest.
                    // The host is woken about every GATE_ANSWER_UAVS answers, to collect them
                    // while the rest still compute.
                    let step = (GATE_ANSWER_UAVS / k).max(1) as u32;
                    Some(Arc::new(Gate::create_lanes(&cfg.space, n_agents, (GATE_WAKE_UAVS / k).max(1), step, &lanes)?))
                }
                _ => None,
            };
            let mut link = IoxLink::new(&iox, waiter, cfg.space.config(), gate.clone())?;
            let shard = match (sharded, gate) {
                (Some((plan, lanes)), Some(gate)) => {
                    let mut workers = Vec::new();
                    for l in 0..lanes.len() - 1 {
                        let cpu = plan.agent_cpu[lanes[l]];
                        workers.push(Worker::start(&cfg.space, lane_uavs[l].clone(), l + 1, Some(cpu))?);
                    }
                    link.lane = lanes.len() - 1;
                    let agent_uavs: Vec<_> = (0..n_agents).map(|a| a * k..((a + 1) * k).min(n)).collect();
                    Some((
                        plan,
                        Sharding {
                            workers,
                            ports: &iox.ports,
                            taken: vec![vec![0; gate.answered_words()]; lanes.len()],
                            gate,
                            lane_agents: (0..lanes.len())
                                .map(|l| lanes[l]..lanes.get(l + 1).copied().unwrap_or(n_agents))
                                .collect(),
                            cuts: lane_uavs[1..].iter().map(|r| r.start).collect(),
                            lane_uavs,
                            agent_ticks: vec![AgentTick { live: false, incarnation: 0 }; n_agents],
                            uav_ticks: (0..n).map(|i| UavTick { agent: i / k, ..Default::default() }).collect(),
                            agent_uavs,
                            published_ns: 0,
                        },
                    ))
                }
                _ => None,
            };
            fly_over(cfg, &mut link, world, own, stop, t_start, &mut on_tick, shard)
        }
        Transport::Uds => {
            let mut link = columba_transport::uds::host::UdsHost::create(&cfg.space, n, n_agents, uav_agent)?;
            fly_over(cfg, &mut link, world, own, stop, t_start, &mut on_tick, None)
        }
        Transport::Inproc => {
            let agents = inproc_agents(cfg, n, k)?;
            let mut link = columba_transport::inproc::host::InprocHost::new(agents, n, columba_agent::inproc_thread);
            fly_over(cfg, &mut link, world, own, stop, t_start, &mut on_tick, None)
        }
    }
}

/// The configurations of the in-process agents (threads) of `cfg`: `k` UAVs each.
fn inproc_agents(cfg: &HostConfig, n: usize, k: usize) -> Result<Vec<AgentConfig>> {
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
                open_timeout: Duration::from_secs(10),
                watchdog: Duration::from_millis(250),
                misbehave,
                spawned: true,
            })
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn fly_over<'a>(
    cfg: &'a HostConfig,
    link: &'a mut dyn HostLink,
    world: World,
    own: Vec<columba_model::wire::OwnParams>,
    stop: Arc<AtomicBool>,
    t_start: Instant,
    on_tick: &mut impl FnMut(&World),
    shard: Option<(crate::placement::Plan, Sharding<'a>)>,
) -> Result<HostReport> {
    let n = cfg.scenario.n_uavs();
    let k = cfg.uavs_per_agent.clamp(1, n);
    let n_agents = n.div_ceil(k);
    let reaped = Arc::new(AtomicBool::new(false));
    let sigchld = signal_hook::flag::register(signal_hook::consts::SIGCHLD, reaped.clone())?;
    let now = Instant::now();
    let mut h = Host {
        cfg,
        world,
        link,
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
        cmds: vec![Command::zeroed(); n],
        faults: Faults::default(),
        lat: Latencies::default(),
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
        inbox: vec![(Command::zeroed(), 0); INBOX],
        plan: crate::placement::Plan::default(),
        phase_ns: [0; PHASES],
        last_batch_sum: 0,
        phase_ticks: 0,
        sharded_plan: shard.as_ref().map(|(p, _)| p.clone()),
        shard: shard.map(|(_, s)| s),
    };
    let result = h.fly(&stop, t_start, on_tick);
    // Whatever happened: stop every agent, then the files go with `_files`.
    h.stop_agents();
    signal_hook::low_level::unregister(sigchld);
    result
}

impl Host<'_> {
    fn spawn(&mut self, a: usize) -> Result<()> {
        let Agents::Spawn { exe } = &self.cfg.agents else { return Ok(()) };
        let started = Instant::now();
        if !self.link.processes() {
            // In-process agents are threads the transport starts.
            self.link.start_agent(a, self.agents[a].incarnation)?;
            let slot = &mut self.agents[a];
            slot.pid = std::process::id();
            slot.started = started;
            slot.status = Status::Starting;
            slot.hello_missing = slot.uavs.len();
            slot.killed_at = None;
            slot.invalid_streak = 0;
            slot.last_seen = Instant::now();
            return Ok(());
        }
        let slot = &self.agents[a];
        let r = slot.uavs.clone();
        let mut args = vec![
            "agent".to_string(),
            "--run".into(),
            self.cfg.space.run_id.clone(),
            "--agent".into(),
            a.to_string(),
            "--uavs".into(),
            format!("{}-{}", r.start, r.end - 1),
            "--wait".into(),
            self.cfg.wait.name().into(),
            "--incarnation".into(),
            slot.incarnation.to_string(),
            "--transport".into(),
            self.link.name().into(),
            "--spawned".into(),
        ];
        if let Wait::Hybrid { spin_us } = self.cfg.wait {
            args.extend(["--spin-us".into(), spin_us.to_string()]);
        }
        for (ma, kind) in &self.cfg.misbehave {
            if *ma == a {
                args.extend(["--misbehave".into(), kind.clone()]);
            }
        }
        let placement = self.plan.agent_cpu.get(a).map(|&c| crate::placement::ChildPlacement::new(c));
        let pid = self
            .sup
            .spawn(exe, &args, a, r, slot.incarnation, placement)
            .with_context(|| format!("spawning agent {a} ({})", exe.display()))?;
        let slot = &mut self.agents[a];
        slot.pid = pid;
        slot.started = started;
        slot.status = Status::Starting;
        slot.hello_missing = slot.uavs.len();
        slot.killed_at = None;
        slot.invalid_streak = 0;
        slot.last_seen = Instant::now();
        Ok(())
    }

    fn fly(&mut self, stop: &AtomicBool, t_start: Instant, on_tick: &mut impl FnMut(&World)) -> Result<HostReport> {
        // Lockstep with spawned agent processes: pin as planned (the guard unpins at the end).
        let k = self.agents.iter().map(|a| a.uavs.len()).max().unwrap_or(1);
        let _pin = if self.cfg.placement.spreads(self.agents.len(), k)
            && self.cfg.mode == Mode::Lockstep
            && matches!(self.cfg.agents, Agents::Spawn { .. })
            && self.link.processes()
        {
            // A sharded host planned its cores before it started its threads.
            let plan = self
                .sharded_plan
                .clone()
                .unwrap_or_else(|| crate::placement::spread(&crate::placement::allowed_cpus(), self.agents.len()));
            match plan.host_cpu.map(crate::placement::HostPin::pin) {
                Some(Ok(g)) => {
                    self.plan = plan;
                    Some(g)
                }
                // Not allowed to pin (or one core): run unpinned.
                _ => None,
            }
        } else {
            None
        };
        for a in 0..self.agents.len() {
            // Spawning hundreds of agents on a busy machine takes seconds: stay interruptible.
            if stop.load(Ordering::Relaxed) {
                anyhow::bail!("interrupted while starting agents");
            }
            self.spawn(a)?;
        }
        // Every agent's hello (or its loss) before tick 0.
        let ready_deadline = Instant::now() + self.cfg.ready_timeout;
        while self.agents.iter().any(|a| matches!(a.status, Status::Starting | Status::Restarting(_))) {
            if stop.load(Ordering::Relaxed) {
                anyhow::bail!("interrupted while waiting for agents");
            }
            if Instant::now() >= ready_deadline {
                let missing: Vec<usize> =
                    (0..self.agents.len()).filter(|&a| self.agents[a].status != Status::Live).take(10).collect();
                anyhow::bail!("agents {missing:?} not ready after {:?}", self.cfg.ready_timeout);
            }
            self.link.wait(Duration::from_millis(10), &mut self.woken)?;
            self.poll_all(u64::MAX)?;
            self.supervise()?;
        }
        if self.agents.iter().all(|a| a.status == Status::Lost) {
            anyhow::bail!("no agent came up");
        }

        let dt_ctrl = self.cfg.scenario.params.dt_ctrl;
        let period = match self.cfg.mode {
            Mode::Lockstep => None,
            Mode::Realtime { factor } => Some(Duration::from_secs_f64(dt_ctrl / factor)),
        };
        let mut loop_start = Instant::now();
        let mut next_tick_at = loop_start;
        let mut interrupted = false;
        let own_buffers = self.link.own_view_buffers();
        while self.world.outcome().is_none() {
            if stop.load(Ordering::Relaxed) {
                interrupted = true;
                break;
            }
            let tick = self.world.tick();
            if tick == self.cfg.warmup_ticks && tick > 0 {
                loop_start = Instant::now();
                self.lat = Latencies::default();
                self.phase_ns = [0; PHASES];
                self.phase_ticks = 0;
                self.last_batch_sum = 0;
            }
            let mut phase = [0u64; PHASES + 1];
            phase[0] = mono_ns();
            self.inject_faults();
            // The snapshot now; each UAV's neighbourhood just before its view goes out, so the
            // first agents compute while the host still prepares the others.
            self.world.prepare_snapshot();
            let first_pub = mono_ns();
            phase[1] = first_pub;
            self.last_cmd_ns = first_pub;
            self.pending = 0;
            if self.shard.is_some() {
                let deadline = Instant::now() + self.cfg.tick_timeout;
                self.sharded_tick(tick, deadline)?;
                phase[2] = self.shard.as_ref().map_or(first_pub, |s| s.published_ns);
                phase[3] = mono_ns();
                self.finish_tick(tick, None, first_pub, &mut phase, on_tick);
                continue;
            }
            if self.cfg.wait.notifies() {
                let live = self.agents.iter().filter(|a| a.status == Status::Live).count();
                self.link.begin_tick(tick, live as u32);
            }
            // Agent by agent: its UAVs' neighbourhoods and views, then its wake-up, so the first agents
            // compute while the host still works for the others.
            let mut since_look = 0;
            for a in 0..self.agents.len() {
                for i in self.agents[a].uavs.clone() {
                    // Every UAV, published or not: the dynamics checks read every UAV's lists.
                    self.world.prepare_uav(i);
                    self.uavs[i].answered = false;
                    self.uavs[i].viewed = self.uavs[i].live;
                    if !self.uavs[i].live {
                        continue;
                    }
                    self.pending += 1;
                    let stamp = mono_ns();
                    self.uavs[i].sent_ns = stamp;
                    let inc = self.agents[a].incarnation;
                    let world = &self.world;
                    self.link.publish(i, &mut |v| {
                        if own_buffers {
                            world.fill_own_view(i, v);
                        } else {
                            world.fill_view(i, v);
                        }
                        v.send_stamp_ns = stamp;
                        v.incarnation = inc;
                    })?;
                }
                if self.cfg.wait.notifies() && self.agents[a].status == Status::Live {
                    self.link.wake(a)?;
                }
                // Every GATE_WAKE_UAVS views, the answers already in (agents woken first are done
                // before the last views are out): fewer left to collect after the last answer.
                since_look += self.agents[a].uavs.len();
                if since_look >= GATE_WAKE_UAVS {
                    since_look = 0;
                    self.collect_early(tick)?;
                }
            }
            self.link.flush_wakes();
            phase[2] = mono_ns();
            let deadline = match period {
                None => Instant::now() + self.cfg.tick_timeout,
                Some(p) => {
                    next_tick_at += p;
                    next_tick_at
                }
            };
            let spin_until = self.cfg.wait.spin_budget().map(|b| Instant::now() + b);
            loop {
                if self.pending == 0 && period.is_none() {
                    break;
                }
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                if spin_until.is_none_or(|t| now < t) || !self.cfg.wait.notifies() {
                    for i in 0..self.uavs.len() {
                        if !self.uavs[i].answered && self.link.has_command(i) {
                            self.poll_uav(i, tick)?;
                        }
                    }
                    std::thread::yield_now();
                } else {
                    let left = deadline - now;
                    let timeout = if self.pending == 0 { left } else { left.min(Duration::from_millis(20)) };
                    self.link.wait(timeout, &mut self.woken)?;
                    let before = self.pending;
                    self.poll_woken(tick)?;
                    if self.pending == 0 {
                        self.last_batch_sum += before as u64;
                    }
                }
                self.supervise()?;
            }
            phase[3] = mono_ns();
            self.finish_tick(tick, period, first_pub, &mut phase, on_tick);
            if let Some(p) = period
                && Instant::now() > next_tick_at + p / 2
            {
                self.rt.overruns += 1;
            }
        }
        let loop_s = loop_start.elapsed().as_secs_f64();
        self.stop_agents();
        Ok(self.report(t_start, loop_s, period.is_some(), interrupted))
    }

    /// The end of a tick: losses past the deadline, the tick latency, apply, step, phases.
    fn finish_tick(
        &mut self,
        tick: u64,
        period: Option<Duration>,
        first_pub: u64,
        phase: &mut [u64; PHASES + 1],
        on_tick: &mut impl FnMut(&World),
    ) {
        // Lockstep: silent past the deadline = lost. Realtime: silent for two periods = lost.
        for a in 0..self.agents.len() {
            if self.agents[a].status != Status::Live {
                continue;
            }
            let silent = self.agents[a].uavs.clone().any(|i| {
                let u = &self.uavs[i];
                u.live
                    && u.viewed
                    && !u.answered
                    && match period {
                        None => true,
                        Some(_) => {
                            let last = u.last_tick.map_or(u.since_tick, |t| t.max(u.since_tick));
                            tick.saturating_sub(last) >= REALTIME_MISSED_PERIODS
                        }
                    }
            });
            if silent {
                self.lose(a, LossPath::Deadline);
            }
        }
        self.lat.tick.record_ns(self.last_cmd_ns.saturating_sub(first_pub));
        for i in 0..self.uavs.len() {
            if !self.uavs[i].live {
                continue;
            }
            if period.is_some() {
                if !self.uavs[i].answered {
                    self.rt.deadline_misses += 1;
                }
                let Some(t) = self.uavs[i].last_tick else { continue };
                let age = tick.saturating_sub(t);
                self.age_sum += age;
                self.age_count += 1;
                self.rt.command_age_max_ticks = self.rt.command_age_max_ticks.max(age);
            }
            if self.uavs[i].last_tick.is_some() {
                self.world.apply_command(i, &self.cmds[i]);
            }
        }
        phase[4] = mono_ns();
        self.world.step();
        on_tick(&self.world);
        phase[5] = mono_ns();
        for (k, ns) in self.phase_ns.iter_mut().enumerate() {
            *ns += phase[k + 1].saturating_sub(phase[k]);
        }
        self.phase_ticks += 1;
    }

    /// A sharded tick (`shard.rs`): every host thread publishes to and collects from its agents;
    /// then this thread takes what they collected, supervises, and has them collect again until
    /// every live UAV answered or the deadline passed.
    fn sharded_tick(&mut self, tick: u64, deadline: Instant) -> Result<()> {
        self.pending = 0;
        for i in 0..self.uavs.len() {
            let u = &mut self.uavs[i];
            u.answered = false;
            u.viewed = u.live;
            self.pending += u.live as usize;
        }
        self.sync_shards();
        self.run_lanes(Pass::Publish, tick, deadline)?;
        loop {
            self.take_collected(tick);
            self.supervise()?;
            if self.pending == 0 || Instant::now() >= deadline {
                return Ok(());
            }
            self.sync_shards();
            self.run_lanes(Pass::Collect, tick, deadline)?;
        }
    }

    /// What the host threads must know of agents and UAVs for their next pass.
    fn sync_shards(&mut self) {
        let Some(sh) = self.shard.as_mut() else { return };
        for (a, t) in sh.agent_ticks.iter_mut().enumerate() {
            *t = AgentTick { live: self.agents[a].status == Status::Live, incarnation: self.agents[a].incarnation };
        }
        for (i, t) in sh.uav_ticks.iter_mut().enumerate() {
            let u = &self.uavs[i];
            t.live = u.live;
            t.publisher = u.publisher;
            t.answered = u.answered;
            t.z = self.world.uav_state(i).pos[2];
            t.tail = self.world.is_informed(i);
        }
    }

    /// One pass of every host thread over its lane, the main thread's own on this thread.
    fn run_lanes(&mut self, pass: Pass, tick: u64, deadline: Instant) -> Result<()> {
        let sh = self.shard.as_mut().expect("a sharded host");
        let (frozen, lists) = if pass == Pass::Publish {
            let (f, l) = self.world.split(&sh.cuts);
            (Some(f), l.into_iter().map(Some).collect())
        } else {
            (None, (0..sh.lane_uavs.len()).map(|_| None).collect::<Vec<_>>())
        };
        let mut passes = Vec::with_capacity(sh.lane_uavs.len());
        let mut rest = &mut sh.uav_ticks[..];
        for ((l, lists), taken) in lists.into_iter().enumerate().zip(sh.taken.iter_mut()) {
            let (uavs, r) = std::mem::take(&mut rest).split_at_mut(sh.lane_uavs[l].len());
            rest = r;
            let agents = sh.lane_agents[l].clone();
            passes.push(ShardPass {
                pass,
                tick,
                deadline,
                frozen: frozen.as_ref(),
                lists,
                first_agent: agents.start,
                agents: &sh.agent_ticks[agents.clone()],
                agent_uavs: &sh.agent_uavs[agents],
                first_uav: sh.lane_uavs[l].start,
                uavs,
                own: &self.own,
                t_h: self.cfg.scenario.params.t_h,
                interrupt: &self.reaped,
                gate: &sh.gate,
                lane: l,
                taken,
                published_ns: 0,
                error: None,
            });
        }
        run_lanes(&mut sh.workers, &mut passes, sh.ports)?;
        if let Some(p) = passes.last()
            && pass == Pass::Publish
        {
            sh.published_ns = p.published_ns;
        }
        for p in &mut passes {
            if let Some(e) = p.error.take() {
                return Err(e.context(format!("host thread of lane {}", p.lane)));
            }
        }
        Ok(())
    }

    /// Takes every command the host threads collected, UAV by UAV, in the order they came.
    fn take_collected(&mut self, tick: u64) {
        for i in 0..self.uavs.len() {
            let Some(sh) = self.shard.as_mut() else { return };
            let t = &mut sh.uav_ticks[i];
            if t.n_inbox == 0 {
                continue;
            }
            let n = std::mem::take(&mut t.n_inbox);
            let inbox = std::mem::take(&mut t.inbox);
            if t.viewed {
                self.uavs[i].sent_ns = t.sent_ns;
            }
            for (c, publisher, recv_ns) in &inbox[..n] {
                self.take_command(i, tick, c, *publisher, *recv_ns);
            }
            if let Some(sh) = self.shard.as_mut() {
                sh.uav_ticks[i].inbox = inbox;
            }
        }
    }

    /// Polls the UAVs of the agents in `self.woken` (those not yet answered, if the link says so).
    fn poll_woken(&mut self, tick: u64) -> Result<()> {
        let woken = std::mem::take(&mut self.woken);
        let all = !self.link.poll_unanswered_only();
        for &a in &woken {
            for i in self.agents[a].uavs.clone() {
                if all || !self.uavs[i].answered {
                    self.poll_uav(i, tick)?;
                }
            }
        }
        self.woken = woken;
        Ok(())
    }

    /// Polls the agents the link says answered already, without waiting.
    fn collect_early(&mut self, tick: u64) -> Result<()> {
        self.link.answered_early(&mut self.woken);
        self.poll_woken(tick)
    }

    /// Drains every UAV (hello phase).
    fn poll_all(&mut self, tick: u64) -> Result<()> {
        if self.shard.is_some() {
            self.sync_shards();
            self.run_lanes(Pass::Drain, tick, Instant::now())?;
            self.take_collected(tick);
            return Ok(());
        }
        for i in 0..self.uavs.len() {
            self.poll_uav(i, tick)?;
        }
        Ok(())
    }

    /// Drains UAV `i`'s commands: hellos, this tick's answer, and everything to reject.
    fn poll_uav(&mut self, i: usize, tick: u64) -> Result<()> {
        let recv_ns = mono_ns();
        let mut inbox = std::mem::take(&mut self.inbox);
        // An uninformed UAV's state tail is zero the whole run and not kept (World::apply_command):
        // its 1,280 bytes are not copied out of shared memory either.
        let tail = self.world.is_informed(i);
        let mut n = 0;
        self.link.drain(i, &mut |c, p| {
            // The subscriber buffers at most 2; keep the newest few.
            if n == INBOX {
                inbox.rotate_left(1);
                n -= 1;
            }
            inbox[n].0.copy_from(c, tail);
            inbox[n].1 = p;
            n += 1;
        })?;
        // By reference: a command is 1.5 kB.
        for (c, publisher) in &inbox[..n] {
            self.take_command(i, tick, c, *publisher, recv_ns);
        }
        self.inbox = inbox;
        Ok(())
    }

    /// Takes one command for UAV `i` received at `recv_ns`: a hello, this tick's answer, or
    /// something to reject.
    fn take_command(&mut self, i: usize, tick: u64, c: &Command, publisher: u128, recv_ns: u64) {
        let a = self.uavs[i].agent;
        let realtime = matches!(self.cfg.mode, Mode::Realtime { .. });
        let tail = self.world.is_informed(i);
        let agent = &mut self.agents[a];
        if c.tick == READY_TICK {
            if c.incarnation == agent.incarnation && c.uav as usize == i && agent.status == Status::Starting {
                self.uavs[i].publisher = Some(publisher);
                agent.hello_missing = agent.hello_missing.saturating_sub(1);
                agent.last_seen = Instant::now();
                if agent.hello_missing == 0 {
                    self.agent_ready(a);
                }
            } else {
                self.faults.count_rejected(Reject::StrayHello);
            }
            return;
        }
        if !self.uavs[i].live {
            self.faults.count_rejected(Reject::NotLive);
            return;
        }
        let own = self.own[i];
        let z = self.world.uav_state(i).pos[2];
        let reason = reject(
            c,
            i,
            tick,
            agent.incarnation,
            publisher,
            self.uavs[i].publisher,
            &own,
            z,
            self.cfg.scenario.params.t_h,
        );
        let late = c.tick < tick && reason == Some(Reject::WrongTick);
        let newer = self.uavs[i].last_tick.is_none_or(|t| c.tick > t);
        match reason {
            None => {
                agent.invalid_streak = 0;
                agent.last_seen = Instant::now();
                if !self.uavs[i].answered {
                    self.uavs[i].answered = true;
                    self.pending = self.pending.saturating_sub(1);
                    self.lat.record_command(self.uavs[i].sent_ns, c.recv_stamp_ns, c.send_stamp_ns, recv_ns);
                    self.last_cmd_ns = self.last_cmd_ns.max(recv_ns);
                }
                self.uavs[i].last_tick = Some(c.tick);
                self.cmds[i].copy_from(c, tail);
            }
            Some(_) if late && realtime && newer && c.incarnation == agent.incarnation => {
                // Realtime: a late command applies at the next tick.
                agent.last_seen = Instant::now();
                self.uavs[i].last_tick = Some(c.tick);
                self.cmds[i].copy_from(c, tail);
            }
            Some(r) => {
                self.faults.count_rejected(if late { Reject::Late } else { r });
                if !self.uavs[i].answered && counts_as_answer(c, reason, tick) {
                    self.uavs[i].answered = true;
                    self.pending = self.pending.saturating_sub(1);
                }
                // Garbage from the UAV's own agent counts against it.
                if !late && r.is_garbage() {
                    agent.invalid_streak += 1;
                    if agent.invalid_streak >= FAULTY_STREAK {
                        self.lose(a, LossPath::Faulty);
                    }
                }
            }
        }
    }

    fn agent_ready(&mut self, a: usize) {
        let agent = &mut self.agents[a];
        let restarted = agent.incarnation > 0;
        agent.status = Status::Live;
        let tick = self.world.tick();
        for i in agent.uavs.clone() {
            self.uavs[i].live = true;
            self.uavs[i].since_tick = tick;
            self.world.set_lost(i, false);
        }
        if restarted {
            self.faults.restarts.push(RestartEvent {
                agent: a,
                uavs: self.agents[a].uavs.clone().collect(),
                incarnation: self.agents[a].incarnation,
                t_s: self.world.time(),
            });
        }
    }

    /// The agent is lost: its UAVs follow the loss policy; restart it if the policy says so.
    fn lose(&mut self, a: usize, path: LossPath) {
        let now = Instant::now();
        let agent = &mut self.agents[a];
        if matches!(agent.status, Status::Lost | Status::Restarting(_)) {
            return;
        }
        let injected = agent.killed_at.is_some();
        let since = agent.killed_at.unwrap_or(agent.last_seen);
        let detection_ms = now.duration_since(since).as_secs_f64() * 1e3;
        let exited_ok = self.sup.agents.iter().any(|p| p.agent == a && p.exit.is_some_and(|e| e.success()));
        for i in agent.uavs.clone() {
            let u = &mut self.uavs[i];
            if u.live && !u.answered {
                self.pending = self.pending.saturating_sub(1);
            }
            u.live = false;
            u.publisher = None;
            u.lost_count += 1;
            self.world.set_lost(i, true);
            self.faults.losses.push(Loss {
                uav: i,
                agent: a,
                incarnation: agent.incarnation,
                t_s: self.world.time(),
                path,
                detection_ms,
                injected,
            });
        }
        // Make sure the process is gone (a hung or faulty agent is still running).
        if let Some(k) = self.sup.agents.iter().position(|p| p.agent == a) {
            self.sup.signal(k, columba_os::SIGKILL);
        }
        self.link.kill(a);
        let r = self.cfg.restart;
        let allowed = match r.policy {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => !exited_ok,
            RestartPolicy::Always => true,
        };
        let spawned = matches!(self.cfg.agents, Agents::Spawn { .. });
        agent.status = if allowed && spawned && agent.restarts < r.max_restarts {
            let backoff = r.backoff.saturating_mul(1 << agent.restarts.min(16));
            Status::Restarting(now + backoff.min(Duration::from_secs(10)))
        } else {
            Status::Lost
        };
    }

    /// Reaps exited agents, checks iceoryx2 for dead nodes, and restarts agents that are due.
    fn supervise(&mut self) -> Result<()> {
        if self.reaped.swap(false, Ordering::Relaxed) {
            for k in self.sup.reap() {
                let a = self.sup.agents[k].agent;
                if matches!(self.agents[a].status, Status::Live | Status::Starting) {
                    self.lose(a, LossPath::Exit);
                }
            }
        }
        if self.last_node_check.elapsed() >= self.node_check_every {
            let t0 = Instant::now();
            let mut dead = Vec::new();
            self.link.dead_agents(&mut dead);
            let any = !dead.is_empty();
            let path = self.link.dead_path();
            for (a, seen_at) in dead {
                // Seen before the current incarnation started: that was the one before.
                if a < self.agents.len()
                    && seen_at >= self.agents[a].started
                    && matches!(self.agents[a].status, Status::Live | Status::Starting)
                {
                    self.lose(a, path);
                }
            }
            if any {
                // Free the dead nodes' ports so a restarted agent can open them again.
                self.link.cleanup_dead();
            }
            self.last_node_check = Instant::now();
            self.node_check_every = NODE_CHECK.max(t0.elapsed() * NODE_CHECK_DUTY);
        }
        let now = Instant::now();
        for a in 0..self.agents.len() {
            if let Status::Restarting(at) = self.agents[a].status
                && now >= at
            {
                // The old process must be gone and its stale ports freed before the new one opens them.
                if let Some(k) = self.sup.agents.iter().position(|p| p.agent == a) {
                    self.sup.signal(k, columba_os::SIGKILL);
                    self.sup.wait_exit(k);
                }
                self.link.cleanup_dead();
                self.agents[a].incarnation += 1;
                self.agents[a].restarts += 1;
                self.spawn(a)?;
            }
        }
        Ok(())
    }

    fn inject_faults(&mut self) {
        let t = self.world.time();
        for (k, kill) in self.cfg.kills.iter().enumerate() {
            if !self.kills_done[k] && t + 1e-9 >= kill.t && kill.uav < self.uavs.len() {
                self.kills_done[k] = true;
                let a = self.uavs[kill.uav].agent;
                self.kill_agent(a);
            }
        }
        let dt = self.cfg.scenario.params.dt_ctrl;
        let live: Vec<usize> = (0..self.agents.len()).filter(|&a| self.agents[a].status == Status::Live).collect();
        if let Some(c) = self.chaos.as_mut()
            && let Some(pick) = c.draw(dt, live.len())
        {
            self.kill_agent(live[pick]);
        }
    }

    fn kill_agent(&mut self, a: usize) {
        let killed = match self.sup.agents.iter().position(|p| p.agent == a && p.running()) {
            Some(k) => {
                self.sup.signal(k, columba_os::SIGKILL);
                true
            }
            // In-process agents: the transport ends the thread.
            None => self.link.kill(a),
        };
        if killed {
            self.agents[a].killed_at = Some(Instant::now());
            self.faults.injected_kills += 1;
        }
    }

    /// A stop view to every live UAV, then SIGTERM / SIGKILL for whatever is left.
    fn stop_agents(&mut self) {
        if let Some(sh) = &mut self.shard {
            // Each host thread publishes the stop views of its UAVs.
            for w in &mut sh.workers {
                let mut job = |ports: &PortSet| {
                    for i in ports.uavs() {
                        let _ = ports.publish(i, &mut |v| {
                            v.uav = i as u32;
                            v.tick = columba_model::wire::STOP_TICK;
                        });
                    }
                };
                let _ = w.alongside(&mut job, || ());
            }
        }
        self.link.stop_all(self.uavs.len(), self.agents.len());
        self.sup.stop_all(Duration::from_secs(2));
    }

    fn report(&mut self, t_start: Instant, loop_s: f64, realtime: bool, interrupted: bool) -> HostReport {
        let threads: Vec<AgentInfo> = (0..self.agents.len())
            .filter(|_| !self.link.processes())
            .map(|a| AgentInfo {
                agent: a,
                pid: std::process::id(),
                uavs: self.agents[a].uavs.clone().collect(),
                incarnation: self.agents[a].incarnation,
                exit: self.link.exit_of(a),
                cpus: Vec::new(),
            })
            .collect();
        let agents = self
            .sup
            .agents
            .iter()
            .map(|p| AgentInfo {
                agent: p.agent,
                pid: p.pid,
                uavs: p.uavs.clone().collect(),
                incarnation: p.incarnation,
                exit: p.exit.map_or(AgentEnd::Running, AgentEnd::of),
                cpus: p.cpus.clone(),
            })
            .chain(threads)
            .collect();
        let mut summary = self.world.summary(t_start.elapsed().as_secs_f64());
        let target = columba_model::math::v3(self.cfg.scenario.mission.target);
        for i in 0..self.uavs.len() {
            let u = &self.uavs[i];
            if u.lost_count == 0 {
                continue;
            }
            let pos = columba_model::math::v3(self.world.uav_state(i).pos);
            self.faults.outcomes.push(Outcome {
                uav: i,
                losses: u.lost_count,
                state: if u.live { UavFate::Restarted } else { UavFate::Lost },
                final_incarnation: self.agents[u.agent].incarnation,
                within_arrival: (pos - target).norm() < self.cfg.scenario.mission.r_arrive,
            });
        }
        if !self.faults.losses.is_empty() {
            summary.clean = false;
        }
        if self.age_count > 0 {
            self.rt.command_age_mean_ticks = self.age_sum as f64 / self.age_count as f64;
        }
        let per_tick = |k: usize| self.phase_ns[k] as f64 / self.phase_ticks.max(1) as f64 / 1e3;
        let host_phases = HostPhases {
            ticks: self.phase_ticks,
            prepare_us: per_tick(0),
            publish_us: per_tick(1),
            wait_us: per_tick(2),
            apply_us: per_tick(3),
            step_us: per_tick(4),
            last_batch: self.last_batch_sum as f64 / self.phase_ticks.max(1) as f64,
        };
        HostReport {
            host_phases,
            ticks_per_s: summary.ticks.saturating_sub(self.cfg.warmup_ticks) as f64 / loop_s.max(1e-9),
            summary,
            run_id: self.cfg.space.run_id.clone(),
            mode: self.cfg.mode.name().into(),
            transport: self.link.name().into(),
            wake: self.link.wake_name().into(),
            wait: self.cfg.wait.name().into(),
            placement: if self.plan.host_cpu.is_some() { "spread" } else { "none" }.into(),
            host_cpu: self.plan.host_cpu,
            host_threads: self.shard.as_ref().map_or(1, |s| s.workers.len() + 1),
            agents,
            latency: self.lat.report(),
            faults: std::mem::take(&mut self.faults),
            realtime: realtime.then(|| self.rt.clone()),
            interrupted,
        }
    }
}

/// Runs `passes[k]` on `workers[k]` and the last pass on this thread, all at once.
fn run_lanes(workers: &mut [Worker], passes: &mut [ShardPass], ports: &PortSet) -> Result<()> {
    match (workers.split_first_mut(), passes.split_first_mut()) {
        (Some((w, ws)), Some((p, ps))) => {
            let mut job = |ports: &PortSet| p.run(ports);
            w.alongside(&mut job, || run_lanes(ws, ps, ports))?
        }
        (None, Some((p, _))) => {
            p.run(ports);
            Ok(())
        }
        _ => Ok(()),
    }
}
