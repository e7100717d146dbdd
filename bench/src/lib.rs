//! Benchmarks that print figures (never timed tests). Inputs are generated from seeds outside
//! the timed region.
pub mod fanout;
pub mod intruder;
pub mod pingpong;
pub mod record;
pub mod runtime;
pub mod scaled;
pub mod sim_speed;
pub mod soak;
pub mod sweep;

use columba_host::{Agents, HostConfig, Mode, Transport, Wake};
use columba_transport::Wait;
use columba_transport::ipc::RunSpace;
use columba_world::Scenario;
use columba_world::Variant;
use std::time::Duration;

/// The host configuration every runtime benchmark flies: seed 1, the pigeon controller, lockstep,
/// spawned agents of `exe` packing `uavs_per_agent` UAVs each, in a fresh run space, no faults.
pub fn lockstep_config(
    scenario: Scenario,
    exe: &std::path::Path,
    transport: Transport,
    wake: Wake,
    wait: Wait,
    uavs_per_agent: usize,
    warmup_ticks: u64,
) -> HostConfig {
    HostConfig {
        seed: 1,
        scenario,
        variant: Variant::Pigeon,
        mode: Mode::Lockstep,
        wait,
        transport,
        wake,
        uavs_per_agent,
        agents: Agents::Spawn { exe: exe.to_path_buf() },
        space: RunSpace::generate(),
        tick_timeout: Duration::from_secs(10),
        ready_timeout: Duration::from_secs(60),
        warmup_ticks,
        kills: vec![],
        chaos: None,
        restart: Default::default(),
        misbehave: vec![],
        // As `columba run` by default.
        placement: columba_host::placement::PlacementPolicy::Auto,
        host_threads: 0,
        agent_threads: 1,
        // A port of its own per run: runs follow one another, each with a fresh listener.
        zenoh: columba_transport::zenoh::ZenohOpts {
            endpoint: columba_transport::zenoh::free_loopback_endpoint()
                .unwrap_or_else(|_| columba_transport::zenoh::DEFAULT_ENDPOINT.into()),
            config_file: None,
        },
        remote_agents: Vec::new(),
        spawn_remote: false,
        zenoh_launcher: Vec::new(),
        external_agents: Vec::new(),
    }
}

/// Set by SIGINT or SIGTERM (the handlers are registered on first use): the running host then
/// stops its agents and removes its files, and the benchmark reports [`Interrupted`].
pub fn interrupt_flag() -> std::sync::Arc<std::sync::atomic::AtomicBool> {
    use std::sync::atomic::AtomicBool;
    use std::sync::{Arc, OnceLock};
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let f = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            // Without the handler a signal ends the process as before (and leaves the files).
            let _ = signal_hook::flag::register(sig, f.clone());
        }
        f
    })
    .clone()
}

/// A benchmark stopped by SIGINT/SIGTERM after its host cleaned up.
#[derive(Debug)]
pub struct Interrupted;

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("interrupted; agents stopped, shared memory removed")
    }
}

impl std::error::Error for Interrupted {}

/// Runs a host under [`interrupt_flag`]; an interrupted run is an [`Interrupted`] error.
pub fn run_host(
    cfg: &HostConfig,
    on_tick: impl FnMut(&columba_world::World),
) -> anyhow::Result<columba_host::HostReport> {
    let stop = interrupt_flag();
    let r = columba_host::run(cfg, stop.clone(), on_tick);
    if stop.load(std::sync::atomic::Ordering::Relaxed) {
        return Err(Interrupted.into());
    }
    r
}

/// A new directory of the bench's own (owner-only; never one that already exists) under the
/// temporary directory.
pub fn private_dir(prefix: &str) -> std::io::Result<std::path::PathBuf> {
    use std::os::unix::fs::DirBuilderExt;
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    let d = std::env::temp_dir().join(format!("{prefix}-{}-{nanos}", std::process::id()));
    std::fs::DirBuilder::new().mode(0o700).create(&d)?;
    Ok(d)
}
