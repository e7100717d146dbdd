//! The host process (`columba host`, and the engine of `columba run`): owns world time, the UAV
//! dynamics, the obstacles, the communication model and the record of the run, and supervises
//! the agent processes that run the controllers. Views go out and commands come back through
//! iceoryx2 shared memory.
pub mod iox;
pub mod latency;
pub mod supervisor;

use anyhow::{Context, Result, anyhow, bail};
use columba_core::Scenario;
use columba_core::ipc::{READY_TICK, RunSpace, STOP_TICK, Wait, cleanup_dead_nodes, mono_ns};
use columba_core::wire::{Command, View};
use columba_core::world::{Summary, Variant, World};
use iox::{DoneWaiter, IoxHost};
use latency::{Latencies, LatencyReport};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use supervisor::Supervisor;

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
    pub uavs_per_agent: usize,
    pub agents: Agents,
    pub space: RunSpace,
    /// Lockstep: an agent that has not answered a tick within this is lost.
    pub tick_timeout: Duration,
    /// How long to wait for every agent's hello.
    pub ready_timeout: Duration,
    /// Ticks excluded from `ticks_per_s` and the latency histograms (benchmarks).
    pub warmup_ticks: u64,
}

/// One agent as reported in the result.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct AgentInfo {
    pub agent: usize,
    pub pid: u32,
    pub uavs: Vec<usize>,
    pub incarnation: u32,
}

/// A UAV whose agent was lost.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Loss {
    pub uav: usize,
    pub t_s: f64,
    /// `deadline`, `exit` or `node-dead`.
    pub path: String,
    pub detection_ms: f64,
}

#[derive(Debug, Clone, Serialize, PartialEq, Default)]
pub struct Faults {
    pub losses: Vec<Loss>,
    /// Rejected commands by reason.
    pub rejected: std::collections::BTreeMap<String, u64>,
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
    pub wait: String,
    pub agents: Vec<AgentInfo>,
    pub latency: LatencyReport,
    pub ticks_per_s: f64,
    pub faults: Faults,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub realtime: Option<Realtime>,
    /// Set when the run was interrupted (SIGINT/SIGTERM).
    pub interrupted: bool,
}

/// Removes the run's shared-memory files when dropped (after every port and process is gone).
struct FilesGuard(RunSpace);

impl Drop for FilesGuard {
    fn drop(&mut self) {
        let _ = cleanup_dead_nodes(&self.0.config());
        self.0.remove_files();
    }
}

/// Per-UAV bookkeeping of the control loop.
#[derive(Clone, Copy)]
struct UavSlot {
    agent: usize,
    live: bool,
    /// Tick of the last command applied.
    last_tick: u64,
    /// Host stamp of this tick's view.
    sent_ns: u64,
    /// Whether this tick's command arrived.
    answered: bool,
}

/// Runs the host to the end of the scenario; `on_tick` sees the world after every tick.
// The loop indexes several per-UAV arrays in step; index loops read clearer than zips here.
#[allow(clippy::needless_range_loop)]
pub fn run(cfg: &HostConfig, stop: Arc<AtomicBool>, mut on_tick: impl FnMut(&World)) -> Result<HostReport> {
    let t_start = Instant::now();
    let n = cfg.scenario.n_uavs();
    let k = cfg.uavs_per_agent.clamp(1, n);
    let n_agents = n.div_ceil(k);
    let agent_uavs = |a: usize| a * k..((a + 1) * k).min(n);
    raise_fd_limit();
    let mut world = World::new(&cfg.scenario, cfg.seed, cfg.variant).map_err(|e| anyhow!("{e}"))?;

    // Stale resources of dead nodes of this namespace (a previous crashed run with this id).
    cleanup_dead_nodes(&cfg.space.config());
    let _files = FilesGuard(cfg.space.clone());
    let mut sup = Supervisor::default();
    let iox = IoxHost::create(&cfg.space, n, n_agents)?;
    let waitset = iceoryx2::prelude::WaitSetBuilder::new()
        .signal_handling_mode(iceoryx2::prelude::SignalHandlingMode::Disabled)
        .create::<columba_core::ipc::Svc>()?;
    let waiter = DoneWaiter::new(&waitset, &iox)?;

    let reaped = Arc::new(AtomicBool::new(false));
    let _sigchld = signal_hook::flag::register(signal_hook::consts::SIGCHLD, reaped.clone());

    if let Agents::Spawn { exe } = &cfg.agents {
        for a in 0..n_agents {
            let r = agent_uavs(a);
            let args = vec![
                "agent".to_string(),
                "--run".into(),
                cfg.space.run_id.clone(),
                "--agent".into(),
                a.to_string(),
                "--uavs".into(),
                format!("{}-{}", r.start, r.end - 1),
                "--wait".into(),
                cfg.wait.name().into(),
                "--spin-us".into(),
                match cfg.wait {
                    Wait::Hybrid { spin_us } => spin_us.to_string(),
                    _ => "0".into(),
                },
                "--incarnation".into(),
                "0".into(),
                "--spawned".into(),
            ];
            sup.spawn(exe, &args, a, r, 0).with_context(|| format!("spawning agent {a} ({})", exe.display()))?;
        }
    }

    // Hello from every UAV.
    let mut ready = vec![false; n];
    let mut n_ready = 0;
    let ready_deadline = Instant::now() + cfg.ready_timeout;
    let mut woken = Vec::new();
    while n_ready < n {
        if stop.load(Ordering::Relaxed) {
            bail!("interrupted while waiting for agents");
        }
        if Instant::now() >= ready_deadline {
            let missing: Vec<usize> = (0..n).filter(|&i| !ready[i]).take(10).collect();
            bail!("agents not ready after {:?}: UAVs {missing:?}…", cfg.ready_timeout);
        }
        if let Some(&k) = sup.reap().first() {
            let a = &sup.agents[k];
            bail!("agent {} (pid {}) exited before it was ready: {:?}", a.agent, a.pid, a.exit);
        }
        waiter.wait(Duration::from_millis(20), &mut woken)?;
        for i in 0..n {
            if !ready[i] {
                iox.drain(i, |c| {
                    if c.tick == READY_TICK && c.uav as usize == i && !ready[i] {
                        ready[i] = true;
                        n_ready += 1;
                    }
                })?;
            }
        }
    }

    let mut slots: Vec<UavSlot> =
        (0..n).map(|i| UavSlot { agent: i / k, live: true, last_tick: 0, sent_ns: 0, answered: false }).collect();
    let mut cmds: Vec<Command> = vec![Command::zeroed(); n];
    let mut lat = Latencies::default();
    let mut faults = Faults::default();
    let mut rt = Realtime::default();
    let mut age_sum = 0u64;
    let mut age_count = 0u64;
    let mut interrupted = false;
    let dt_ctrl = cfg.scenario.params.dt_ctrl;
    let period = match cfg.mode {
        Mode::Lockstep => None,
        Mode::Realtime { factor } => Some(Duration::from_secs_f64(dt_ctrl / factor)),
    };
    let mut loop_start = Instant::now();
    let mut next_tick_at = loop_start;
    let mut woke_agents = vec![false; n_agents];

    while world.outcome().is_none() {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let tick = world.tick();
        if tick == cfg.warmup_ticks && tick > 0 {
            loop_start = Instant::now();
            lat = Latencies::default();
        }
        world.prepare_tick();
        let first_pub = mono_ns();
        for i in 0..n {
            if !slots[i].live {
                continue;
            }
            let stamp = mono_ns();
            slots[i].sent_ns = stamp;
            slots[i].answered = false;
            iox.publish(i, |v| {
                world.fill_view(i, v);
                v.send_stamp_ns = stamp;
                v.incarnation = sup.agents.get(slots[i].agent).map_or(0, |a| a.incarnation);
            })?;
        }
        if cfg.wait.notifies() {
            for (a, w) in woke_agents.iter_mut().enumerate() {
                *w = false;
                if agent_uavs(a).any(|i| slots[i].live) {
                    iox.wake(a)?;
                }
            }
        }
        let mut pending = slots.iter().filter(|s| s.live).count();
        let deadline = match period {
            None => Instant::now() + cfg.tick_timeout,
            Some(p) => {
                next_tick_at += p;
                next_tick_at
            }
        };
        let spin_budget = cfg.wait.spin_budget();
        let spin_until = spin_budget.map(|b| Instant::now() + b);
        let mut last_cmd_ns = first_pub;
        let mut collect = |i: usize,
                           slots: &mut [UavSlot],
                           pending: &mut usize,
                           cmds: &mut [Command],
                           faults: &mut Faults|
         -> Result<()> {
            let recv_ns = mono_ns();
            let slot = &mut slots[i];
            iox.drain(i, |c| {
                if let Some(reason) = reject_reason(c, i, tick, slot.last_tick, period.is_some()) {
                    *faults.rejected.entry(reason.to_string()).or_default() += 1;
                    return;
                }
                if c.tick == tick && !slot.answered {
                    slot.answered = true;
                    *pending -= 1;
                    lat.record_command(slot.sent_ns, c.recv_stamp_ns, c.send_stamp_ns, recv_ns);
                    last_cmd_ns = recv_ns;
                }
                slot.last_tick = c.tick;
                cmds[i] = *c;
            })?;
            Ok(())
        };
        // Collect this tick's commands (lockstep: all of them; realtime: until the period ends).
        loop {
            if pending == 0 && period.is_none() {
                break;
            }
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            let spinning = spin_until.is_none_or(|t| now < t);
            if spinning || !cfg.wait.notifies() {
                for i in 0..n {
                    if slots[i].live && !slots[i].answered && iox.has_command(i) {
                        collect(i, &mut slots, &mut pending, &mut cmds, &mut faults)?;
                    }
                }
                if pending > 0 || period.is_some() {
                    std::thread::yield_now();
                }
            } else {
                let timeout =
                    if pending == 0 { deadline - now } else { (deadline - now).min(Duration::from_millis(50)) };
                waiter.wait(timeout, &mut woken)?;
                for &a in &woken {
                    woke_agents[a] = true;
                    for i in agent_uavs(a) {
                        if slots[i].live {
                            collect(i, &mut slots, &mut pending, &mut cmds, &mut faults)?;
                        }
                    }
                }
            }
            if reaped.swap(false, Ordering::Relaxed) {
                handle_exits(&mut sup, &mut slots, &mut world, &mut faults, &mut pending, agent_uavs);
            }
        }
        if pending > 0 && period.is_none() {
            // Lockstep deadline passed: the silent agents are lost.
            for i in 0..n {
                if slots[i].live && !slots[i].answered {
                    mark_lost(&mut slots, &mut world, &mut faults, i, "deadline", cfg.tick_timeout.as_secs_f64() * 1e3);
                }
            }
            for (kk, a) in sup.agents.iter().enumerate() {
                if agent_uavs(a.agent).all(|i| !slots[i].live) && a.running() {
                    sup.signal(kk, libc::SIGKILL);
                }
            }
        }
        lat.tick.record_ns(last_cmd_ns.saturating_sub(first_pub));
        for i in 0..n {
            if !slots[i].live {
                continue;
            }
            if period.is_some() {
                let age = tick.saturating_sub(cmds[i].tick);
                if !slots[i].answered {
                    rt.deadline_misses += 1;
                }
                age_sum += age;
                age_count += 1;
                rt.command_age_max_ticks = rt.command_age_max_ticks.max(age);
                if cmds[i].version == 0 {
                    continue; // nothing received yet: the start setpoints hold
                }
            }
            world.apply_command(i, &cmds[i]);
        }
        world.step();
        on_tick(&world);
        if let Some(p) = period
            && Instant::now() > next_tick_at + p / 2
        {
            rt.overruns += 1;
        }
    }
    let loop_s = loop_start.elapsed().as_secs_f64();

    // Stop: a STOP view to every agent, then SIGTERM/SIGKILL whatever is left.
    for (i, s) in slots.iter().enumerate() {
        if s.live {
            let _ = iox.publish(i, |v| {
                v.uav = i as u32;
                v.tick = STOP_TICK;
            });
        }
    }
    for a in 0..n_agents {
        let _ = iox.wake(a);
    }
    sup.stop_all(Duration::from_secs(2));
    let agents = sup
        .agents
        .iter()
        .map(|a| AgentInfo { agent: a.agent, pid: a.pid, uavs: a.uavs.clone().collect(), incarnation: a.incarnation })
        .collect();
    let mut summary = world.summary(t_start.elapsed().as_secs_f64());
    if !faults.losses.is_empty() {
        summary.clean = false;
    }
    if age_count > 0 {
        rt.command_age_mean_ticks = age_sum as f64 / age_count as f64;
    }
    Ok(HostReport {
        ticks_per_s: summary.ticks.saturating_sub(cfg.warmup_ticks) as f64 / loop_s.max(1e-9),
        summary,
        run_id: cfg.space.run_id.clone(),
        mode: cfg.mode.name().into(),
        transport: "iceoryx2".into(),
        wait: cfg.wait.name().into(),
        agents,
        latency: lat.report(),
        faults,
        realtime: period.map(|_| rt),
        interrupted,
    })
}

/// Why a command is refused, if it is.
fn reject_reason(c: &Command, uav: usize, tick: u64, last_tick: u64, realtime: bool) -> Option<&'static str> {
    if c.version != columba_core::wire::WIRE_VERSION {
        return Some("version");
    }
    if c.uav as usize != uav {
        return Some("wrong-uav");
    }
    if c.tick == READY_TICK {
        return Some("late-hello");
    }
    let stale = if realtime { c.tick > tick || (c.tick <= last_tick && last_tick > 0) } else { c.tick != tick };
    if stale {
        return Some("wrong-tick");
    }
    let finite = [c.v_c, c.psi_c, c.h_c, c.u[0], c.u[1], c.u[2]].iter().all(|v| v.is_finite());
    if !finite {
        return Some("not-finite");
    }
    None
}

fn mark_lost(slots: &mut [UavSlot], world: &mut World, faults: &mut Faults, i: usize, path: &str, detection_ms: f64) {
    if !slots[i].live {
        return;
    }
    slots[i].live = false;
    world.set_lost(i, true);
    faults.losses.push(Loss { uav: i, t_s: world.time(), path: path.into(), detection_ms });
}

fn handle_exits(
    sup: &mut Supervisor,
    slots: &mut [UavSlot],
    world: &mut World,
    faults: &mut Faults,
    pending: &mut usize,
    agent_uavs: impl Fn(usize) -> std::ops::Range<usize>,
) {
    for k in sup.reap() {
        let a = sup.agents[k].agent;
        for i in agent_uavs(a) {
            if slots[i].live {
                if !slots[i].answered {
                    *pending -= 1;
                }
                mark_lost(slots, world, faults, i, "exit", 0.0);
            }
        }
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

/// A view that only carries the tick (for tests of other transports).
pub fn stop_view(uav: usize) -> View {
    let mut v = View::zeroed();
    v.uav = uav as u32;
    v.tick = STOP_TICK;
    v
}
