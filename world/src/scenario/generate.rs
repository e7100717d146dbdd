//! Seeded random scenarios (`columba scenario generate forest|trap --seed S`): layouts the
//! controller was never traced on, to judge whether its rules generalise. Every draw
//! comes from one ChaCha8 stream of the seed, so a seed names one layout on every machine; every
//! generated scenario passes validation (no obstacle over the start box, none near the target).
//!
//! - `forest`: the swarm, start box, mission and parameters of the built-in `forest`, with 30
//!   cylinders drawn as docs/model.md §8 draws the forests (sequential rejection: radius 15–35 m,
//!   centre x ∈ [400, 1600], y ∈ [−400, 400], at least 60 m between surfaces, at least 150 m from
//!   the start box and the target; rounded to 0.1 m, the constraints checked after rounding).
//! - `trap`: the swarm of `paper` (the built-in `trap`) in front of a random concave trap of
//!   touching cylinders, open toward the swarm: a V (two rows meeting at an apex) or a U (two
//!   arms and a back wall), its depth, width, axis tilt and place drawn from the seed.
use super::{Cylinder, Scenario, ScenarioError, load};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Forest,
    Trap,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Forest => "forest",
            Kind::Trap => "trap",
        }
    }
}

/// Forest draw constraints (docs/model.md §8).
const FOREST_N: usize = 30;
const FOREST_R: [f64; 2] = [15.0, 35.0];
const FOREST_X: [f64; 2] = [400.0, 1600.0];
const FOREST_Y: [f64; 2] = [-400.0, 400.0];
const FOREST_GAP: f64 = 60.0;
const KEEPOUT: f64 = 150.0;
const HEIGHT: f64 = 300.0;

/// A stream per (kind, seed): the kind is mixed in so that forest 3 and trap 3 are unrelated.
fn rng(kind: Kind, seed: u64) -> ChaCha8Rng {
    let salt = match kind {
        Kind::Forest => 0x666f_7265_7374_0000,
        Kind::Trap => 0x7472_6170_0000_0000,
    };
    ChaCha8Rng::seed_from_u64(seed ^ salt)
}

fn round1(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}

/// Horizontal distance from (x, y) to the rectangle rx × ry (0 inside).
fn rect_distance(x: f64, y: f64, rx: [f64; 2], ry: [f64; 2]) -> f64 {
    let dx = (rx[0] - x).max(x - rx[1]).max(0.0);
    let dy = (ry[0] - y).max(y - ry[1]).max(0.0);
    columba_model::trig::hypot(dx, dy)
}

/// Whether a cylinder footprint keeps `keepout` from the start box and the target.
fn clear_of_start_and_target(s: &Scenario, c: &Cylinder, keepout: f64) -> bool {
    let t = s.mission.target;
    rect_distance(c.x, c.y, s.start.x, s.start.y) - c.radius >= keepout
        && columba_model::trig::hypot(c.x - t[0], c.y - t[1]) - c.radius >= keepout
}

/// The generated scenario for `kind` and `seed` (validated).
pub fn generate(kind: Kind, seed: u64) -> Result<Scenario, ScenarioError> {
    let mut s = match kind {
        Kind::Forest => forest(seed)?,
        Kind::Trap => trap(seed)?,
    };
    s.name = format!("gen-{}-{seed}", kind.name());
    s.boxes.clear();
    super::validate::validate(&s).map_err(|(field, msg)| ScenarioError::invalid(&s.name, &field, msg))?;
    Ok(s)
}

fn forest(seed: u64) -> Result<Scenario, ScenarioError> {
    let mut s = load("forest")?;
    let mut r = rng(Kind::Forest, seed);
    let mut cyl: Vec<Cylinder> = Vec::with_capacity(FOREST_N);
    let mut tries = 0u32;
    while cyl.len() < FOREST_N {
        tries += 1;
        if tries > 200_000 {
            return Err(ScenarioError::invalid("generate forest", "cylinder", "could not place 30 cylinders"));
        }
        let x = round1(r.random_range(FOREST_X[0]..FOREST_X[1]));
        let y = round1(r.random_range(FOREST_Y[0]..FOREST_Y[1]));
        let radius = round1(r.random_range(FOREST_R[0]..FOREST_R[1]));
        let c = Cylinder { x, y, radius, height: HEIGHT };
        let gap_ok =
            cyl.iter().all(|o| columba_model::trig::hypot(c.x - o.x, c.y - o.y) - c.radius - o.radius >= FOREST_GAP);
        if gap_ok && clear_of_start_and_target(&s, &c, KEEPOUT) {
            cyl.push(c);
        }
    }
    s.cylinders = cyl;
    s.description = format!("generated forest, seed {seed}: 50 UAVs (4 informed) through 30 random cylinders");
    Ok(s)
}

/// Centres of touching cylinders of radius `r` from `a` to `b` (both ends included), spaced at
/// most 2r − 1 m so that neighbours overlap and the row has no gap.
fn row(a: (f64, f64), b: (f64, f64), r: f64) -> Vec<(f64, f64)> {
    let len = columba_model::trig::hypot(b.0 - a.0, b.1 - a.1);
    let k = (len / (2.0 * r - 1.0)).ceil().max(1.0) as usize;
    (0..=k).map(|i| (a.0 + (b.0 - a.0) * i as f64 / k as f64, a.1 + (b.1 - a.1) * i as f64 / k as f64)).collect()
}

fn trap(seed: u64) -> Result<Scenario, ScenarioError> {
    let mut s = load("trap")?;
    let mut r = rng(Kind::Trap, seed);
    for _ in 0..1000 {
        let radius = round1(r.random_range(15.0..25.0));
        // The innermost point of the trap (apex of a V, middle of a U's back wall).
        let apex = (r.random_range(800.0..1200.0), r.random_range(-150.0..150.0));
        let depth = r.random_range(250.0..500.0);
        let half_width = r.random_range(150.0..320.0);
        // The trap's axis points from the apex toward the swarm (−x), tilted by up to ±25°.
        let tilt: f64 = r.random_range(-25.0f64..25.0).to_radians();
        let u_shape = r.random_bool(0.5);
        let (sin, cos) = columba_model::trig::sin_cos(tilt);
        let (ax, ay) = (-cos, -sin);
        let (nx, ny) = (-ay, ax);
        let at = |along: f64, across: f64| (apex.0 + ax * along + nx * across, apex.1 + ay * along + ny * across);
        let mut centres = Vec::new();
        if u_shape {
            let back_l = at(0.0, half_width);
            let back_r = at(0.0, -half_width);
            centres.extend(row(back_r, back_l, radius));
            centres.extend(row(back_l, at(depth, half_width), radius).into_iter().skip(1));
            centres.extend(row(back_r, at(depth, -half_width), radius).into_iter().skip(1));
        } else {
            centres.extend(row(apex, at(depth, half_width), radius));
            centres.extend(row(apex, at(depth, -half_width), radius).into_iter().skip(1));
        }
        let cyl: Vec<Cylinder> =
            centres.iter().map(|&(x, y)| Cylinder { x: round1(x), y: round1(y), radius, height: HEIGHT }).collect();
        // Rounding must not open a gap: neighbours of a row stay within 2r.
        if cyl.iter().all(|c| clear_of_start_and_target(&s, c, KEEPOUT)) {
            s.description = format!(
                "generated trap, seed {seed}: the paper swarm in front of a {} of {} touching cylinders \
                 (radius {radius} m, depth {depth:.0} m, half-width {half_width:.0} m, tilt {:.0}°)",
                if u_shape { "U" } else { "V" },
                cyl.len(),
                tilt.to_degrees()
            );
            s.cylinders = cyl;
            return Ok(s);
        }
    }
    Err(ScenarioError::invalid("generate trap", "cylinder", "no trap clear of the start box and target"))
}

/// The scenario as TOML text that [`super::parse_str`] reads back to the same scenario.
pub fn to_toml(s: &Scenario, kind: Kind, seed: u64) -> Result<String, toml::ser::Error> {
    let body = toml::to_string(s)?;
    Ok(format!(
        "# Generated by `columba scenario generate {} --seed {seed}` (src/scenario/generate.rs).\n\
         # {}\n{body}",
        kind.name(),
        s.description
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::parse_str;

    #[test]
    fn generated_scenarios_are_deterministic_valid_and_round_trip() {
        for kind in [Kind::Forest, Kind::Trap] {
            for seed in 1..=12 {
                let a = generate(kind, seed).unwrap();
                let b = generate(kind, seed).unwrap();
                assert_eq!(a, b, "{kind:?} {seed}: same seed, same scenario");
                let text = to_toml(&a, kind, seed).unwrap();
                let back = parse_str(&text, "generated.toml").unwrap();
                assert_eq!(back, a, "{kind:?} {seed}: TOML round trip");
                for c in &a.cylinders {
                    assert!(clear_of_start_and_target(&a, c, KEEPOUT), "{kind:?} {seed}: {c:?}");
                }
            }
            assert_ne!(generate(kind, 1).unwrap().cylinders, generate(kind, 2).unwrap().cylinders);
        }
    }

    #[test]
    fn forests_keep_the_gap_and_the_area() {
        for seed in 1..=10 {
            let s = generate(Kind::Forest, seed).unwrap();
            assert_eq!(s.cylinders.len(), FOREST_N);
            assert_eq!(s.n_uavs(), 50);
            for (i, a) in s.cylinders.iter().enumerate() {
                assert!((FOREST_R[0]..=FOREST_R[1]).contains(&a.radius));
                assert!((FOREST_X[0]..=FOREST_X[1]).contains(&a.x) && (FOREST_Y[0]..=FOREST_Y[1]).contains(&a.y));
                for b in &s.cylinders[i + 1..] {
                    assert!((a.x - b.x).hypot(a.y - b.y) - a.radius - b.radius >= FOREST_GAP - 1e-9);
                }
            }
        }
    }

    #[test]
    fn trap_rows_have_no_gap_and_open_toward_the_swarm() {
        for seed in 1..=10 {
            let s = generate(Kind::Trap, seed).unwrap();
            assert!(s.cylinders.len() >= 15, "seed {seed}");
            // Every cylinder touches (overlaps) another: no gap a UAV could slip through.
            for (i, a) in s.cylinders.iter().enumerate() {
                let touches = s
                    .cylinders
                    .iter()
                    .enumerate()
                    .any(|(j, b)| j != i && (a.x - b.x).hypot(a.y - b.y) < a.radius + b.radius + 1e-9);
                assert!(touches, "seed {seed}: cylinder {i} stands alone");
            }
            // A pocket with depth along x, not a flat wall.
            let xmax = s.cylinders.iter().map(|c| c.x).fold(f64::MIN, f64::max);
            let xmin = s.cylinders.iter().map(|c| c.x).fold(f64::MAX, f64::min);
            assert!(xmax - xmin > 150.0, "seed {seed}: a pocket, not a wall");
        }
    }
}
