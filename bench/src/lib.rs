//! Benchmarks that print figures (never timed tests). Inputs are generated from seeds outside
//! the timed region.
pub mod fanout;
pub mod pingpong;
pub mod record;
pub mod runtime;
pub mod scaled;
pub mod sim_speed;
pub mod soak;
pub mod sweep;

use columba_core::Scenario;
use columba_core::ipc::{RunSpace, Wait};
use columba_core::world::Variant;
use columba_host::{Agents, HostConfig, Mode, Transport, Wake};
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
        placement: columba_host::placement::PlacementPolicy::None,
    }
}
