//! Throughput of the distributed runtime: lockstep ticks per second of a host and its agent
//! processes, for a swarm size and a packing, over a fixed number of ticks after a warm-up.
use columba_host::placement::PlacementPolicy;
use columba_host::{HostReport, Transport, Wake};
use columba_transport::Wait;
use serde::Serialize;

#[derive(Debug, Clone, Serialize)]
pub struct RuntimeRow {
    pub transport: String,
    pub n: usize,
    pub uavs_per_agent: usize,
    pub agents: usize,
    pub wait: String,
    /// How agents were woken (`gate`, `events`, `socket`, `channel`).
    pub wake: String,
    /// CPU placement in force (`spread` or `none`).
    pub placement: String,
    /// Host threads that served agents (one per core when the tick was sharded).
    pub host_threads: usize,
    pub ticks: u64,
    pub ticks_per_s: f64,
    pub uav_updates_per_s: f64,
    pub tick_p50_us: f64,
    pub tick_p99_us: f64,
    pub round_trip_p50_us: f64,
    pub round_trip_p99_us: f64,
    /// The host's tick by phase (means, µs).
    pub host_phases: columba_host::HostPhases,
    /// The host process's resident memory in the run (MB, the peak of samples every 100 ticks),
    /// and what it grew by from before the run, per UAV (kB).
    pub host_rss_mb: f64,
    pub host_rss_per_uav_kb: f64,
    /// The in-process simulator on one core over the same flight (scenario, seed, warm-up and
    /// ticks): ticks/s (set by the caller; 0 until measured).
    pub inproc_ticks_per_s: f64,
}

/// Runs `ticks` lockstep ticks (after `warmup`) of the scaled swarm of `n` UAVs, iceoryx2
/// agents woken by `wake`.
#[allow(clippy::too_many_arguments)]
pub fn measure(
    exe: &std::path::Path,
    transport: Transport,
    wake: Wake,
    placement: PlacementPolicy,
    (host_threads, agent_threads): (usize, usize),
    n: usize,
    uavs_per_agent: usize,
    wait: Wait,
    warmup: u64,
    ticks: u64,
) -> anyhow::Result<(RuntimeRow, HostReport)> {
    let mut scn = crate::scaled::scaled_swarm(n, warmup + ticks)?;
    scn.mission.t_max = (warmup + ticks) as f64 * scn.params.dt_ctrl;
    let mut cfg = crate::lockstep_config(scn, exe, transport, wake, wait, uavs_per_agent, warmup);
    cfg.placement = placement;
    cfg.host_threads = host_threads;
    cfg.agent_threads = agent_threads;
    let end = warmup + ticks;
    let before = crate::sweep::rss_mb(std::process::id());
    let mut rss = 0.0;
    let r = crate::run_host(&cfg, |w| {
        // Sampled every 100 ticks and at the last: the peak.
        if w.tick().is_multiple_of(100) || w.tick() + 1 >= end {
            rss = f64::max(rss, crate::sweep::rss_mb(std::process::id()));
        }
    })?;
    let row = RuntimeRow {
        transport: transport.name().into(),
        n,
        uavs_per_agent,
        agents: r.agents.len(),
        wait: wait.name().into(),
        wake: r.wake.clone(),
        placement: r.placement.clone(),
        host_threads: r.host_threads,
        // (The ticks timed: fewer than asked if the run ended early.)
        ticks: r.summary.ticks.saturating_sub(warmup),
        ticks_per_s: r.ticks_per_s,
        uav_updates_per_s: r.ticks_per_s * n as f64,
        tick_p50_us: r.latency.tick.p50_us,
        tick_p99_us: r.latency.tick.p99_us,
        round_trip_p50_us: r.latency.round_trip.p50_us,
        round_trip_p99_us: r.latency.round_trip.p99_us,
        host_phases: r.host_phases,
        host_rss_mb: rss,
        host_rss_per_uav_kb: (rss - before).max(0.0) * 1024.0 / n as f64,
        inproc_ticks_per_s: 0.0,
    };
    Ok((row, r))
}
