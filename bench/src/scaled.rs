//! Swarms of any size at a fixed density, for scaling benchmarks: the `paper` parameters and
//! types, 1 informed UAV in 20, a start box of 4000 m² per UAV (the density of `swarm30`), and a
//! field of cylinders ahead of it that the swarm reaches within the benchmark's ticks. The target
//! lies beyond what the swarm can fly in the ticks a benchmark asks for, so a run flies all of them
//! instead of ending when the swarm arrives. At N = 10,000 it is the shipped `swarm-10k`.
use columba_world::Scenario;
use columba_world::scenario::{Cylinder, Group, ScenarioError, load};

/// The size of the shipped `swarm-10k` (this generator's swarm at that size, see the tests).
pub const SWARM_10K: usize = 10_000;

/// The swarm of `n` UAVs for a run of `ticks` control ticks (warm-up included): `swarm-10k` at
/// [`SWARM_10K`] UAVs (its target lies 2 km past the front of its start box and its arrival needs
/// the back too, 8.3 km away, which no benchmark's ticks reach), else [`generated`].
pub fn scaled_swarm(n: usize, ticks: u64) -> Result<Scenario, ScenarioError> {
    if n == SWARM_10K { load("swarm-10k") } else { generated(n, ticks) }
}

/// The generated swarm of `n` UAVs for a run of `ticks` control ticks.
pub fn generated(n: usize, ticks: u64) -> Result<Scenario, ScenarioError> {
    let mut s = load("paper")?;
    s.name = format!("scaled-{n}");
    let informed = (n / 20).max(1);
    s.swarm.informed = (0..informed as u32).collect();
    s.swarm.groups = vec![Group { count: informed as u32, types: vec!["A".into()], start: None }];
    if n > informed {
        s.swarm.groups.push(Group { count: (n - informed) as u32, types: vec!["B".into(), "C".into()], start: None });
    }
    let side = (4000.0 * n as f64).sqrt();
    s.start.x = [-side, 0.0];
    s.start.y = [-side / 2.0, side / 2.0];
    s.cylinders.clear();
    let mut y = -side / 2.0;
    let mut row = 0;
    while y <= side / 2.0 {
        for (k, x) in [200.0, 380.0, 560.0].into_iter().enumerate() {
            let off = if (row + k) % 2 == 0 { 0.0 } else { 60.0 };
            s.cylinders.push(Cylinder { x, y: y + off, radius: 20.0, height: 300.0 });
        }
        y += 180.0;
        row += 1;
    }
    // 2 km past the start box, or farther than the fastest type flies in `ticks` (with a margin).
    let v_max = s.types.values().map(|t| t.v_max).fold(0.0, f64::max);
    let reach = 1.2 * v_max * ticks as f64 * s.params.dt_ctrl;
    s.mission.target = [side + reach.max(2000.0), 0.0, 100.0];
    let text = toml_roundtrip(&s);
    columba_world::scenario::parse_str(&text, &s.name)
}

fn toml_roundtrip(s: &Scenario) -> String {
    // Validate through the same path as a file.
    toml::to_string(s).expect("a scenario serialises")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn swarm_10k_is_the_generated_swarm_at_ten_thousand() {
        let shipped = load("swarm-10k").unwrap();
        let g = generated(SWARM_10K, 1000).unwrap();
        assert_eq!(shipped.n_uavs(), SWARM_10K);
        assert_eq!(shipped.swarm, g.swarm);
        assert_eq!(shipped.start, g.start);
        assert_eq!(shipped.cylinders, g.cylinders);
        assert_eq!(
            (&shipped.params, &shipped.rules, &shipped.types, &shipped.comm),
            (&g.params, &g.rules, &g.types, &g.comm)
        );
        assert_eq!((shipped.seed, shipped.dynamics), (g.seed, g.dynamics));
    }
}
