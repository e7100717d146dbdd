//! Seeded start states (docs/model.md §8): positions by sequential rejection in the start box with a
//! minimum 3-D spacing, then speeds, then headings, all from one ChaCha8 stream.
use super::{Scenario, ScenarioError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartState {
    pub pos: [f64; 3],
    pub speed: f64,
    pub heading: f64,
}

/// Draws the start states of every UAV for `seed`.
pub fn generate_starts(s: &Scenario, seed: u64) -> Result<Vec<StartState>, ScenarioError> {
    let n = s.n_uavs();
    let b = &s.start;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let spacing2 = b.min_spacing * b.min_spacing;
    let mut pos: Vec<[f64; 3]> = Vec::with_capacity(n);
    let max_tries = 2000 * n as u64 + 10_000;
    let mut tries = 0u64;
    let draw = |rng: &mut ChaCha8Rng, r: [f64; 2]| if r[1] > r[0] { rng.random_range(r[0]..r[1]) } else { r[0] };
    while pos.len() < n {
        tries += 1;
        if tries > max_tries {
            return Err(ScenarioError::invalid(
                &s.name,
                "start",
                format!("could not place {n} UAVs {} m apart in the start box (placed {})", b.min_spacing, pos.len()),
            ));
        }
        let p = [draw(&mut rng, b.x), draw(&mut rng, b.y), draw(&mut rng, b.z)];
        let ok = pos.iter().all(|q| {
            let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
            d[0] * d[0] + d[1] * d[1] + d[2] * d[2] >= spacing2
        });
        if ok {
            pos.push(p);
        }
    }
    let speeds: Vec<f64> = (0..n).map(|_| draw(&mut rng, b.speed)).collect();
    let headings: Vec<f64> = (0..n).map(|_| draw(&mut rng, b.heading)).collect();
    Ok((0..n).map(|i| StartState { pos: pos[i], speed: speeds[i], heading: headings[i] }).collect())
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
}
