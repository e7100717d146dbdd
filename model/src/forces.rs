//! The force terms of docs/model.md §2, one function per equation (horizontal unless stated).
use crate::geometry::Obstacle;
use crate::math::{Vec2, Vec3, heading_unit, left_normal};

/// A flockmate as seen from UAV i: the inputs of the formation and alignment sums.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mate {
    /// (X^j − X^i)_h.
    pub rel: Vec2,
    /// Horizontal distance |rel|.
    pub dist: f64,
    /// Interaction weight w_j.
    pub weight: f64,
}

/// P_f(d) = ½d² − R_desire²·ln d (Eq. 4).
pub fn formation_potential(d: f64, r_desire: f64) -> f64 {
    0.5 * d * d - r_desire * r_desire * d.ln()
}

/// φ(d) = dP_f/dd = d − R_desire²/d (Eq. 4): repulsive below R_desire, attractive above.
pub fn formation_phi(d: f64, r_desire: f64) -> f64 {
    d - r_desire * r_desire / d
}

/// Formation f_f (Eq. 3): K_f · Σ w_j φ(d_ij) (X^j − X^i)_h / d_ij / Σ w_j, d clamped below by
/// ρ_min. [SCALE] `informed_attraction_scale`: the attractive part (φ > 0) is multiplied by
/// `attraction_scale` (1 for an uninformed UAV or with the rule off).
pub fn formation_force(
    mates: impl IntoIterator<Item = Mate>,
    k_f: f64,
    r_desire: f64,
    rho_min: f64,
    attraction_scale: f64,
) -> Vec2 {
    let mut sum = Vec2::zeros();
    let mut wsum = 0.0;
    for m in mates {
        sum += formation_term(&m, r_desire, rho_min, attraction_scale);
        wsum += m.weight;
    }
    formation_total(sum, wsum, k_f)
}

/// One mate's summand of Eq. 3, w_j φ(d) (X^j − X^i)_h / d (see [`formation_force`]).
#[inline]
pub fn formation_term(m: &Mate, r_desire: f64, rho_min: f64, attraction_scale: f64) -> Vec2 {
    let d = m.dist.max(rho_min);
    let mut phi = formation_phi(d, r_desire);
    if phi > 0.0 {
        phi *= attraction_scale;
    }
    m.rel * (m.weight * phi / d)
}

/// Eq. 3 from its sums: K_f · Σ (terms) / Σ w_j, or zero without mates.
#[inline]
pub fn formation_total(sum: Vec2, wsum: f64, k_f: f64) -> Vec2 {
    if wsum > 0.0 { sum * (k_f / wsum) } else { Vec2::zeros() }
}

/// Migration f_t (Eq. 5, with the [SPEC] `target_floor` and the [SCALE] `ft_max`):
/// K_t · max(|e|, floor) · e for |e| > R_lim1 (always while `to_temporary`), scaled down to at
/// most `ft_max`. `e` = (T_i − X^i)_h.
pub fn migration_force(
    e: Vec2,
    k_t: f64,
    r_lim1: f64,
    target_floor: f64,
    to_temporary: bool,
    ft_max: Option<f64>,
) -> Vec2 {
    let ne = e.norm();
    if ne <= r_lim1 && !to_temporary {
        return Vec2::zeros();
    }
    let f = e * (k_t * ne.max(target_floor));
    match ft_max {
        Some(cap) => {
            let nf = f.norm();
            if nf > cap { f * (cap / nf) } else { f }
        }
        None => f,
    }
}

/// One obstacle's term of Eq. 8: K_o (1/ρ − 1/R_sense) · (X − obs)_h/ρ, ρ clamped below by
/// ρ_min; 0 when ρ ≥ R_sense.
pub fn obstacle_term(obstacle: &Obstacle, x: Vec3, k_o: f64, r_sense: f64, rho_min: f64) -> Vec2 {
    let s = obstacle.surface_distance(x);
    if s.rho >= r_sense {
        return Vec2::zeros();
    }
    let rho = s.rho.max(rho_min);
    s.dir_h * (k_o * (1.0 / rho - 1.0 / r_sense))
}

/// [SCALE] `target_turn_gain` κ_t (docs/scale.md): f_t + κ_t |f_t| max(0, −f̂_t·ĥ) n̂, n̂ the
/// normal of the heading ĥ on the side of f_t (left on a tie). A pull from behind only brakes a
/// fixed-wing UAV, which cannot fly below V_min; turned sideways it turns the UAV (and, in H,
/// its followers) back toward the target.
pub fn target_turn(f_t: Vec2, h: Vec2, gain: f64) -> Vec2 {
    let nf = f_t.norm();
    if nf < 1e-12 {
        return f_t;
    }
    let behind = (-f_t.dot(&h) / nf).max(0.0);
    let cross = h.x * f_t.y - h.y * f_t.x;
    let n = if cross < 0.0 { -left_normal(h) } else { left_normal(h) };
    f_t + n * (gain * nf * behind)
}

/// [SCALE] `rejoin_horizon` (docs/scale.md): where the leaders last seen at `pos` with velocity
/// `vel`, `since` seconds ago, should be now: pos + vel · min(since, horizon). Beyond the horizon
/// the guess stops moving (the flock it lost circles its target somewhere near there).
pub fn rejoin_point(pos: Vec2, vel: Vec2, since: f64, horizon: f64) -> Vec2 {
    pos + vel * since.clamp(0.0, horizon)
}

/// [SCALE] `rejoin_course_time` τ: one control tick dt of the leaders' course,
/// c ← c + (dt/τ)(v − c) (an exponential average of their mean velocity v), started at v.
pub fn course_update(course: Vec2, v: Vec2, dt: f64, tau: f64, first: bool) -> Vec2 {
    if first { v } else { course + (v - course) * (dt / tau).min(1.0) }
}

/// Obstacles f_o (Eqs. 6–9): the sum of [`obstacle_term`] over the sensed obstacles.
pub fn obstacle_force(
    obstacles: impl IntoIterator<Item = Obstacle>,
    x: Vec3,
    k_o: f64,
    r_sense: f64,
    rho_min: f64,
) -> Vec2 {
    obstacles.into_iter().map(|o| obstacle_term(&o, x, k_o, r_sense, rho_min)).sum()
}

/// [SCALE] `obstacle_lookahead_*`: K_o (1/ρ_Q − 1/range) n_Q for each obstacle whose closest
/// point Q on the path X_h → X_h + L·ĥ lies ahead (s* > 0) and within `range` of its surface.
///
/// `one_side` (docs/scale.md, `obstacle_lookahead_one_side`): the Eq. 8 sum f_o. When the terms
/// push to both sides of the heading (the path meets an oblique row of touching cylinders, whose
/// axes lie on either side of it), they act together, Σ K_o (1/ρ_Q − 1/range), along the normal
/// of ĥ on the side f_o points to (on a tie, the side of the plain sum; then the left).
#[allow(clippy::too_many_arguments)]
pub fn obstacle_lookahead_force(
    obstacles: impl IntoIterator<Item = Obstacle>,
    x: Vec2,
    h: Vec2,
    len: f64,
    range: f64,
    k_o: f64,
    rho_min: f64,
    one_side: Option<Vec2>,
) -> Vec2 {
    let mut f = Vec2::zeros();
    let nl = left_normal(h);
    let mut mag = 0.0;
    let (mut left, mut right) = (false, false);
    for o in obstacles {
        let s = o.closest_on_ray(x, h, len);
        if s <= 0.0 {
            continue;
        }
        let q = x + h * s;
        let rho_q = o.footprint_distance(q).max(rho_min);
        if rho_q >= range {
            continue;
        }
        let away = q - o.anchor_h(q);
        let nq = away.norm();
        let n = if nq > 1e-6 { away / nq } else { nl };
        let m = k_o * (1.0 / rho_q - 1.0 / range);
        f += n * m;
        mag += m;
        let lat = n.dot(&nl);
        left |= lat > 0.0;
        right |= lat < 0.0;
    }
    match one_side {
        Some(f8) if left && right => {
            let lat = f8.dot(&nl);
            let side = if lat != 0.0 { lat } else { f.dot(&nl) };
            nl * if side < 0.0 { -mag } else { mag }
        }
        _ => f,
    }
}

/// [SCALE] `obstacle_tangent_gain` κ: f_o + κ |f_o| max(0, −f̂_o·ĥ) t̂, t̂ = f̂_o turned ±90° so
/// that t̂·u ≥ 0 (u = `reference`; on a tie +90°).
pub fn obstacle_tangent(f_o: Vec2, h: Vec2, reference: Vec2, gain: f64) -> Vec2 {
    let nf = f_o.norm();
    let fh = f_o / nf.max(1e-12);
    let t = left_normal(fh);
    let side = t.dot(&reference);
    let sg = if side < 0.0 { -1.0 } else { 1.0 };
    let approach = (-fh.dot(&h)).max(0.0);
    f_o + t * (gain * nf * approach * sg)
}

/// Collision avoidance f_c (docs/model.md §2): K_c Σ (1/D − 1/R_safe)(X^i − X^j)_h/D over UAVs within
/// 3-D distance R_safe, D clamped below by ρ_min. `others` = (X^j − X^i) in 3-D.
pub fn collision_force(others: impl Iterator<Item = Vec3>, k_c: f64, r_safe: f64, rho_min: f64) -> Vec2 {
    let mut f = Vec2::zeros();
    let r_safe2 = square_bound(r_safe);
    for r in others {
        if let Some(t) = collision_term(&r, k_c, r_safe, r_safe2, rho_min) {
            f -= t;
        }
    }
    f
}

/// One UAV's part of [`collision_force`] (to subtract), or `None` beyond R_safe.
/// `r_safe2` = `square_bound(r_safe)`: |r|² ≥ fl(R_safe²) implies |r| ≥ R_safe (sqrt is monotone
/// and sqrt(fl(x²)) = x without underflow), so the square root is taken only for the few within
/// reach.
#[inline]
pub fn collision_term(r: &Vec3, k_c: f64, r_safe: f64, r_safe2: f64, rho_min: f64) -> Option<Vec2> {
    let n2 = r.norm_squared();
    if n2 >= r_safe2 {
        return None;
    }
    let d3 = n2.sqrt();
    if d3 < r_safe {
        let dc = d3.max(rho_min);
        Some(Vec2::new(r.x, r.y) * (k_c * (1.0 / dc - 1.0 / r_safe) / dc))
    } else {
        None
    }
}

/// fl(x²) as a bound b with |r|² ≥ b ⇒ |r| ≥ x, or +∞ (no bound) where x² could underflow.
#[inline]
pub fn square_bound(x: f64) -> f64 {
    if x > 1e-150 { x * x } else { f64::INFINITY }
}

/// One neighbour for the collision look-ahead: relative position and velocity.
#[derive(Debug, Clone, Copy)]
pub struct Approach {
    /// (X^j − X^i), 3-D.
    pub rel: Vec3,
    /// (v^j − v^i)_h.
    pub dv: Vec2,
}

/// [SCALE] `collision_lookahead`: the extra repulsion of the predicted closest approach within
/// `horizon` s: −K_c max(0, g* − g_0) r*/d* with g* = 1/max(d*, floor) − 1/R_safe and
/// g_0 = max(0, 1/D − 1/R_safe), for neighbours within `range` horizontally.
pub fn collision_lookahead_force(
    others: impl Iterator<Item = Approach>,
    horizon: f64,
    k_c: f64,
    r_safe: f64,
    rho_min: f64,
    range: f64,
    floor: f64,
) -> Vec2 {
    let mut f = Vec2::zeros();
    let range2 = square_bound(range);
    for a in others {
        if let Some(t) = collision_lookahead_term(&a, horizon, k_c, r_safe, rho_min, range, range2, floor) {
            f -= t;
        }
    }
    f
}

/// One neighbour's part of [`collision_lookahead_force`] (to subtract), or `None`. `range2` =
/// `square_bound(range)`: as in [`collision_term`], |r|² ≥ fl(range²) implies |r| ≥ range.
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn collision_lookahead_term(
    a: &Approach,
    horizon: f64,
    k_c: f64,
    r_safe: f64,
    rho_min: f64,
    range: f64,
    range2: f64,
    floor: f64,
) -> Option<Vec2> {
    let r = Vec2::new(a.rel.x, a.rel.y);
    let n2 = r.norm_squared();
    if n2 >= range2 || n2.sqrt() >= range {
        return None;
    }
    let w = a.dv;
    let w2 = w.norm_squared();
    let tstar = (-r.dot(&w) / w2.max(1e-9)).clamp(0.0, horizon);
    if tstar <= 0.0 {
        return None;
    }
    let rstar = r + w * tstar;
    let dstar = rstar.norm();
    if dstar >= r_safe {
        return None;
    }
    let d3 = a.rel.norm();
    let g0 = if d3 < r_safe { 1.0 / d3.max(rho_min) - 1.0 / r_safe } else { 0.0 };
    let gstar = 1.0 / dstar.max(floor) - 1.0 / r_safe;
    let extra = (gstar - g0).max(0.0);
    let n = if dstar < 1e-6 { left_normal(w) / w2.max(1e-9).sqrt() } else { rstar / dstar };
    Some(n * (k_c * extra))
}

/// Neighbour velocity alignment f_a_vn (docs/model.md §2–3). Egalitarian: K_vn_E · mean(v^j − v^i)_h
/// over the neighbours. Hierarchical (with leaders): K_vn_H · mean over leaders + λ K_vn_E · mean
/// over all neighbours.
pub fn velocity_alignment(mean_all: Vec2, mean_leaders: Option<Vec2>, k_vn_e: f64, k_vn_h: f64, lambda: f64) -> Vec2 {
    match mean_leaders {
        Some(ml) => ml * k_vn_h + mean_all * (lambda * k_vn_e),
        None => mean_all * k_vn_e,
    }
}

/// Expected-velocity alignment f_a_ve = K_ve (v_ref − v), v_ref = V_ref (cos ψ, sin ψ, 0); 3-D.
pub fn expected_velocity_force(v: Vec3, heading: f64, k_ve: f64, v_ref: f64) -> Vec3 {
    expected_velocity_force_along(v, heading_unit(heading), k_ve, v_ref)
}

/// [`expected_velocity_force`] with the heading given as its unit vector h = (cos ψ, sin ψ).
#[inline]
pub fn expected_velocity_force_along(v: Vec3, h: Vec2, k_ve: f64, v_ref: f64) -> Vec3 {
    (Vec3::new(v_ref * h.x, v_ref * h.y, 0.0) - v) * k_ve
}

/// Altitude hold f_a_he = (0, 0, K_he (h_ref − z)).
pub fn altitude_force(z: f64, h_ref: f64, k_he: f64) -> f64 {
    k_he * (h_ref - z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phi_is_the_derivative_of_the_formation_potential() {
        for &d in &[3.0, 17.5, 40.0, 63.0, 240.0] {
            let h = 1e-5;
            let num = (formation_potential(d + h, 40.0) - formation_potential(d - h, 40.0)) / (2.0 * h);
            assert!((num - formation_phi(d, 40.0)).abs() < 1e-5 * d.max(1.0), "d = {d}");
        }
        assert_eq!(formation_phi(40.0, 40.0), 0.0);
        assert!(formation_phi(30.0, 40.0) < 0.0 && formation_phi(50.0, 40.0) > 0.0);
    }

    #[test]
    fn formation_force_closed_form_and_weights() {
        let m = |x: f64, y: f64, w: f64| Mate { rel: Vec2::new(x, y), dist: (x * x + y * y).sqrt(), weight: w };
        // One mate at 80 m east: K_f φ(80) = 0.1 (80 − 20) = 6 toward it.
        let f = formation_force([m(80.0, 0.0, 1.0)], 0.1, 40.0, 0.5, 1.0);
        assert!((f - Vec2::new(6.0, 0.0)).norm() < 1e-12);
        // Weighted mean: w = 3 on the 80 m mate, 1 on a mate at 20 m north (φ = −60).
        let f = formation_force([m(80.0, 0.0, 3.0), m(0.0, 20.0, 1.0)], 0.1, 40.0, 0.5, 1.0);
        assert!((f - Vec2::new(0.1 * 3.0 * 60.0 / 4.0, 0.1 * -60.0 / 4.0)).norm() < 1e-12);
        // Attraction scaled for an informed UAV, repulsion unchanged.
        let f = formation_force([m(80.0, 0.0, 1.0)], 0.1, 40.0, 0.5, 0.2);
        assert!((f.x - 1.2).abs() < 1e-12);
        let f = formation_force([m(20.0, 0.0, 1.0)], 0.1, 40.0, 0.5, 0.2);
        assert!((f.x + 6.0).abs() < 1e-12);
        assert_eq!(formation_force([], 0.1, 40.0, 0.5, 1.0), Vec2::zeros());
    }

    #[test]
    fn migration_force_is_the_gradient_of_the_cubic_potential() {
        // Without floor or cap: f_t = ∇_e (K_t |e|³/3) = K_t |e| e.
        let pot = |e: Vec2| 1e-5 * e.norm().powi(3) / 3.0;
        let e = Vec2::new(300.0, -120.0);
        let h = 1e-4;
        let gx = (pot(e + Vec2::new(h, 0.0)) - pot(e - Vec2::new(h, 0.0))) / (2.0 * h);
        let gy = (pot(e + Vec2::new(0.0, h)) - pot(e - Vec2::new(0.0, h))) / (2.0 * h);
        let f = migration_force(e, 1e-5, 50.0, 0.0, false, None);
        assert!((f - Vec2::new(gx, gy)).norm() < 1e-7);
        // Off inside R_lim1 of the mission target, on for a temporary one.
        assert_eq!(migration_force(Vec2::new(30.0, 0.0), 1e-5, 50.0, 0.0, false, None), Vec2::zeros());
        assert!(migration_force(Vec2::new(30.0, 0.0), 1e-5, 50.0, 0.0, true, None).x > 0.0);
        // Floor 3000 m and cap 3: 0.03·|e| up to 100 m, 3 beyond.
        let f = migration_force(Vec2::new(80.0, 0.0), 1e-5, 50.0, 3000.0, false, Some(3.0));
        assert!((f.x - 2.4).abs() < 1e-12);
        let f = migration_force(Vec2::new(0.0, 1500.0), 1e-5, 50.0, 3000.0, false, Some(3.0));
        assert!((f.norm() - 3.0).abs() < 1e-12 && f.x.abs() < 1e-12);
    }

    #[test]
    fn target_turn_closed_form() {
        let h = Vec2::new(1.0, 0.0);
        // Straight behind: |f_t| κ to the left (the tie), the braking part kept.
        let f = target_turn(Vec2::new(-3.0, 0.0), h, 2.0);
        assert!((f - Vec2::new(-3.0, 6.0)).norm() < 1e-12);
        // Behind and to the right at 135°: κ |f| cos 45° to the right.
        let ft = Vec2::new(-2.0, -2.0);
        let f = target_turn(ft, h, 2.0);
        let c = 2.0 * ft.norm() * std::f64::consts::FRAC_1_SQRT_2;
        assert!((f - (ft + Vec2::new(0.0, -c))).norm() < 1e-12);
        // Ahead or abeam: unchanged; zero stays zero.
        assert_eq!(target_turn(Vec2::new(1.0, 2.0), h, 2.0), Vec2::new(1.0, 2.0));
        assert_eq!(target_turn(Vec2::new(0.0, -2.0), h, 2.0), Vec2::new(0.0, -2.0));
        assert_eq!(target_turn(Vec2::zeros(), h, 2.0), Vec2::zeros());
    }

    #[test]
    fn rejoin_point_moves_on_then_stops() {
        let p = Vec2::new(100.0, -50.0);
        let v = Vec2::new(18.0, 6.0);
        assert_eq!(rejoin_point(p, v, 0.0, 60.0), p);
        assert!((rejoin_point(p, v, 10.0, 60.0) - Vec2::new(280.0, 10.0)).norm() < 1e-12);
        assert!((rejoin_point(p, v, 600.0, 60.0) - Vec2::new(1180.0, 310.0)).norm() < 1e-12);
    }

    #[test]
    fn course_is_an_exponential_average() {
        let v = Vec2::new(10.0, 0.0);
        assert_eq!(course_update(Vec2::zeros(), v, 0.1, 30.0, true), v);
        // After t = k dt of a constant v from 0: 1 − (1 − dt/τ)^k ≈ 1 − e^(−t/τ).
        let mut c = Vec2::zeros();
        for _ in 0..300 {
            c = course_update(c, v, 0.1, 30.0, false);
        }
        assert!((c.x - 10.0 * (1.0 - (1.0 - 0.1 / 30.0_f64).powi(300))).abs() < 1e-9);
        assert!((c.x - 10.0 * (1.0 - (-1.0_f64).exp())).abs() < 0.01);
    }

    #[test]
    fn obstacle_term_direction_and_profile() {
        let o = Obstacle::Cylinder { center: Vec2::new(0.0, 0.0), radius: 10.0, height: 300.0 };
        for &rho in &[1.0, 20.0, 100.0, 199.0] {
            let x = Vec3::new(0.0, -(10.0 + rho), 100.0);
            let f = obstacle_term(&o, x, 300.0, 200.0, 0.5);
            assert!((f - Vec2::new(0.0, -300.0 * (1.0 / rho - 1.0 / 200.0))).norm() < 1e-9, "ρ = {rho}");
        }
        // Matches the negative gradient of the potential of Eq. 7 (the seed's P_o, with the sign
        // that makes f_o repulsive).
        let p = |rho: f64| -1.0 / rho - 2.0 / 200.0 * rho.ln() + rho / (200.0_f64 * 200.0);
        let rho = 37.0;
        let h = 1e-6;
        let dp = (p(rho + h) - p(rho - h)) / (2.0 * h);
        let f = obstacle_term(&o, Vec3::new(10.0 + rho, 0.0, 100.0), 1.0, 200.0, 0.5);
        // dP_o/dρ = 1/ρ² − 2/(R ρ) + 1/R² = (1/ρ − 1/R)²; Eq. 8 keeps the factor (1/ρ − 1/R).
        assert!((dp - (1.0 / rho - 1.0 / 200.0).powi(2)).abs() < 1e-9);
        assert!((f.x - (1.0 / rho - 1.0 / 200.0)).abs() < 1e-12);
        assert_eq!(obstacle_term(&o, Vec3::new(0.0, 215.0, 100.0), 300.0, 200.0, 0.5), Vec2::zeros());
        // Inside: clamped ρ_min, outward.
        let f = obstacle_term(&o, Vec3::new(3.0, 0.0, 100.0), 300.0, 200.0, 0.5);
        assert!((f.x - 300.0 * (2.0 - 1.0 / 200.0)).abs() < 1e-9 && f.y == 0.0);
    }

    #[test]
    fn lookahead_acts_only_on_a_collision_course() {
        let o = [Obstacle::Cylinder { center: Vec2::new(50.0, 2.0), radius: 10.0, height: 300.0 }];
        let h = Vec2::new(1.0, 0.0);
        let f = obstacle_lookahead_force(o, Vec2::zeros(), h, 60.0, 15.0, 300.0, 0.5, None);
        // Q = (50, 0): 2 m from the axis, inside the cylinder: ρ_Q = ρ_min, pushed to −y.
        assert!((f - Vec2::new(0.0, -300.0 * (2.0 - 1.0 / 15.0))).norm() < 1e-9);
        // Heading away: s* = 0, no term.
        let f = obstacle_lookahead_force(o, Vec2::zeros(), -h, 60.0, 15.0, 300.0, 0.5, None);
        assert_eq!(f, Vec2::zeros());
        // Passing 20 m clear of the surface: no term.
        let o2 = [Obstacle::Cylinder { center: Vec2::new(50.0, 30.0), radius: 10.0, height: 300.0 }];
        assert_eq!(obstacle_lookahead_force(o2, Vec2::zeros(), h, 60.0, 15.0, 300.0, 0.5, None), Vec2::zeros());
    }

    #[test]
    fn lookahead_one_side_joins_terms_that_straddle_the_path() {
        // Two cylinders whose axes lie on either side of the path: the plain terms cancel.
        let c = |x: f64, y: f64| Obstacle::Cylinder { center: Vec2::new(x, y), radius: 10.0, height: 300.0 };
        let row = [c(40.0, 12.0), c(60.0, -12.0)];
        let h = Vec2::new(1.0, 0.0);
        let m = 300.0 * (1.0 / 2.0 - 1.0 / 15.0);
        let plain = obstacle_lookahead_force(row, Vec2::zeros(), h, 80.0, 15.0, 300.0, 0.5, None);
        assert!(plain.norm() < 1e-9, "{plain:?}");
        // One side: both magnitudes along the normal of ĥ on the side of the Eq. 8 sum.
        let f = obstacle_lookahead_force(row, Vec2::zeros(), h, 80.0, 15.0, 300.0, 0.5, Some(Vec2::new(-1.0, 0.5)));
        assert!((f - Vec2::new(0.0, 2.0 * m)).norm() < 1e-9, "{f:?}");
        let f = obstacle_lookahead_force(row, Vec2::zeros(), h, 80.0, 15.0, 300.0, 0.5, Some(Vec2::new(-1.0, -0.5)));
        assert!((f - Vec2::new(0.0, -2.0 * m)).norm() < 1e-9, "{f:?}");
        // Terms on one side only: unchanged.
        let same = [c(40.0, 12.0), c(60.0, 12.0)];
        let a = obstacle_lookahead_force(same, Vec2::zeros(), h, 80.0, 15.0, 300.0, 0.5, None);
        let b = obstacle_lookahead_force(same, Vec2::zeros(), h, 80.0, 15.0, 300.0, 0.5, Some(Vec2::new(0.0, 1.0)));
        assert_eq!(a, b);
        assert!((a - Vec2::new(0.0, -2.0 * m)).norm() < 1e-9);
    }

    #[test]
    fn tangent_term_steers_sideways_only_head_on() {
        let h = Vec2::new(1.0, 0.0);
        let fo = Vec2::new(-2.0, 0.0);
        let f = obstacle_tangent(fo, h, Vec2::new(1.0, 0.1), 2.0);
        assert!((f - Vec2::new(-2.0, 4.0)).norm() < 1e-12);
        let f = obstacle_tangent(fo, h, Vec2::new(1.0, -0.1), 2.0);
        assert!((f - Vec2::new(-2.0, -4.0)).norm() < 1e-12);
        // Tie: +90° (left of f̂_o).
        let f = obstacle_tangent(fo, h, Vec2::new(1.0, 0.0), 2.0);
        assert!((f - Vec2::new(-2.0, -4.0)).norm() < 1e-12);
        // Flying away: unchanged.
        assert_eq!(obstacle_tangent(fo, -h, Vec2::new(-1.0, 0.0), 2.0), fo);
    }

    #[test]
    fn collision_force_closed_form() {
        let f = collision_force([Vec3::new(10.0, 0.0, 0.0)].into_iter(), 300.0, 25.0, 0.5);
        assert!((f.x + 300.0 * (0.1 - 0.04) / 10.0 * 10.0).abs() < 1e-9 && f.y == 0.0);
        assert_eq!(collision_force([Vec3::new(20.0, 0.0, 20.0)].into_iter(), 300.0, 25.0, 0.5), Vec2::zeros());
    }

    #[test]
    fn collision_lookahead_adds_only_the_extra_of_the_closest_approach() {
        // Head-on at 60 m, closing at 20 m/s, offset 5 m: closest approach d* = 5 at t* = 3 s.
        let a = Approach { rel: Vec3::new(60.0, 5.0, 0.0), dv: Vec2::new(-20.0, 0.0) };
        let f = collision_lookahead_force([a].into_iter(), 5.0, 300.0, 25.0, 0.5, 100.0, 1.0);
        assert!((f - Vec2::new(0.0, -300.0 * (1.0 / 5.0 - 1.0 / 25.0))).norm() < 1e-9);
        // Horizon too short to reach the approach: t* = horizon, d* large, nothing.
        let f = collision_lookahead_force([a].into_iter(), 1.0, 300.0, 25.0, 0.5, 100.0, 1.0);
        assert_eq!(f, Vec2::zeros());
        // Separating: nothing.
        let b = Approach { rel: Vec3::new(10.0, 0.0, 0.0), dv: Vec2::new(5.0, 0.0) };
        assert_eq!(collision_lookahead_force([b].into_iter(), 5.0, 300.0, 25.0, 0.5, 100.0, 1.0), Vec2::zeros());
    }

    #[test]
    fn alignment_terms() {
        let all = Vec2::new(1.0, 2.0);
        let lead = Vec2::new(-3.0, 0.5);
        assert_eq!(velocity_alignment(all, None, 0.3, 1.0, 0.3), all * 0.3);
        assert!((velocity_alignment(all, Some(lead), 0.3, 1.0, 0.3) - (lead + all * 0.09)).norm() < 1e-12);
        let f = expected_velocity_force(Vec3::new(10.0, 0.0, 1.0), 0.0, 0.5, 18.0);
        assert!((f - Vec3::new(4.0, 0.0, -0.5)).norm() < 1e-12);
        assert!((altitude_force(90.0, 100.0, 0.2) - 2.0).abs() < 1e-12);
    }
}
