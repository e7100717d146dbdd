//! The run's configuration as the host reads it, resolved once when the run starts: what each
//! option means for the tick loop, the spawn and the report, so that no part of the host derives
//! it again from the options.
use super::*;
use crate::faults::{Kill, Restart};
use columba_model::math::Vec3;
use std::path::PathBuf;

pub(super) struct Settings {
    /// Realtime: the control period in wall time; lockstep: none.
    pub period: Option<Duration>,
    /// `lockstep` or `realtime`.
    pub mode: &'static str,
    /// The binary whose `agent` subcommand the host spawns; none: agents are started by hand.
    pub exe: Option<PathBuf>,
    /// Per agent: served over Zenoh in a mixed run.
    pub remote: Vec<bool>,
    /// The host spawns the remote agents too.
    pub spawn_remote: bool,
    /// Per agent: started by hand over iceoryx2 while the host spawns the others.
    pub external: Vec<bool>,
    /// What the host runs the Zenoh agents it spawns under.
    pub zenoh_launcher: Vec<String>,
    pub wait: Wait,
    /// Whether agents and host wake each other (everyone but pure spinners).
    pub notifies: bool,
    /// How long the host spins for answers before it blocks (none: it never blocks).
    pub spin: Option<Duration>,
    /// Pin the host and its agents as a spread plan says (lockstep, spawned, spreading placement).
    pub pins: bool,
    /// Lockstep: an agent silent this long into a tick is lost.
    pub tick_timeout: Duration,
    /// How long the host waits for every agent's hello.
    pub ready_timeout: Duration,
    pub warmup_ticks: u64,
    /// The horizon a command's altitude is checked over (`columba_model::command::climb_horizon`).
    pub climb_horizon: f64,
    pub dt_ctrl: f64,
    pub kills: Vec<Kill>,
    pub restart: Restart,
    pub misbehave: Vec<(usize, String)>,
    /// Threads of each agent's controllers.
    pub agent_threads: usize,
    pub space: RunSpace,
    /// The run's secret, which every hello must say (set once the run claimed its id).
    pub secret: columba_model::wire::Secret,
    /// The mission's target and arrival radius (the lost UAVs' outcomes).
    pub target: Vec3,
    pub r_arrive: f64,
    /// The scenario's name (the run's info).
    pub scenario: String,
}

impl Settings {
    /// `cfg` for a run of `n_agents` agents of at most `k` UAVs each.
    pub fn resolve(cfg: &HostConfig, n_agents: usize, k: usize) -> Result<Settings> {
        let p = &cfg.scenario.params;
        let period = match cfg.mode {
            Mode::Lockstep => None,
            Mode::Realtime { factor } if factor.is_finite() && factor > 0.0 => {
                Some(Duration::from_secs_f64(p.dt_ctrl / factor))
            }
            Mode::Realtime { factor } => anyhow::bail!("realtime factor {factor}: must be finite and positive"),
        };
        if cfg.agent_threads > crate::MAX_AGENT_THREADS {
            anyhow::bail!("{} agent threads: at most {}", cfg.agent_threads, crate::MAX_AGENT_THREADS);
        }
        if cfg.tick_timeout.is_zero() {
            anyhow::bail!("the tick timeout must be positive");
        }
        let exe = match &cfg.agents {
            Agents::Spawn { exe } => Some(exe.clone()),
            Agents::External => None,
        };
        let mut remote = vec![false; n_agents];
        for &a in &cfg.remote_agents {
            if a >= n_agents {
                anyhow::bail!("remote agent {a}: the run has {n_agents} agents (0-{})", n_agents.saturating_sub(1));
            }
            remote[a] = true;
        }
        let mut external = vec![false; n_agents];
        for &a in &cfg.external_agents {
            if a >= n_agents {
                anyhow::bail!("external agent {a}: the run has {n_agents} agents (0-{})", n_agents.saturating_sub(1));
            }
            if remote[a] {
                anyhow::bail!("agent {a} is both remote (Zenoh) and external (iceoryx2)");
            }
            external[a] = true;
        }
        if !cfg.external_agents.is_empty() && cfg.transport != Transport::Iceoryx2 {
            anyhow::bail!("external agents are iceoryx2 agents started by hand, not {} ones", cfg.transport.name());
        }
        if !cfg.remote_agents.is_empty() && cfg.transport != Transport::Iceoryx2 {
            anyhow::bail!("remote agents mix Zenoh into an iceoryx2 run, not into a {} one", cfg.transport.name());
        }
        Ok(Settings {
            period,
            mode: cfg.mode.name(),
            pins: cfg.placement.spreads(n_agents, k) && period.is_none() && exe.is_some(),
            exe,
            remote,
            spawn_remote: cfg.spawn_remote,
            external,
            zenoh_launcher: cfg.zenoh_launcher.clone(),
            wait: cfg.wait,
            notifies: cfg.wait.notifies(),
            spin: cfg.wait.spin_budget(),
            tick_timeout: cfg.tick_timeout,
            ready_timeout: cfg.ready_timeout,
            warmup_ticks: cfg.warmup_ticks,
            climb_horizon: columba_model::command::climb_horizon(p.t_h, p.tau_a, p.tau_b),
            dt_ctrl: p.dt_ctrl,
            kills: cfg.kills.clone(),
            restart: cfg.restart,
            misbehave: cfg.misbehave.clone(),
            agent_threads: cfg.agent_threads.max(1),
            space: cfg.space.clone(),
            secret: Default::default(),
            target: columba_model::math::v3(cfg.scenario.mission.target),
            r_arrive: cfg.scenario.mission.r_arrive,
            scenario: cfg.scenario.name.clone(),
        })
    }

    /// Whether the host spawns agent `a` (else it is started by hand, and restarted by its own
    /// supervisor).
    pub fn spawns(&self, a: usize) -> bool {
        let external = self.external.get(a).copied().unwrap_or(false);
        self.exe.is_some() && !external && (!self.remote.get(a).copied().unwrap_or(false) || self.spawn_remote)
    }
}
