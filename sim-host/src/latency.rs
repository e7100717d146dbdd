//! Latency histograms (p50, p99, p99.9, max) of the distributed control loop.
use hdrhistogram::Histogram;
use serde::Serialize;

/// Percentiles of one latency, in microseconds.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Default)]
pub struct Percentiles {
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl Percentiles {
    /// Of a histogram in nanoseconds.
    fn of<T: hdrhistogram::Counter>(h: &Histogram<T>) -> Percentiles {
        let us = |v: u64| v as f64 / 1000.0;
        Percentiles {
            count: h.len(),
            p50_us: us(h.value_at_quantile(0.5)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            max_us: us(h.max()),
        }
    }
}

/// One histogram in nanoseconds (3 significant digits, up to 100 s).
pub struct Recorder(Histogram<u64>);

impl Default for Recorder {
    fn default() -> Self {
        Recorder(Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid bounds"))
    }
}

impl Recorder {
    pub fn record_ns(&mut self, ns: u64) {
        let _ = self.0.record(ns.clamp(1, 100_000_000_000));
    }
    pub fn percentiles(&self) -> Percentiles {
        Percentiles::of(&self.0)
    }
}

/// A small histogram in nanoseconds for per-agent figures: 2 significant digits (within 1.3%:
/// 64 ns steps below 16 µs), 32-bit counts, grown only as far as the largest value recorded (a
/// few kB).
pub struct SmallRecorder(Histogram<u32>);

impl Default for SmallRecorder {
    fn default() -> Self {
        let mut h = Histogram::new_with_bounds(64, 128, 2).expect("valid bounds");
        h.auto(true);
        SmallRecorder(h)
    }
}

impl SmallRecorder {
    pub fn record_ns(&mut self, ns: u64) {
        let _ = self.0.record(ns.clamp(64, 100_000_000_000));
    }
    pub fn percentiles(&self) -> Percentiles {
        Percentiles::of(&self.0)
    }
}

/// One agent's latencies: its controller's compute time and the round trip of its UAVs.
#[derive(Default)]
pub struct AgentRecorders {
    pub compute: SmallRecorder,
    pub round_trip: SmallRecorder,
}

/// One agent's latencies as reported (`agents[].latency`).
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Default)]
pub struct AgentLatency {
    pub compute: Percentiles,
    pub round_trip: Percentiles,
}

impl AgentRecorders {
    pub fn report(&self) -> AgentLatency {
        AgentLatency { compute: self.compute.percentiles(), round_trip: self.round_trip.percentiles() }
    }
}

/// The latencies the host records per UAV per tick and per tick, pooled and per agent.
#[derive(Default)]
pub struct Latencies {
    /// Host publish → agent receive.
    pub downlink: Recorder,
    /// Agent receive → agent send (the controller).
    pub compute: Recorder,
    /// Agent send → host receive.
    pub uplink: Recorder,
    /// Host publish → host receive.
    pub round_trip: Recorder,
    /// First publish of a tick → last command of the tick.
    pub tick: Recorder,
    /// Per agent: compute and round trip.
    pub agents: Vec<AgentRecorders>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LatencyReport {
    pub downlink: Percentiles,
    pub compute: Percentiles,
    pub uplink: Percentiles,
    pub round_trip: Percentiles,
    pub tick: Percentiles,
}

impl Latencies {
    /// Pooled histograms, and one pair for each of `n_agents` agents.
    pub fn new(n_agents: usize) -> Latencies {
        Latencies { agents: (0..n_agents).map(|_| AgentRecorders::default()).collect(), ..Default::default() }
    }

    /// Records one command of agent `agent`: stamps from the view (host), the command (agent)
    /// and its arrival.
    pub fn record_command(&mut self, agent: usize, view_sent: u64, agent_recv: u64, agent_sent: u64, host_recv: u64) {
        let compute = agent_sent.saturating_sub(agent_recv);
        let round_trip = host_recv.saturating_sub(view_sent);
        self.downlink.record_ns(agent_recv.saturating_sub(view_sent));
        self.compute.record_ns(compute);
        self.uplink.record_ns(host_recv.saturating_sub(agent_sent));
        self.round_trip.record_ns(round_trip);
        if let Some(a) = self.agents.get_mut(agent) {
            a.compute.record_ns(compute);
            a.round_trip.record_ns(round_trip);
        }
    }

    /// Agent `agent`'s latencies.
    pub fn agent(&self, agent: usize) -> AgentLatency {
        self.agents.get(agent).map(AgentRecorders::report).unwrap_or_default()
    }
    pub fn report(&self) -> LatencyReport {
        LatencyReport {
            downlink: self.downlink.percentiles(),
            compute: self.compute.percentiles(),
            uplink: self.uplink.percentiles(),
            round_trip: self.round_trip.percentiles(),
            tick: self.tick.percentiles(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_known_samples() {
        let mut r = Recorder::default();
        for v in 1..=1000u64 {
            r.record_ns(v * 1000);
        }
        let p = r.percentiles();
        assert_eq!(p.count, 1000);
        assert!((p.p50_us - 500.0).abs() < 1.0, "{p:?}");
        assert!((p.p99_us - 990.0).abs() < 1.5, "{p:?}");
        assert!((p.max_us - 1000.0).abs() < 1.0, "{p:?}");
    }

    #[test]
    fn command_stamps_split_into_legs() {
        let mut l = Latencies::new(2);
        l.record_command(1, 1_000, 4_000, 9_000, 12_000);
        let r = l.report();
        assert!((r.downlink.p50_us - 3.0).abs() < 0.01);
        assert!((r.compute.p50_us - 5.0).abs() < 0.01);
        assert!((r.uplink.p50_us - 3.0).abs() < 0.01);
        assert!((r.round_trip.p50_us - 11.0).abs() < 0.01);
        // Agent 1's own figures; agent 0 has none.
        let (a0, a1) = (l.agent(0), l.agent(1));
        assert_eq!((a0.compute.count, a1.compute.count, a1.round_trip.count), (0, 1, 1));
        assert!((a1.compute.p50_us - 5.0).abs() < 0.07, "{a1:?}");
        assert!((a1.round_trip.p50_us - 11.0).abs() < 0.14, "{a1:?}");
    }

    #[test]
    fn per_agent_percentiles_hold_two_digits_and_grow_to_large_values() {
        let mut r = SmallRecorder::default();
        for v in 1..=1000u64 {
            r.record_ns(v * 1000);
        }
        r.record_ns(3_000_000_000);
        let p = r.percentiles();
        assert_eq!(p.count, 1001);
        assert!((p.p50_us - 500.0).abs() < 5.0, "{p:?}");
        assert!((p.p99_us - 990.0).abs() < 10.0, "{p:?}");
        assert!((p.max_us - 3e6).abs() < 3e4, "{p:?}");
    }
}
