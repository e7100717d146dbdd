//! The host's control loop and its supervision of agents: spawn, hello, ticks, detection of lost
//! agents on three paths (deadline, process exit, dead iceoryx2 node), loss policy, restarts,
//! command validation, fault injection, and a stop that leaves nothing behind.
use crate::faults::{ChaosProcess, RestartPolicy, reject_reason};
use crate::iox::{DoneWaiter, IoxHost, IoxLink};
use crate::latency::Latencies;
use crate::link::HostLink;
use crate::supervisor::Supervisor;
use crate::{
    AgentInfo, Agents, Faults, HostConfig, HostPhases, HostReport, Loss, Mode, Outcome, Realtime, RestartEvent,
    Transport, Wake,
};
use anyhow::{Context, Result, anyhow};
use columba_core::gate::Gate;
use columba_core::ipc::{READY_TICK, RunSpace, Svc, Wait, cleanup_dead_nodes, mono_ns};
use columba_core::wire::Command;
use columba_core::world::World;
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
    own: Vec<columba_core::wire::OwnParams>,
    /// Commands drained from one UAV's subscriber (INBOX slots, reused: no allocation per poll).
    inbox: Vec<(Command, u128)>,
    /// The CPU plan in force (empty: nothing pinned).
    plan: crate::placement::Plan,
    /// Nanoseconds spent in each phase of a tick (`HostPhases`), and the ticks counted.
    phase_ns: [u64; PHASES],
    phase_ticks: u64,
    /// Commands collected by the poll that completed each tick (`HostPhases::last_batch`).
    last_batch_sum: u64,
}

/// prepare, publish, wait, apply, step (`HostPhases`).
const PHASES: usize = 5;

pub fn run(cfg: &HostConfig, stop: Arc<AtomicBool>, mut on_tick: impl FnMut(&World)) -> Result<HostReport> {
    let t_start = Instant::now();
    let n = cfg.scenario.n_uavs();
    let k = cfg.uavs_per_agent.clamp(1, n);
    let n_agents = n.div_ceil(k);
    raise_fd_limit();
    let world = World::new(&cfg.scenario, cfg.seed, cfg.variant).map_err(|e| anyhow!("{e}"))?;
    let mut scratch = columba_core::wire::View::boxed();
    let own = (0..n)
        .map(|i| {
            world.fill_view(i, &mut scratch);
            scratch.own_params
        })
        .collect();
    // Stale resources of dead nodes of this namespace (a previous crashed run with this id).
    cleanup_dead_nodes(&cfg.space.config());
    let _files = FilesGuard(cfg.space.clone());
    let uav_agent: Vec<usize> = (0..n).map(|i| i / k).collect();
    match cfg.transport {
        Transport::Iceoryx2 => {
            let iox = IoxHost::create(&cfg.space, n, n_agents)?;
            let waitset = WaitSetBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<Svc>()?;
            let waiter = DoneWaiter::new(&waitset, &iox)?;
            let gate = match (&cfg.agents, cfg.wake) {
                (Agents::Spawn { .. }, Wake::Gate) => {
                    // About GATE_WAKE_UAVS views per FUTEX_WAKE: fewer system calls, and the first
                    // agents still start while the host publishes to the rest.
                    // The host is woken about every GATE_ANSWER_UAVS answers, to collect them
                    // while the rest still compute.
                    let step = (GATE_ANSWER_UAVS / k).max(1) as u32;
                    Some(Gate::create(&cfg.space, n_agents, (GATE_WAKE_UAVS / k).max(1), step)?)
                }
                _ => None,
            };
            let mut link = IoxLink::new(&iox, waiter, cfg.space.config(), gate)?;
            fly_over(cfg, &mut link, world, own, stop, t_start, &mut on_tick)
        }
        Transport::Uds => {
            let mut link = crate::uds::UdsHost::create(&cfg.space, n, n_agents, uav_agent)?;
            fly_over(cfg, &mut link, world, own, stop, t_start, &mut on_tick)
        }
        Transport::Inproc => {
            let mut link = crate::inproc::InprocHost::new(cfg, n, k)?;
            fly_over(cfg, &mut link, world, own, stop, t_start, &mut on_tick)
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn fly_over(
    cfg: &HostConfig,
    link: &mut dyn HostLink,
    world: World,
    own: Vec<columba_core::wire::OwnParams>,
    stop: Arc<AtomicBool>,
    t_start: Instant,
    on_tick: &mut impl FnMut(&World),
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
            let plan = crate::placement::spread(&crate::placement::allowed_cpus(), self.agents.len());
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
                    self.lose(a, "deadline");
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
        for i in 0..self.uavs.len() {
            self.poll_uav(i, tick)?;
        }
        Ok(())
    }

    /// Drains UAV `i`'s commands: hellos, this tick's answer, and everything to reject.
    fn poll_uav(&mut self, i: usize, tick: u64) -> Result<()> {
        let recv_ns = mono_ns();
        let a = self.uavs[i].agent;
        let realtime = matches!(self.cfg.mode, Mode::Realtime { .. });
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
            let publisher = *publisher;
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
                    *self.faults.rejected.entry("stray-hello".into()).or_default() += 1;
                }
                continue;
            }
            if !self.uavs[i].live {
                *self.faults.rejected.entry("not-live".into()).or_default() += 1;
                continue;
            }
            let own = self.own[i];
            let z = self.world.uav_state(i).pos[2];
            let reason = reject_reason(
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
            let late = c.tick < tick && reason == Some("wrong-tick");
            let newer = self.uavs[i].last_tick.is_none_or(|t| c.tick > t);
            match reason {
                None => {
                    agent.invalid_streak = 0;
                    agent.last_seen = Instant::now();
                    if !self.uavs[i].answered {
                        self.uavs[i].answered = true;
                        self.pending = self.pending.saturating_sub(1);
                        self.lat.record_command(self.uavs[i].sent_ns, c.recv_stamp_ns, c.send_stamp_ns, recv_ns);
                        self.last_cmd_ns = recv_ns;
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
                    let r = if late { "late" } else { r };
                    *self.faults.rejected.entry(r.into()).or_default() += 1;
                    // Garbage from the UAV's own agent counts as its answer and against it.
                    if matches!(r, "not-finite" | "out-of-limits" | "wrong-tick" | "wrong-uav" | "version") {
                        agent.invalid_streak += 1;
                        if !self.uavs[i].answered && c.tick != READY_TICK {
                            self.uavs[i].answered = true;
                            self.pending = self.pending.saturating_sub(1);
                        }
                        if agent.invalid_streak >= FAULTY_STREAK {
                            self.lose(a, "faulty");
                        }
                    }
                }
            }
        }
        self.inbox = inbox;
        Ok(())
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
    fn lose(&mut self, a: usize, path: &str) {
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
                path: path.into(),
                detection_ms,
                injected,
            });
        }
        // Make sure the process is gone (a hung or faulty agent is still running).
        if let Some(k) = self.sup.agents.iter().position(|p| p.agent == a) {
            self.sup.signal(k, libc::SIGKILL);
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
                    self.lose(a, "exit");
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
                    self.sup.signal(k, libc::SIGKILL);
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
                self.sup.signal(k, libc::SIGKILL);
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
                exit: p.exit.map_or("running".into(), describe_exit),
                cpus: p.cpus.clone(),
            })
            .chain(threads)
            .collect();
        let mut summary = self.world.summary(t_start.elapsed().as_secs_f64());
        let target = columba_core::math::v3(self.cfg.scenario.mission.target);
        for i in 0..self.uavs.len() {
            let u = &self.uavs[i];
            if u.lost_count == 0 {
                continue;
            }
            let pos = columba_core::math::v3(self.world.uav_state(i).pos);
            self.faults.outcomes.push(Outcome {
                uav: i,
                losses: u.lost_count,
                state: if u.live { "restarted".into() } else { "lost".into() },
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
            agents,
            latency: self.lat.report(),
            faults: std::mem::take(&mut self.faults),
            realtime: realtime.then(|| self.rt.clone()),
            interrupted,
        }
    }
}

fn describe_exit(e: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (e.code(), e.signal()) {
        (Some(c), _) => format!("exit {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => "unknown".into(),
    }
}

/// Raises the soft limit on open files to the hard limit: the host holds ~10 descriptors per UAV.
fn raise_fd_limit() {
    let mut rl = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit/setrlimit with a valid struct.
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut rl) == 0 && rl.rlim_cur < rl.rlim_max {
            rl.rlim_cur = rl.rlim_max;
            libc::setrlimit(libc::RLIMIT_NOFILE, &rl);
        }
    }
}
