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
}

/// Runs `ticks` lockstep ticks (after `warmup`) of the scaled swarm of `n` UAVs, iceoryx2
/// agents woken by `wake`.
#[allow(clippy::too_many_arguments)]
pub fn measure(
    exe: &std::path::Path,
    transport: Transport,
    wake: Wake,
    placement: PlacementPolicy,
    host_threads: usize,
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
    let r = crate::run_host(&cfg, |_| {})?;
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
    };
    Ok((row, r))
}
