//! CPU placement of a lockstep run (`--placement spread`): which core the host and each spawned
//! agent may run on.
//!
//! Left to itself, Linux often places the agents a `FUTEX_WAKE` wakes on the waker's core: a
//! `perf sched` trace of the N = 100 benchmark showed the host switched out after every group of
//! views it published, its wakees running on its core, while the other core idled (a quarter of
//! the CPU time idle). The `spread` plan pins the host to the first core it may use and the
//! agents, in the order the host publishes to them, in contiguous blocks: the other cores first,
//! the host's core last, with half a share, since the host keeps it busy while it publishes.
//! Agents are also made `SCHED_BATCH` (no privilege needed), so an agent woken on the host's core
//! waits for the host to block instead of preempting it.
//!
//! It pays with many small agents and costs with few (BENCHMARKS.md, "Placement: spread against
//! none"); a static plan cannot follow the load of a few big agents. So the default, `auto`, spreads only
//! runs of at least [`AUTO_MIN_AGENTS`] agents of at most [`AUTO_MAX_UAVS_PER_AGENT`] UAVs each;
//! `columba bench runtime --placement both` measures both on other machines.
use serde::Serialize;

/// How a run places its processes on the cores.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlacementPolicy {
    /// No pinning: the kernel decides.
    None,
    /// The plan of this module (lockstep runs with spawned agents; otherwise none).
    Spread,
    /// Spread where it pays on the measured machine ([`PlacementPolicy::spreads`]), else none.
    Auto,
}

impl PlacementPolicy {
    pub fn name(self) -> &'static str {
        match self {
            PlacementPolicy::None => "none",
            PlacementPolicy::Spread => "spread",
            PlacementPolicy::Auto => "auto",
        }
    }

    /// Whether a lockstep run of `agents` spawned agents of `uavs_per_agent` UAVs each is spread.
    pub fn spreads(self, agents: usize, uavs_per_agent: usize) -> bool {
        match self {
            PlacementPolicy::None => false,
            PlacementPolicy::Spread => true,
            PlacementPolicy::Auto => agents >= AUTO_MIN_AGENTS && uavs_per_agent <= AUTO_MAX_UAVS_PER_AGENT,
        }
    }
}

/// `auto` spreads runs of at least this many agents (at N = 10 the kernel's placement was faster,
/// from N = 20 the spread plan).
pub const AUTO_MIN_AGENTS: usize = 20;
/// ... of at most this many UAVs each (with 50 per agent the static blocks did not pay).
pub const AUTO_MAX_UAVS_PER_AGENT: usize = 4;

/// The host's core and each agent's core, or nothing to pin.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Default)]
pub struct Plan {
    pub host_cpu: Option<usize>,
    pub agent_cpu: Vec<usize>,
}

/// The host's core gets this share of agents relative to any other core.
const HOST_CORE_SHARE: f64 = 0.5;

/// The spread plan for `n_agents` agents (in publish order) on the cores `cpus` the host may
/// use. One core: nothing to pin.
pub fn spread(cpus: &[usize], n_agents: usize) -> Plan {
    spread_with(cpus, n_agents, HOST_CORE_SHARE)
}

/// The share of the host's core in a plan for a sharded host (`shard`): each core's host thread
/// prepares and collects for its own agents, but the host's core also does the tick's serial
/// part, so it takes fewer agents than another core (at N = 100, 44 against 56, which measured
/// best on the 2-core VM).
pub const SHARDED_HOST_CORE_SHARE: f64 = 0.8;

/// [`spread`] with `share` for the host's core: the host's core counts as `share` of a core.
pub fn spread_with(cpus: &[usize], n_agents: usize, share: f64) -> Plan {
    if cpus.len() < 2 || n_agents == 0 {
        return Plan::default();
    }
    let host = cpus[0];
    let others = &cpus[1..];
    let weight = others.len() as f64 + share;
    let on_host = ((n_agents as f64 * share / weight).round() as usize).min(n_agents);
    let rest = n_agents - on_host;
    let mut agent_cpu = Vec::with_capacity(n_agents);
    for (k, &c) in others.iter().enumerate() {
        // Blocks of near-equal size, the first ones one larger.
        let size = rest / others.len() + usize::from(k < rest % others.len());
        agent_cpu.extend(std::iter::repeat_n(c, size));
    }
    agent_cpu.extend(std::iter::repeat_n(host, on_host));
    Plan { host_cpu: Some(host), agent_cpu }
}

/// The cores the calling thread may run on (none when the kernel will not say).
pub fn allowed_cpus() -> Vec<usize> {
    cpus_of(0).unwrap_or_default()
}

pub use columba_os::cpu::{Placement as ChildPlacement, cpus_of, pin_self};

/// Pins the host thread for a run and gives it back its previous cores when dropped (`columba
/// bench` runs several configurations and forks other benchmarks from the same thread).
pub struct HostPin {
    previous: Vec<usize>,
}

impl HostPin {
    pub fn pin(cpu: usize) -> std::io::Result<HostPin> {
        let previous = cpus_of(0)?;
        pin_self(&[cpu])?;
        Ok(HostPin { previous })
    }
}

impl Drop for HostPin {
    fn drop(&mut self) {
        let _ = pin_self(&self.previous);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_cores_give_the_host_core_a_third_of_the_agents_last() {
        let p = spread(&[0, 1], 100);
        assert_eq!(p.host_cpu, Some(0));
        assert_eq!(p.agent_cpu.len(), 100);
        assert!(p.agent_cpu[..67].iter().all(|&c| c == 1));
        assert!(p.agent_cpu[67..].iter().all(|&c| c == 0));
        let p = spread(&[0, 1], 10);
        assert_eq!(p.agent_cpu, [1, 1, 1, 1, 1, 1, 1, 0, 0, 0]);
    }

    #[test]
    fn more_cores_get_equal_blocks_in_publish_order() {
        let p = spread(&[2, 3, 5, 7], 35);
        assert_eq!(p.host_cpu, Some(2));
        // weight 3.5: the host core 5 agents, the others 10 each.
        let count = |c| p.agent_cpu.iter().filter(|&&x| x == c).count();
        assert_eq!((count(3), count(5), count(7), count(2)), (10, 10, 10, 5));
        // Blocks are contiguous and the host's comes last.
        let mut seen = vec![p.agent_cpu[0]];
        for &c in &p.agent_cpu {
            if *seen.last().unwrap() != c {
                assert!(!seen.contains(&c), "{:?}", p.agent_cpu);
                seen.push(c);
            }
        }
        assert_eq!(seen, [3, 5, 7, 2]);
    }

    #[test]
    fn auto_spreads_many_small_agents_only() {
        use PlacementPolicy::*;
        assert!(Auto.spreads(100, 1) && Auto.spreads(20, 1) && Auto.spreads(50, 4));
        assert!(!Auto.spreads(10, 1) && !Auto.spreads(19, 1), "the paper swarm stays unpinned");
        assert!(!Auto.spreads(20, 50) && !Auto.spreads(100, 5), "big agents stay unpinned");
        assert!(Spread.spreads(1, 100) && !None.spreads(1000, 1));
    }

    #[test]
    fn one_core_or_no_agents_pins_nothing() {
        assert_eq!(spread(&[4], 100), Plan::default());
        assert_eq!(spread(&[], 3), Plan::default());
        assert_eq!(spread(&[0, 1], 0), Plan::default());
        // Fewer agents than cores: every agent still gets a core.
        let p = spread(&[0, 1, 2, 3], 2);
        assert_eq!(p.agent_cpu.len(), 2);
    }

    #[test]
    fn pinning_a_thread_round_trips_through_the_kernel() {
        let before = cpus_of(0).unwrap();
        let first = before[0];
        let b = before.clone();
        std::thread::spawn(move || {
            let g = HostPin::pin(first).unwrap();
            assert_eq!(cpus_of(0).unwrap(), [first]);
            drop(g);
            assert_eq!(cpus_of(0).unwrap(), b);
        })
        .join()
        .unwrap();
        assert_eq!(cpus_of(0).unwrap(), before);
    }
}
