//! Swarms of any size at a fixed density, for scaling benchmarks: the `paper` parameters and
//! types, 1 informed UAV in 20, a start box of 4000 m² per UAV (the density of `swarm30`), and a
//! field of cylinders ahead of it that the swarm reaches within the benchmark's ticks. The target
//! lies beyond what the swarm can fly in the ticks a benchmark asks for, so a run flies all of them
//! instead of ending when the swarm arrives.
use columba_world::Scenario;
use columba_world::scenario::{Cylinder, Group, ScenarioError, load};

/// The swarm of `n` UAVs for a run of `ticks` control ticks (warm-up included).
pub fn scaled_swarm(n: usize, ticks: u64) -> Result<Scenario, ScenarioError> {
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
