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
//! - `trap --shape u|v|l|canyon`: the same swarm in front of a trap of that shape, walls of
//!   touching cylinders (radius 15–25 m, axis tilted by up to ±20°) or of overlapping axis-aligned
//!   boxes (30–50 m thick, no tilt; never for a V), 300 m tall. Its back stands at x ∈ [900, 1300]
//!   and its axis, pointing from the back toward the swarm (−x), is shifted across the direct
//!   line by up to half the trap's width (on or beside the line). Ranges per shape ([`SHAPES`]):
//!   - `u`: two arms and a back wall, depth 100–300 m, width 200–500 m;
//!   - `v`: two walls meeting at an apex, depth 100–300 m, mouth width 200–500 m (an opening
//!     angle of 37–136°);
//!   - `l`: one arm on a side of the axis and a back wall, depth 100–300 m, back wall 200–500 m;
//!   - `canyon`: a dead-end corridor, two long walls and a back wall, depth 300–600 m, width
//!     100–200 m (deeper than R_sense, 150 m).
use super::{BoxObstacle, Cylinder, Scenario, ScenarioError, load};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Forest,
    /// A U or a V, drawn.
    Trap,
    /// A trap of this shape.
    Shaped(Shape),
}

/// The shape of a generated trap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    U,
    V,
    L,
    Canyon,
}

/// The ranges a shaped trap is drawn from: depth along its axis and width across it (m).
pub struct ShapeRanges {
    pub shape: Shape,
    pub name: &'static str,
    pub depth: [f64; 2],
    pub width: [f64; 2],
}

/// Every shape with its ranges (the module documentation's table).
pub const SHAPES: [ShapeRanges; 4] = [
    ShapeRanges { shape: Shape::U, name: "u", depth: [100.0, 300.0], width: [200.0, 500.0] },
    ShapeRanges { shape: Shape::V, name: "v", depth: [100.0, 300.0], width: [200.0, 500.0] },
    ShapeRanges { shape: Shape::L, name: "l", depth: [100.0, 300.0], width: [200.0, 500.0] },
    ShapeRanges { shape: Shape::Canyon, name: "canyon", depth: [300.0, 600.0], width: [100.0, 200.0] },
];

impl Shape {
    pub fn ranges(self) -> &'static ShapeRanges {
        SHAPES.iter().find(|r| r.shape == self).expect("every shape has ranges")
    }
    pub fn name(self) -> &'static str {
        self.ranges().name
    }
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Forest => "forest",
            Kind::Trap | Kind::Shaped(_) => "trap",
        }
    }

    /// The command that generates it, for the file's header.
    pub fn command(self) -> String {
        match self {
            Kind::Shaped(s) => format!("trap --shape {}", s.name()),
            k => k.name().to_string(),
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
        Kind::Shaped(Shape::U) => 0x7472_6170_5f75_0000,
        Kind::Shaped(Shape::V) => 0x7472_6170_5f76_0000,
        Kind::Shaped(Shape::L) => 0x7472_6170_5f6c_0000,
        Kind::Shaped(Shape::Canyon) => 0x7472_6170_5f63_0000,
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
        Kind::Shaped(shape) => shaped_trap(shape, seed)?,
    };
    s.name = match kind {
        Kind::Shaped(shape) => format!("gen-trap-{}-{seed}", shape.name()),
        k => format!("gen-{}-{seed}", k.name()),
    };
    if !matches!(kind, Kind::Shaped(_)) {
        s.boxes.clear();
    }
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

/// Whether a box footprint keeps `keepout` from the start box and the target.
fn box_clear_of_start_and_target(s: &Scenario, b: &BoxObstacle, keepout: f64) -> bool {
    let t = s.mission.target;
    let gap = |a: [f64; 2], b: [f64; 2]| (a[0] - b[1]).max(b[0] - a[1]).max(0.0);
    let (bx, by) = ([b.min[0], b.max[0]], [b.min[1], b.max[1]]);
    let from_start = columba_model::trig::hypot(gap(bx, s.start.x), gap(by, s.start.y));
    from_start >= keepout && rect_distance(t[0], t[1], bx, by) >= keepout
}

/// A trap of `shape` (see the module documentation for its ranges).
fn shaped_trap(shape: Shape, seed: u64) -> Result<Scenario, ScenarioError> {
    let mut s = load("trap")?;
    s.cylinders.clear();
    s.boxes.clear();
    let mut r = rng(Kind::Shaped(shape), seed);
    let rg = shape.ranges();
    for _ in 0..1000 {
        let depth = round1(r.random_range(rg.depth[0]..rg.depth[1]));
        let width = round1(r.random_range(rg.width[0]..rg.width[1]));
        let back = r.random_range(900.0..1300.0);
        let offset = r.random_range(-0.5 * width..0.5 * width);
        // The L's arm is on the +across or the −across side of the axis.
        let side = if r.random_bool(0.5) { 1.0 } else { -1.0 };
        let boxes = shape != Shape::V && r.random_bool(0.5);
        let (what, ok) = if boxes {
            let t = round1(r.random_range(30.0..50.0));
            let (xb, yc, hw) = (round1(back), round1(offset), 0.5 * width);
            let wall = |x: [f64; 2], y: [f64; 2]| BoxObstacle { min: [x[0], y[0], 0.0], max: [x[1], y[1], HEIGHT] };
            let (xm, xe) = (xb - depth, xb + t);
            let arm = |sgn: f64| {
                let (a, b) = (yc + sgn * hw, yc + sgn * (hw + t));
                wall([xm, xb], [a.min(b), a.max(b)])
            };
            s.boxes = match shape {
                Shape::U | Shape::Canyon => vec![wall([xb, xe], [yc - hw - t, yc + hw + t]), arm(1.0), arm(-1.0)],
                Shape::L => {
                    let (a, b) = (yc - side * hw, yc + side * (hw + t));
                    vec![wall([xb, xe], [a.min(b), a.max(b)]), arm(side)]
                }
                Shape::V => unreachable!("a V is never made of boxes"),
            };
            (
                format!("{} boxes {t} m thick", s.boxes.len()),
                s.boxes.iter().all(|b| box_clear_of_start_and_target(&s, b, KEEPOUT)),
            )
        } else {
            let radius = round1(r.random_range(15.0..25.0));
            let tilt: f64 = r.random_range(-20.0f64..20.0).to_radians();
            let (sin, cos) = columba_model::trig::sin_cos(tilt);
            let (ax, ay) = (-cos, -sin);
            let (nx, ny) = (-ay, ax);
            let apex = (back, offset);
            let at = |along: f64, across: f64| (apex.0 + ax * along + nx * across, apex.1 + ay * along + ny * across);
            let hw = 0.5 * width;
            let mut centres = Vec::new();
            match shape {
                Shape::U | Shape::Canyon => {
                    centres.extend(row(at(0.0, -hw), at(0.0, hw), radius));
                    centres.extend(row(at(0.0, hw), at(depth, hw), radius).into_iter().skip(1));
                    centres.extend(row(at(0.0, -hw), at(depth, -hw), radius).into_iter().skip(1));
                }
                Shape::V => {
                    centres.extend(row(apex, at(depth, hw), radius));
                    centres.extend(row(apex, at(depth, -hw), radius).into_iter().skip(1));
                }
                Shape::L => {
                    centres.extend(row(at(0.0, -side * hw), at(0.0, side * hw), radius));
                    centres.extend(row(at(0.0, side * hw), at(depth, side * hw), radius).into_iter().skip(1));
                }
            }
            s.cylinders =
                centres.iter().map(|&(x, y)| Cylinder { x: round1(x), y: round1(y), radius, height: HEIGHT }).collect();
            let ok = s.cylinders.iter().all(|c| clear_of_start_and_target(&s, c, KEEPOUT));
            (
                format!(
                    "{} touching cylinders of radius {radius} m, tilt {:.0}°",
                    s.cylinders.len(),
                    tilt.to_degrees()
                ),
                ok,
            )
        };
        if ok {
            s.description = format!(
                "generated trap, seed {seed}: the paper swarm in front of {} ({what}; depth {depth} m, width \
                 {width} m, axis {offset:+.0} m across the direct line)",
                match shape {
                    Shape::U => "a U",
                    Shape::V => "a V",
                    Shape::L => "an L",
                    Shape::Canyon => "a canyon",
                }
            );
            return Ok(s);
        }
        s.cylinders.clear();
        s.boxes.clear();
    }
    Err(ScenarioError::invalid("generate trap", "obstacle", "no trap clear of the start box and target"))
}

/// The scenario as TOML text that [`super::parse_str`] reads back to the same scenario.
pub fn to_toml(s: &Scenario, kind: Kind, seed: u64) -> Result<String, toml::ser::Error> {
    let body = toml::to_string(s)?;
    Ok(format!(
        "# Generated by `columba scenario generate {} --seed {seed}` (src/scenario/generate.rs).\n\
         # {}\n{body}",
        kind.command(),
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

    #[test]
    fn shaped_traps_are_deterministic_valid_closed_and_within_their_ranges() {
        for rg in &SHAPES {
            let kind = Kind::Shaped(rg.shape);
            let (mut with_boxes, mut with_cylinders) = (0, 0);
            for seed in 1..=10 {
                let s = generate(kind, seed).unwrap();
                assert_eq!(s, generate(kind, seed).unwrap(), "{} {seed}: same seed, same scenario", rg.name);
                let text = to_toml(&s, kind, seed).unwrap();
                assert!(text.contains(&format!("generate trap --shape {} --seed {seed}", rg.name)));
                assert_eq!(parse_str(&text, "generated.toml").unwrap(), s, "{} {seed}: TOML round trip", rg.name);
                assert_eq!(s.name, format!("gen-trap-{}-{seed}", rg.name));
                if s.boxes.is_empty() {
                    with_cylinders += 1;
                    assert!(s.cylinders.len() >= 8, "{} {seed}", rg.name);
                    for (i, a) in s.cylinders.iter().enumerate() {
                        assert!(clear_of_start_and_target(&s, a, KEEPOUT));
                        let touches = s
                            .cylinders
                            .iter()
                            .enumerate()
                            .any(|(j, b)| j != i && (a.x - b.x).hypot(a.y - b.y) < a.radius + b.radius + 1e-9);
                        assert!(touches, "{} {seed}: cylinder {i} stands alone", rg.name);
                    }
                    // The farthest two centres span at least the depth or the width drawn.
                    let span = s
                        .cylinders
                        .iter()
                        .flat_map(|a| s.cylinders.iter().map(move |b| (a.x - b.x).hypot(a.y - b.y)))
                        .fold(0.0, f64::max);
                    assert!(span >= rg.depth[0].min(rg.width[0]) - 1.0, "{} {seed}: span {span}", rg.name);
                } else {
                    with_boxes += 1;
                    assert_ne!(rg.shape, Shape::V, "a V is never made of boxes");
                    assert!(s.cylinders.is_empty());
                    let arms: Vec<&BoxObstacle> =
                        s.boxes.iter().filter(|b| b.max[0] - b.min[0] > b.max[1] - b.min[1]).collect();
                    let expected_arms = if rg.shape == Shape::L { 1 } else { 2 };
                    assert_eq!(arms.len(), expected_arms, "{} {seed}: {:?}", rg.name, s.boxes);
                    let depth = arms[0].max[0] - arms[0].min[0];
                    assert!(
                        (rg.depth[0] - 0.1..=rg.depth[1] + 0.1).contains(&depth),
                        "{} {seed}: depth {depth}",
                        rg.name
                    );
                    if arms.len() == 2 {
                        let inner = arms[0].min[1].max(arms[1].min[1]) - arms[0].max[1].min(arms[1].max[1]);
                        assert!(
                            (rg.width[0] - 0.2..=rg.width[1] + 0.2).contains(&inner),
                            "{} {seed}: width {inner}",
                            rg.name
                        );
                    }
                    // Every wall meets another: no gap at the corners.
                    for (i, a) in s.boxes.iter().enumerate() {
                        assert!(box_clear_of_start_and_target(&s, a, KEEPOUT));
                        let meets = s.boxes.iter().enumerate().any(|(j, b)| {
                            j != i && (0..2).all(|k| a.min[k] <= b.max[k] + 1e-9 && b.min[k] <= a.max[k] + 1e-9)
                        });
                        assert!(meets, "{} {seed}: box {i} stands alone", rg.name);
                    }
                }
            }
            if rg.shape != Shape::V {
                assert!(with_boxes > 0 && with_cylinders > 0, "{}: both materials in 10 seeds", rg.name);
            }
            assert_ne!(generate(kind, 1).unwrap(), generate(kind, 2).unwrap());
        }
    }
}
