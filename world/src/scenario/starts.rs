//! Seeded start states (docs/model.md §8): positions by sequential rejection in the start box with a
//! minimum 3-D spacing, then speeds, then headings, all from one ChaCha8 stream.
#[cfg(test)]
use super::PinnedUav;
use super::{Scenario, ScenarioError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartState {
    pub pos: [f64; 3],
    pub speed: f64,
    pub heading: f64,
}

/// Draws the start states of every UAV for `seed`: positions in id order, each in its group's
/// box (or `[start]`), at least min_spacing from every UAV placed or pinned before; then every
/// speed, then every heading. A pinned UAV (`[[uav]]`) takes its given state, and its draws are
/// skipped, so a scenario without group boxes and pins draws exactly as it always did.
pub fn generate_starts(s: &Scenario, seed: u64) -> Result<Vec<StartState>, ScenarioError> {
    let n = s.n_uavs();
    let b = &s.start;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let spacing2 = b.min_spacing * b.min_spacing;
    let pin_of = |i: usize| s.pinned.iter().find(|p| p.id as usize == i);
    let group = s.group_of_uavs();
    // Pinned positions first: every drawn one keeps its distance from them.
    let mut placed: Vec<[f64; 3]> = s.pinned.iter().map(|p| p.pos).collect();
    let mut pos: Vec<[f64; 3]> = Vec::with_capacity(n);
    let max_tries = 2000 * n as u64 + 10_000;
    let mut tries = 0u64;
    let draw = |rng: &mut ChaCha8Rng, r: [f64; 2]| if r[1] > r[0] { rng.random_range(r[0]..r[1]) } else { r[0] };
    for (i, &k) in group.iter().enumerate() {
        if let Some(p) = pin_of(i) {
            pos.push(p.pos);
            continue;
        }
        let (bx, by, bz) = s.start_box_of_group(k);
        loop {
            tries += 1;
            if tries > max_tries {
                let place = if s.swarm.groups[k].start.is_some() {
                    format!("its group's box (swarm.groups[{k}].start)")
                } else {
                    "the start box".to_string()
                };
                return Err(ScenarioError::invalid(
                    &s.name,
                    &format!("swarm.groups[{k}]"),
                    format!("could not place UAV {i} {} m from the others in {place}", b.min_spacing),
                ));
            }
            let p = [draw(&mut rng, bx), draw(&mut rng, by), draw(&mut rng, bz)];
            let ok = placed.iter().all(|q| {
                let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                d[0] * d[0] + d[1] * d[1] + d[2] * d[2] >= spacing2
            });
            if ok {
                placed.push(p);
                pos.push(p);
                break;
            }
        }
    }
    let speeds: Vec<f64> = (0..n).map(|_| draw(&mut rng, b.speed)).collect();
    let headings: Vec<f64> = (0..n).map(|_| draw(&mut rng, b.heading)).collect();
    Ok((0..n)
        .map(|i| match pin_of(i) {
            Some(p) => StartState { pos: p.pos, speed: p.speed, heading: p.heading },
            None => StartState { pos: pos[i], speed: speeds[i], heading: headings[i] },
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_are_seeded_spaced_and_inside_the_box() {
        let s = crate::scenario::load("paper").unwrap();
        let a = generate_starts(&s, 7).unwrap();
        assert_eq!(a, generate_starts(&s, 7).unwrap());
        assert_ne!(a, generate_starts(&s, 8).unwrap());
        for (i, p) in a.iter().enumerate() {
            assert!(p.pos[0] >= s.start.x[0] && p.pos[0] <= s.start.x[1]);
            assert!(p.pos[1] >= s.start.y[0] && p.pos[1] <= s.start.y[1]);
            assert!(p.speed >= 14.0 && p.speed <= 18.0);
            assert!(p.heading.abs() <= 0.4);
            for q in &a[..i] {
                let d = ((p.pos[0] - q.pos[0]).powi(2) + (p.pos[1] - q.pos[1]).powi(2) + (p.pos[2] - q.pos[2]).powi(2))
                    .sqrt();
                assert!(d >= s.start.min_spacing);
            }
        }
    }

    fn with_pins_and_a_group_box() -> Scenario {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/paper.toml")).unwrap();
        let text = text.replacen(
            "{ count = 2, types = [\"A\"] },",
            "{ count = 2, types = [\"A\"], start = { x = [-600.0, -500.0], y = [300.0, 400.0], z = [90.0, 110.0] } },",
            1,
        );
        assert!(text.contains("start = { x = [-600.0"), "the group edit matched");
        let text = text + "\n[[uav]]\nid = 5\npos = [10.0, -20.0, 100.0]\nspeed = 16.0\nheading = 0.5\n";
        crate::scenario::parse_str(&text, "pinned.toml").unwrap()
    }

    #[test]
    fn a_group_draws_in_its_own_box_and_a_pinned_uav_starts_where_it_is_told() {
        let s = with_pins_and_a_group_box();
        let a = generate_starts(&s, 3).unwrap();
        assert_eq!(a, generate_starts(&s, 3).unwrap());
        let group = s.group_of_uavs();
        for (i, p) in a.iter().enumerate() {
            if i == 5 {
                assert_eq!(*p, StartState { pos: [10.0, -20.0, 100.0], speed: 16.0, heading: 0.5 });
                continue;
            }
            let (x, y, z) = s.start_box_of_group(group[i]);
            assert!((x[0]..=x[1]).contains(&p.pos[0]) && (y[0]..=y[1]).contains(&p.pos[1]), "UAV {i}: {p:?}");
            assert!((z[0]..=z[1]).contains(&p.pos[2]));
            for q in &a[..i] {
                let d = (0..3).map(|k| (p.pos[k] - q.pos[k]).powi(2)).sum::<f64>().sqrt();
                assert!(d >= s.start.min_spacing, "UAV {i}");
            }
        }
        assert!(a[0].pos[0] <= -500.0 && a[1].pos[0] <= -500.0, "the informed group starts behind");
        // Without them, the draw is the one it always was.
        let plain = crate::scenario::load("paper").unwrap();
        let mut edited = s.clone();
        edited.pinned.clear();
        edited.swarm.groups[0].start = None;
        assert_eq!(generate_starts(&edited, 3).unwrap(), generate_starts(&plain, 3).unwrap());
    }

    #[test]
    fn validation_names_the_offending_group_or_pinned_uav() {
        let err = |s: &Scenario| crate::scenario::validate::validate(s).unwrap_err();
        let base = with_pins_and_a_group_box();
        let types = base.uav_types();
        let groups = base.group_of_uavs();
        for i in 0..base.n_uavs() {
            assert_eq!((base.type_of(i), base.group_of(i)), (Some(types[i]), Some(groups[i])));
        }
        assert_eq!((base.type_of(10), base.group_of(10)), (None, None));
        crate::scenario::validate::validate(&base).unwrap();
        let mut s = base.clone();
        s.pinned.push(PinnedUav { id: 6, pos: [12.0, -20.0, 100.0], speed: 16.0, heading: 0.0 });
        let (field, msg) = err(&s);
        assert_eq!(field, "uav[1].pos");
        assert!(msg.contains("UAV 6 is 2.0 m from UAV 5"), "{msg}");
        let mut s = base.clone();
        s.pinned[0].id = 99;
        assert_eq!(err(&s).0, "uav[0].id");
        let mut s = base.clone();
        s.pinned.push(s.pinned[0].clone());
        assert!(err(&s).1.contains("pinned twice"));
        let mut s = base.clone();
        s.pinned[0].speed = 100.0;
        assert_eq!(err(&s).0, "uav[0].speed");
        let mut s = base.clone();
        let c = s.cylinders[0].clone();
        s.pinned[0].pos = [c.x, c.y, 50.0];
        let (field, msg) = err(&s);
        assert_eq!(field, "uav[0].pos");
        assert!(msg.contains("inside cylinder[0]"), "{msg}");
        let mut s = base.clone();
        s.swarm.groups[0].start.as_mut().unwrap().x = [-600.0, -600.0];
        s.swarm.groups[0].start.as_mut().unwrap().y = [300.0, 300.0];
        s.swarm.groups[0].start.as_mut().unwrap().z = [100.0, 100.0];
        let (field, msg) = err(&s);
        assert_eq!(field, "swarm.groups[0].start");
        assert!(msg.contains("too small for its 2 UAVs"), "{msg}");
        let mut s = base.clone();
        s.swarm.groups[0].start.as_mut().unwrap().z = [120.0, 80.0];
        assert_eq!(err(&s).0, "swarm.groups[0].start.z");
        let mut s = base.clone();
        s.cylinders[0].x = -550.0;
        s.cylinders[0].y = 350.0;
        let (field, msg) = err(&s);
        assert_eq!(field, "cylinder[0]");
        assert!(msg.contains("start box of swarm.groups[0]"), "{msg}");
    }

    #[test]
    fn the_shipped_variants_load_and_start_as_they_say() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/variants");
        let mut names = Vec::new();
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            let s = crate::scenario::load(p.to_str().unwrap()).unwrap();
            let types = s.uav_types();
            let informed: Vec<usize> = s.swarm.informed.iter().map(|&i| i as usize).collect();
            if s.name.ends_with("one-informed") {
                assert_eq!(informed, [0], "{}", s.name);
            }
            if s.name.ends_with("slow-informed") {
                assert!(informed.iter().all(|&i| types[i] == "C"), "{}: the slowest type", s.name);
                assert!(types.iter().enumerate().all(|(i, t)| informed.contains(&i) || *t != "C"));
            }
            for seed in 1..=5 {
                let st = generate_starts(&s, seed).unwrap();
                if s.name.ends_with("informed-behind") {
                    let last_informed = informed.iter().map(|&i| st[i].pos[0]).fold(f64::MIN, f64::max);
                    let first_other =
                        (0..st.len()).filter(|i| !informed.contains(i)).map(|i| st[i].pos[0]).fold(f64::MAX, f64::min);
                    assert!(last_informed + 100.0 <= first_other, "{} seed {seed}: the informed start behind", s.name);
                }
            }
            names.push(s.name);
        }
        names.sort();
        assert_eq!(names.len(), 9, "{names:?}");
    }

    #[test]
    fn a_huge_swarm_is_refused_by_counting_not_by_listing_its_uavs() {
        let mut s = with_pins_and_a_group_box();
        s.swarm.groups[2].count = u32::MAX;
        let (field, msg) = crate::scenario::validate::validate(&s).unwrap_err();
        assert_eq!(field, "start", "{msg}");
        s.swarm.groups[0].count = u32::MAX;
        assert_eq!(crate::scenario::validate::validate(&s).unwrap_err().0, "start");
    }
}
