//! `columba agent`: one agent process (usually spawned by the host; can be started by hand).
use super::{EXIT_OK, EXIT_RUNTIME, Failure};
use columba_agent::{AgentConfig, AgentExit};
use columba_transport::Wait;
use columba_transport::ipc::{RunSpace, SECRET_ENV, Secret, parse_secret, read_secret_file};
use std::time::Duration;

#[derive(clap::Args)]
pub struct Args {
    /// The run id the host printed (`columba host --agents external`).
    #[arg(long = "run")]
    pub run: String,
    /// Run the controller of this one UAV (an agent of its own, for hosts with one UAV per agent).
    #[arg(long, conflicts_with_all = ["agent", "uavs"])]
    pub uav: Option<usize>,
    /// Agent index (with --uavs).
    #[arg(long, requires = "uavs")]
    pub agent: Option<usize>,
    /// The UAVs of this agent, `FIRST-LAST` (inclusive).
    #[arg(long, requires = "agent")]
    pub uavs: Option<String>,
    /// block, spin or hybrid.
    #[arg(long, default_value = "block")]
    pub wait: String,
    /// Hybrid only: spin this long before blocking (µs).
    #[arg(long, default_value_t = 50)]
    pub spin_us: u64,
    /// Incarnation number (the host counts restarts; default: 0, or, started by hand over
    /// iceoryx2, the one the run's info says the host expects: a restarted agent just works).
    #[arg(long)]
    pub incarnation: Option<u32>,
    /// How long to wait for the host's services (s).
    #[arg(long, default_value_t = 10.0)]
    pub open_timeout_s: f64,
    /// iceoryx2 (default), uds (the socket baseline) or zenoh (a host on this or another
    /// machine, --connect); the host must use the same.
    #[arg(long, default_value = "iceoryx2")]
    pub transport: String,
    /// Zenoh only: the host's endpoint (its --listen).
    #[arg(long, value_name = "ENDPOINT", default_value = columba_transport::zenoh::DEFAULT_ENDPOINT)]
    pub connect: String,
    /// Zenoh only: a Zenoh configuration file (JSON5: TLS, access control, ...) the endpoint is
    /// added to.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<std::path::PathBuf>,
    /// The run's secret: a file holding its 32 hex digits, yours and readable by you only
    /// (default: the host hands it to the agents it spawns; an agent started by hand reads
    /// `secret` in the run's root, `/dev/shm/cb-RUN/secret`).
    #[arg(long, value_name = "FILE")]
    pub secret_file: Option<std::path::PathBuf>,
    /// Threads to run this agent's controllers on (an agent of many UAVs; the commands are the
    /// same bit for bit).
    #[arg(long, visible_alias = "agent-threads", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=columba_agent::MAX_THREADS as u64))]
    pub threads: u64,
    /// Started by the host (internal).
    #[arg(long, hide = true)]
    pub spawned: bool,
    /// Test double: misbehave on purpose (crash-at-start, hang-after-first-tick, late, nan,
    /// out-of-limits, wrong-tick, other-uav-service, ignore-sigterm).
    #[arg(long, hide = true)]
    pub misbehave: Option<String>,
}

pub fn run(a: Args) -> Result<u8, Failure> {
    let bad = |m: String| Failure::bad_input(anyhow::anyhow!(m));
    let space = RunSpace::new(&a.run).map_err(bad)?;
    let (agent, uavs) = match (a.uav, a.agent, &a.uavs) {
        (Some(i), None, None) => (i, vec![i]),
        (None, Some(ag), Some(r)) => {
            let (lo, hi) = r.split_once('-').ok_or_else(|| bad(format!("--uavs {r}: expected FIRST-LAST")))?;
            let lo: usize = lo.parse().map_err(|_| bad(format!("--uavs {r}: not a number")))?;
            let hi: usize = hi.parse().map_err(|_| bad(format!("--uavs {r}: not a number")))?;
            if hi < lo {
                return Err(bad(format!("--uavs {r}: LAST below FIRST")));
            }
            (ag, (lo..=hi).collect())
        }
        _ => return Err(bad("give --uav I, or --agent A with --uavs FIRST-LAST".into())),
    };
    let wait = match a.wait.as_str() {
        "block" => Wait::Block,
        "spin" => Wait::Spin,
        "hybrid" => Wait::Hybrid { spin_us: a.spin_us },
        w => return Err(bad(format!("--wait {w}: expected block, spin or hybrid"))),
    };
    let open_timeout = super::wait_s("--open-timeout-s", a.open_timeout_s)?;
    let misbehave = match &a.misbehave {
        Some(m) => Some(m.parse::<columba_transport::doubles::Misbehave>().map_err(bad)?),
        None => None,
    };
    let secret = match (&a.secret_file, std::env::var(SECRET_ENV)) {
        (Some(f), _) => read_secret_file(f).map_err(bad)?,
        (None, Ok(hex)) => parse_secret(&hex).ok_or_else(|| bad(format!("{SECRET_ENV}: not a run secret")))?,
        (None, Err(_)) => secret_of_root(&space, open_timeout)?,
    };
    let cfg = AgentConfig {
        misbehave,
        space,
        agent,
        uavs,
        wait,
        incarnation: a.incarnation.unwrap_or(0),
        incarnation_from_host: a.incarnation.is_none() && !a.spawned,
        open_timeout,
        watchdog: Duration::from_millis(250),
        spawned: a.spawned,
        secret,
        threads: a.threads as usize,
    };
    let result = match a.transport.as_str() {
        "iceoryx2" => columba_agent::run(&cfg),
        "uds" => columba_agent::run_uds(&cfg),
        "zenoh" => columba_agent::run_zenoh(
            &cfg,
            &columba_transport::zenoh::ZenohOpts { endpoint: a.connect.clone(), config_file: a.zenoh_config.clone() },
        ),
        t => return Err(bad(format!("--transport {t}: expected iceoryx2, uds or zenoh"))),
    };
    match result {
        Ok(AgentExit::Stopped) => Ok(EXIT_OK),
        Ok(AgentExit::HostGone) => {
            eprintln!("columba agent {}: host gone, exiting", cfg.agent);
            Ok(EXIT_RUNTIME)
        }
        Err(e) if e.is::<columba_transport::link::HelloRefused>() => {
            eprintln!("columba agent {}: {e:#}", cfg.agent);
            Ok(columba_transport::link::EXIT_HELLO_REFUSED as u8)
        }
        Err(e) if e.is::<columba_transport::link::PortsTaken>() => {
            eprintln!("columba agent {}: {e:#}", cfg.agent);
            Ok(columba_transport::link::EXIT_PORTS_TAKEN as u8)
        }
        Err(e) => Err(Failure::runtime(e)),
    }
}

/// The secret in the run's root, waiting up to `timeout` for a host to start the run.
fn secret_of_root(space: &RunSpace, timeout: Duration) -> Result<Secret, Failure> {
    let deadline = std::time::Instant::now() + timeout;
    let path = space.root.join(columba_transport::ipc::SECRET_FILE);
    loop {
        if space.claimed() && std::fs::symlink_metadata(&path).is_ok() {
            return space.read_secret().map_err(|e| Failure::runtime(anyhow::anyhow!(e)));
        }
        if std::time::Instant::now() >= deadline {
            return Err(Failure::runtime(anyhow::anyhow!(
                "no host has started run {} (no secret at {} after {timeout:?})",
                space.run_id,
                path.display()
            )));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}
