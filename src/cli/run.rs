//! `columba run` and `columba host`: a host and its agents over iceoryx2 shared memory.
use super::{ControllerArg, EXIT_INCOMPLETE, EXIT_OK, Failure, ScenarioArgs};
use columba_host::{Agents, HostConfig, HostReport, Mode};
use columba_record::{Finish, ScenarioRecord};
use columba_transport::Wait;
use columba_transport::ipc::RunSpace;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The shortest control period of a realtime run (s).
const MIN_PERIOD_S: f64 = 1e-3;

#[derive(Clone, Copy, Debug, clap::ValueEnum, PartialEq)]
pub enum ModeArg {
    Lockstep,
    Realtime,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum, PartialEq)]
pub enum WakeArg {
    Gate,
    Events,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum, PartialEq)]
pub enum WaitArg {
    Block,
    Spin,
    Hybrid,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum, PartialEq)]
pub enum TransportArg {
    /// iceoryx2 zero-copy shared memory.
    Iceoryx2,
    /// Unix domain sockets with bincode frames (the copy-through-the-kernel baseline).
    Uds,
    /// Agents as threads with crossbeam channels (the no-process-boundary lower bound).
    Inproc,
    /// Eclipse Zenoh: the host listens (--listen), agents connect, on this or other machines.
    Zenoh,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum, PartialEq)]
pub enum PlacementArg {
    Spread,
    None,
    Auto,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum, PartialEq)]
pub enum AgentsArg {
    /// The host spawns one agent process per UAV (or per k UAVs).
    Spawn,
    /// Wait for agents started by hand: `columba agent --run RUN-ID --uav I`.
    External,
}

#[derive(clap::Args, Clone, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Seed of the start states (default: the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Number of UAVs (resizes the last group of the scenario's swarm).
    #[arg(short = 'n', long = "uavs")]
    pub n: Option<usize>,
    /// The controller every agent runs.
    #[arg(long, value_enum, default_value = "pigeon")]
    pub controller: ControllerArg,
    /// lockstep: every tick waits for every agent (deterministic); realtime: the host ticks at wall rate.
    #[arg(long, value_enum, default_value = "lockstep")]
    pub mode: ModeArg,
    /// Realtime only: simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    pub realtime_factor: f64,
    /// How views and commands travel between host and agents.
    #[arg(long, value_enum, default_value = "iceoryx2")]
    pub transport: TransportArg,
    /// How host and agents wait: block (WaitSet), spin (busy poll), hybrid (spin, then block).
    #[arg(long, value_enum, default_value = "block")]
    pub wait: WaitArg,
    /// iceoryx2, blocking or hybrid waits: wake agents and host through the futex tick gate, a
    /// sealed shared memory block handed to the agents the host spawns (gate), or through
    /// iceoryx2 event services (events). Agents started by hand always use events.
    #[arg(long, value_enum, default_value = "gate")]
    pub wake: WakeArg,
    /// Lockstep with spawned agents: spread pins the host to a core and the agents, in blocks,
    /// to the others and last to the host's (SCHED_BATCH, so they do not preempt the host);
    /// none leaves placement to the kernel; auto spreads runs of at least 20 agents of at most
    /// 4 UAVs each (where spreading paid, BENCHMARKS.md). The cores are those the host may use
    /// (see taskset).
    #[arg(long, value_enum, default_value = "auto")]
    pub placement: PlacementArg,
    /// Lockstep, blocking, spread over the cores: at most this many host threads, one per core,
    /// each preparing, publishing to and collecting from the agents pinned to its core (0: one
    /// per core; 1: a single host thread).
    #[arg(long, default_value_t = 0)]
    pub host_threads: usize,
    /// Hybrid only: how long to spin before blocking (µs).
    #[arg(long, default_value_t = 50)]
    pub spin_us: u64,
    /// UAV controllers per agent process.
    #[arg(long, default_value_t = 1)]
    pub uavs_per_agent: usize,
    /// Zenoh only: the endpoint the host's session listens on (`tcp/ADDR:PORT`; for agents on
    /// other machines an address they reach, e.g. `tcp/0.0.0.0:7447`).
    #[arg(long, value_name = "ENDPOINT", default_value = columba_transport::zenoh::DEFAULT_ENDPOINT)]
    pub listen: String,
    /// Zenoh only: a Zenoh configuration file (JSON5: TLS, access control, ...) the endpoint is
    /// added to; the agents the host spawns get it too.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// iceoryx2 runs: these agents (`5-9`, `0,3,8-11`) are served over Zenoh (--listen,
    /// --zenoh-config) and started by hand on their machines; the others over shared memory.
    #[arg(long, value_name = "AGENTS")]
    pub remote_agents: Option<String>,
    /// With --remote-agents: the host spawns the remote agents too, on this machine, connected
    /// over its Zenoh endpoint (a mixed run on one machine).
    #[arg(long)]
    pub spawn_remote: bool,
    /// iceoryx2 runs: these agents (`0`, `0,3,8-11`) are started by hand on this machine, in any
    /// language (docs/python.md); the host spawns the others. The run wakes over events then.
    #[arg(long, value_name = "AGENTS")]
    pub external_agents: Option<String>,
    /// Threads each spawned agent runs its controllers on (agents of many UAVs; the commands are
    /// the same bit for bit).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=columba_host::MAX_AGENT_THREADS as u64))]
    pub agent_threads: u64,
    /// Write trajectory.csv and summary.json (the --json object) into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the result as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// The summary also lists every agent: transport, process, UAVs, incarnation, how it ended,
    /// and its own compute and round-trip latency.
    #[arg(long)]
    pub per_agent: bool,
    /// Record the run to an MCAP file (open it in Foxglove; `columba inspect`, `columba replay`).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Serve the run live to Foxglove over WebSocket while it flies (open `ws://ADDR` in
    /// Foxglove); ADDR defaults to 127.0.0.1:8765, port 0 takes any free port (printed).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = columba_record::live::DEFAULT_ADDR)]
    pub live: Option<std::net::SocketAddr>,
    /// Run id (namespace of the shared memory); default: generated.
    #[arg(long)]
    pub run_id: Option<String>,
    /// Lockstep: an agent silent for this long in a tick is lost (ms).
    #[arg(long, default_value_t = 2000)]
    pub tick_timeout_ms: u64,
    /// How long to wait for every agent's hello (s; default 10 + 0.05 per agent, 600 for external agents).
    #[arg(long)]
    pub ready_timeout_s: Option<f64>,
    /// SIGKILL the agent of UAV at simulated time T (s); repeatable: `--kill 3@20`.
    #[arg(long = "kill", value_name = "UAV@T")]
    pub kills: Vec<String>,
    /// Kill random live agents as a seeded Poisson process: `rate=R,seed=S,max=M` (R per simulated s).
    #[arg(long)]
    pub chaos: Option<String>,
    /// Restart lost agents: never, on-failure, always.
    #[arg(long, value_enum, default_value = "never")]
    pub restart: RestartArg,
    /// At most this many restarts per agent.
    #[arg(long, default_value_t = 3)]
    pub max_restarts: u32,
    /// Delay before a restart (ms), doubled at each further restart of the same agent.
    #[arg(long, default_value_t = 100)]
    pub restart_backoff_ms: u64,
    /// Test double: start agent A misbehaving (`A:KIND`; see `columba agent --misbehave`).
    #[arg(long, hide = true, value_name = "A:KIND")]
    pub misbehave: Vec<String>,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum, PartialEq)]
pub enum RestartArg {
    Never,
    OnFailure,
    Always,
}

#[derive(clap::Args)]
pub struct HostArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// Who starts the agents.
    #[arg(long, value_enum, default_value = "spawn")]
    pub agents: AgentsArg,
}

pub fn run(a: RunArgs) -> Result<u8, Failure> {
    host(HostArgs { run: a, agents: AgentsArg::Spawn })
}

pub fn host(h: HostArgs) -> Result<u8, Failure> {
    let a = h.run;
    let bad = |m: String| Failure::bad_input(anyhow::anyhow!(m));
    let mut scn = a.scenario.load()?;
    if let Some(n) = a.n {
        scn.set_n_uavs(n).map_err(Failure::bad_input)?;
    }
    let n = scn.n_uavs();
    if a.uavs_per_agent == 0 {
        return Err(bad("--uavs-per-agent must be at least 1".into()));
    }
    if !(a.realtime_factor.is_finite() && a.realtime_factor > 0.0) {
        return Err(bad("--realtime-factor must be a positive number".into()));
    }
    // Faster than a control period of MIN_PERIOD_S, no agent process can answer in time.
    let most = scn.params.dt_ctrl / MIN_PERIOD_S;
    if a.realtime_factor > most {
        return Err(bad(format!(
            "--realtime-factor {}: at most {most} (a control period of {} ms at dt_ctrl = {} s)",
            a.realtime_factor,
            MIN_PERIOD_S * 1e3,
            scn.params.dt_ctrl
        )));
    }
    if a.tick_timeout_ms == 0 || a.tick_timeout_ms as f64 > super::MAX_WAIT_S * 1e3 {
        return Err(bad(format!("--tick-timeout-ms {}: must be positive and at most a day", a.tick_timeout_ms)));
    }
    let space = match &a.run_id {
        Some(id) => RunSpace::new(id).map_err(bad)?,
        None => RunSpace::generate(),
    };
    let n_agents = n.div_ceil(a.uavs_per_agent.min(n));
    let by_hand = h.agents == AgentsArg::External
        || (a.remote_agents.is_some() && !a.spawn_remote)
        || a.external_agents.is_some();
    let ready_default = if by_hand { 600.0 } else { 10.0 + 0.05 * n_agents as f64 };
    let ready = super::wait_s("--ready-timeout-s", a.ready_timeout_s.unwrap_or(ready_default))?;
    let mut kills = Vec::new();
    for k in &a.kills {
        let kill: columba_host::Kill = k.parse().map_err(bad)?;
        if kill.uav >= n {
            return Err(bad(format!("--kill {k}: UAV {} out of range (the swarm has {n})", kill.uav)));
        }
        if kill.t > scn.mission.t_max {
            return Err(bad(format!(
                "--kill {k}: {} s is after the run ends (t_max = {} s)",
                kill.t, scn.mission.t_max
            )));
        }
        kills.push(kill);
    }
    let chaos = match &a.chaos {
        Some(c) => Some(c.parse::<columba_host::Chaos>().map_err(bad)?),
        None => None,
    };
    let transport = match a.transport {
        TransportArg::Iceoryx2 => columba_host::Transport::Iceoryx2,
        TransportArg::Uds => columba_host::Transport::Uds,
        TransportArg::Inproc => columba_host::Transport::Inproc,
        TransportArg::Zenoh => columba_host::Transport::Zenoh,
    };
    let remote_agents = match &a.remote_agents {
        Some(r) => agent_list(r, n_agents).map_err(|e| bad(format!("--remote-agents {r}: {e}")))?,
        None => Vec::new(),
    };
    if !remote_agents.is_empty() && transport != columba_host::Transport::Iceoryx2 {
        return Err(bad("--remote-agents mixes Zenoh agents into an iceoryx2 run (--transport iceoryx2)".into()));
    }
    let external_agents = match &a.external_agents {
        Some(r) => agent_list(r, n_agents).map_err(|e| bad(format!("--external-agents {r}: {e}")))?,
        None => Vec::new(),
    };
    if !external_agents.is_empty() && transport != columba_host::Transport::Iceoryx2 {
        return Err(bad("--external-agents are started by hand over iceoryx2 (--transport iceoryx2)".into()));
    }
    if let Some(a) = external_agents.iter().find(|a| remote_agents.contains(a)) {
        return Err(bad(format!("agent {a} is in both --remote-agents and --external-agents")));
    }
    if a.spawn_remote && remote_agents.is_empty() {
        return Err(bad("--spawn-remote needs --remote-agents".into()));
    }
    let zenoh_used = transport == columba_host::Transport::Zenoh || !remote_agents.is_empty();
    if !zenoh_used && (a.zenoh_config.is_some() || a.listen != columba_transport::zenoh::DEFAULT_ENDPOINT) {
        return Err(bad("--listen and --zenoh-config are for --transport zenoh or --remote-agents".into()));
    }
    if transport == columba_host::Transport::Inproc && h.agents == AgentsArg::External {
        return Err(bad("--transport inproc runs agents as threads of the host: no external agents".into()));
    }
    if h.agents == AgentsArg::External && (!kills.is_empty() || chaos.is_some()) {
        return Err(bad("--kill and --chaos need agents spawned by the host".into()));
    }
    let k = a.uavs_per_agent.min(n);
    for kill in &kills {
        if external_agents.contains(&(kill.uav / k)) {
            return Err(bad(format!(
                "--kill {}@{}: UAV {} is flown by external agent {}, which the host did not spawn",
                kill.uav,
                kill.t,
                kill.uav,
                kill.uav / k
            )));
        }
        if !a.spawn_remote && remote_agents.contains(&(kill.uav / k)) {
            return Err(bad(format!(
                "--kill {}@{}: UAV {} is flown by remote agent {}, which the host did not spawn",
                kill.uav,
                kill.t,
                kill.uav,
                kill.uav / k
            )));
        }
    }
    let mut misbehave = Vec::new();
    for m in &a.misbehave {
        let (ag, kind) = m.split_once(':').ok_or_else(|| bad(format!("--misbehave {m}: expected AGENT:KIND")))?;
        let ag: usize = ag.parse().map_err(|_| bad(format!("--misbehave {m}: bad agent index")))?;
        kind.parse::<columba_transport::doubles::Misbehave>().map_err(bad)?;
        misbehave.push((ag, kind.to_string()));
    }
    let restart = columba_host::Restart {
        policy: match a.restart {
            RestartArg::Never => columba_host::RestartPolicy::Never,
            RestartArg::OnFailure => columba_host::RestartPolicy::OnFailure,
            RestartArg::Always => columba_host::RestartPolicy::Always,
        },
        max_restarts: a.max_restarts,
        backoff: Duration::from_millis(a.restart_backoff_ms),
    };
    let exe = std::env::current_exe().map_err(Failure::runtime)?;
    let cfg = HostConfig {
        transport,
        wake: match a.wake {
            WakeArg::Gate => columba_host::Wake::Gate,
            WakeArg::Events => columba_host::Wake::Events,
        },
        kills,
        chaos,
        restart,
        misbehave,
        seed: a.seed.unwrap_or(scn.seed),
        scenario: scn,
        variant: a.controller.variant(),
        mode: match a.mode {
            ModeArg::Lockstep => Mode::Lockstep,
            ModeArg::Realtime => Mode::Realtime { factor: a.realtime_factor },
        },
        wait: match a.wait {
            WaitArg::Block => Wait::Block,
            WaitArg::Spin => Wait::Spin,
            WaitArg::Hybrid => Wait::Hybrid { spin_us: a.spin_us },
        },
        uavs_per_agent: a.uavs_per_agent.min(n),
        agents: match h.agents {
            AgentsArg::Spawn => Agents::Spawn { exe },
            AgentsArg::External => Agents::External,
        },
        space: space.clone(),
        tick_timeout: Duration::from_millis(a.tick_timeout_ms),
        ready_timeout: ready,
        warmup_ticks: 0,
        placement: match a.placement {
            PlacementArg::Spread => columba_host::placement::PlacementPolicy::Spread,
            PlacementArg::None => columba_host::placement::PlacementPolicy::None,
            PlacementArg::Auto => columba_host::placement::PlacementPolicy::Auto,
        },
        host_threads: a.host_threads,
        agent_threads: a.agent_threads as usize,
        zenoh: columba_transport::zenoh::ZenohOpts { endpoint: a.listen.clone(), config_file: a.zenoh_config.clone() },
        remote_agents,
        spawn_remote: a.spawn_remote,
        zenoh_launcher: Vec::new(),
        external_agents,
    };
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).map_err(|e| bad(format!("--out {}: {e}", dir.display())))?;
    }
    let remote_by_hand = !cfg.remote_agents.is_empty() && !cfg.spawn_remote && cfg.agents != Agents::External;
    if remote_by_hand {
        let k = cfg.uavs_per_agent;
        eprintln!(
            "columba host: run id {} waiting for remote agents {} over Zenoh on {}, e.g.",
            space.run_id,
            a.remote_agents.as_deref().unwrap_or_default(),
            cfg.zenoh.endpoint
        );
        let first = cfg.remote_agents[0];
        let last_uav = ((first + 1) * k).min(n) - 1;
        eprintln!(
            "  columba agent --transport zenoh --connect {} --run {} --agent {first} --uavs {}-{last_uav} [--secret-file F]",
            cfg.zenoh.endpoint,
            space.run_id,
            first * k
        );
        eprintln!(
            "  (the run's secret is in {}; an agent on another machine needs a copy, --secret-file)",
            space.root.join(columba_transport::ipc::SECRET_FILE).display()
        );
    }
    if !cfg.external_agents.is_empty() && cfg.agents != Agents::External {
        let k = cfg.uavs_per_agent;
        let first = cfg.external_agents[0];
        let (lo, hi) = (first * k, ((first + 1) * k).min(n) - 1);
        eprintln!(
            "columba host: run id {} waiting for external agents {} over iceoryx2, e.g.",
            space.run_id,
            a.external_agents.as_deref().unwrap_or_default()
        );
        eprintln!("  columba agent --run {} --agent {first} --uavs {lo}-{hi}", space.run_id);
        eprintln!("  python -m columba_agent.demo --run {} --uavs {lo}-{hi}   (docs/python.md)", space.run_id);
    }
    if cfg.agents == Agents::External {
        eprintln!("columba host: run id {} waiting for {n_agents} agents, e.g.", space.run_id);
        if cfg.transport == columba_host::Transport::Zenoh {
            eprintln!(
                "  columba agent --transport zenoh --connect {} --run {} --uav 0 [--secret-file F]",
                cfg.zenoh.endpoint, space.run_id
            );
            eprintln!(
                "  (the run's secret is in {}; an agent on another machine needs a copy, --secret-file)",
                space.root.join(columba_transport::ipc::SECRET_FILE).display()
            );
        } else if cfg.uavs_per_agent > 1 {
            let last = cfg.uavs_per_agent.min(n) - 1;
            eprintln!("  columba agent --run {} --agent 0 --uavs 0-{last}", space.run_id);
        } else {
            eprintln!("  columba agent --run {} --uav 0", space.run_id);
        }
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).map_err(Failure::runtime)?;
    }
    let rules = a.scenario.rules.rules().name();
    let mut meta = ScenarioRecord::new(&cfg.scenario, cfg.seed, cfg.variant, rules, cfg.mode.name());
    meta.run_id = Some(space.run_id.clone());
    let recorder = super::recorder(a.record.as_deref(), a.live, &cfg.scenario, meta)?;
    let mut sinks = super::TickSinks::new(&cfg.scenario, a.json, a.out.as_deref(), recorder)?;
    let report = match columba_host::run(&cfg, stop.clone(), |w| sinks.on_tick(w)) {
        Ok(r) => r,
        Err(e) => {
            // Stopped before the first tick (a signal while agents start): the recording still
            // ends with a summary that says so, and the exit is 130.
            let interrupted = stop.load(Ordering::Relaxed);
            let end = serde_json::json!({ "interrupted": interrupted, "error": super::one_clause_each(&e) });
            let failed = sinks.close(|| Ok(Finish { summary: end, ..Default::default() }));
            let code = if interrupted { super::EXIT_INTERRUPTED } else { super::EXIT_RUNTIME };
            if let Some(f) = failed {
                eprintln!("columba: error: {}", super::one_clause_each(&f.error));
            }
            return Err(Failure { code, error: e });
        }
    };
    let value = serde_json::to_value(&report).map_err(Failure::runtime)?;
    let dt = cfg.scenario.params.dt_ctrl;
    let mut failed = sinks.close(|| {
        let mut end = Finish::from_report(value.clone());
        end.control = columba_record::ControlEvent::all(&report.control_log, dt);
        Ok(end)
    });
    if let Some(dir) = &a.out {
        let written = serde_json::to_string_pretty(&report)
            .map_err(anyhow::Error::new)
            .and_then(|pretty| Ok(std::fs::write(dir.join("summary.json"), pretty + "\n")?));
        if let Err(e) = written {
            failed.get_or_insert(Failure::runtime(e.context(format!("--out {}", dir.display()))));
        }
    }
    if a.json {
        println!("{}", serde_json::to_string(&report).map_err(Failure::runtime)?);
    } else {
        print_human(&report);
        if a.per_agent {
            print_agents(&report);
        }
    }
    if let Some(f) = failed {
        return Err(f);
    }
    if report.interrupted {
        return Ok(super::EXIT_INTERRUPTED);
    }
    let faulty = !report.faults.losses.is_empty() || report.faults.rejected.values().any(|&v| v > 0);
    Ok(if report.summary.clean && !faulty { EXIT_OK } else { EXIT_INCOMPLETE })
}

/// One line per agent (`--per-agent`).
fn print_agents(r: &HostReport) {
    println!(
        "  {:>5} {:<9} {:>8} {:>11} {:>4} {:<12} {:>11} {:>11} {:>11} {:>11}",
        "agent", "transport", "pid", "uavs", "inc", "exit", "comp p50", "comp p99", "rtt p50", "rtt p99"
    );
    for a in &r.agents {
        let uavs = match (a.uavs.first(), a.uavs.last()) {
            (Some(f), Some(l)) if f != l => format!("{f}-{l}"),
            (Some(f), _) => f.to_string(),
            _ => "-".into(),
        };
        let l = &a.latency;
        println!(
            "  {:>5} {:<9} {:>8} {:>11} {:>4} {:<12} {:>8.1} µs {:>8.1} µs {:>8.1} µs {:>8.1} µs",
            a.agent,
            a.transport,
            a.pid.map_or("-".into(), |p| p.to_string()),
            uavs,
            a.incarnation,
            a.exit.to_string(),
            l.compute.p50_us,
            l.compute.p99_us,
            l.round_trip.p50_us,
            l.round_trip.p99_us
        );
    }
}

fn print_human(r: &HostReport) {
    super::sim::print_human(&r.summary);
    println!(
        "  {} agents over {} ({} mode, {} waits, woken by {}), {:.0} ticks/s",
        r.agents.len(),
        r.transport,
        r.mode,
        r.wait,
        r.wake,
        r.ticks_per_s
    );
    let l = &r.latency;
    for (name, p) in [
        ("downlink", l.downlink),
        ("compute", l.compute),
        ("uplink", l.uplink),
        ("round trip", l.round_trip),
        ("tick", l.tick),
    ] {
        println!(
            "  {name:<10} p50 {:>8.1} µs  p99 {:>8.1} µs  p99.9 {:>8.1} µs  max {:>8.1} µs",
            p.p50_us, p.p99_us, p.p999_us, p.max_us
        );
    }
    // A mixed run: each transport's agents apart.
    let mut transports: Vec<&str> = r.agents.iter().map(|a| a.transport.as_str()).collect();
    transports.sort_unstable();
    transports.dedup();
    if transports.len() > 1 {
        for t in transports {
            let of: Vec<&columba_host::AgentInfo> = r.agents.iter().filter(|a| a.transport == t).collect();
            let mut p50: Vec<f64> = of.iter().map(|a| a.latency.round_trip.p50_us).collect();
            p50.sort_by(f64::total_cmp);
            let p99 = of.iter().map(|a| a.latency.round_trip.p99_us).fold(0.0, f64::max);
            println!(
                "  {t:<10} {} agents, round trip p50 {:.1} µs (median of theirs), p99 {:.1} µs (worst of theirs)",
                of.len(),
                p50[p50.len() / 2],
                p99
            );
        }
    }
    let h = &r.host_phases;
    println!(
        "  host tick  prepare {:.1} µs, publish {:.1} µs, wait {:.1} µs, apply {:.1} µs, step {:.1} µs (means); \
         {:.1} commands left after the last answer",
        h.prepare_us, h.publish_us, h.wait_us, h.apply_us, h.step_us, h.last_batch
    );
    if let Some(rt) = &r.realtime {
        println!(
            "  realtime: {} deadline misses, command age mean {:.2} max {} ticks, {} overruns",
            rt.deadline_misses, rt.command_age_mean_ticks, rt.command_age_max_ticks, rt.overruns
        );
    }
    for l in &r.faults.losses {
        println!("  lost UAV {} at t = {:.1} s ({}, detected in {:.0} ms)", l.uav, l.t_s, l.path, l.detection_ms);
    }
    for (why, n) in &r.faults.rejected {
        println!("  rejected {n} commands: {why}");
    }
    if r.interrupted {
        println!("  interrupted");
    }
}

/// The agents of a list such as `5-9` or `0,3,8-11`, each below `n_agents`, sorted, once each.
fn agent_list(s: &str, n_agents: usize) -> Result<Vec<usize>, String> {
    let mut out = Vec::new();
    for part in s.split(',') {
        let part = part.trim();
        let num = |t: &str| t.trim().parse::<usize>().map_err(|_| format!("{t:?} is not an agent index"));
        let (lo, hi) = match part.split_once('-') {
            Some((lo, hi)) => (num(lo)?, num(hi)?),
            None => (num(part)?, num(part)?),
        };
        if hi < lo {
            return Err(format!("{part}: LAST below FIRST"));
        }
        if hi >= n_agents {
            return Err(format!("agent {hi} out of range (the run has {n_agents} agents, 0-{})", n_agents - 1));
        }
        out.extend(lo..=hi);
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::agent_list;

    #[test]
    fn agent_lists_take_ranges_and_single_agents_and_refuse_the_rest() {
        assert_eq!(agent_list("5-9", 10).unwrap(), vec![5, 6, 7, 8, 9]);
        assert_eq!(agent_list("8-9, 0,3,3", 10).unwrap(), vec![0, 3, 8, 9]);
        assert!(agent_list("5-10", 10).unwrap_err().contains("out of range"));
        assert!(agent_list("9-5", 10).unwrap_err().contains("LAST below FIRST"));
        assert!(agent_list("a", 10).is_err() && agent_list("", 10).is_err() && agent_list("1-", 10).is_err());
    }
}
