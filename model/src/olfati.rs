//! The flocking baseline of Olfati-Saber, "Flocking for multi-agent dynamic systems: algorithms
//! and theory" (IEEE TAC 51(3), 2006): algorithm 3 (α-agents, obstacle β-agents, a γ-agent), with
//! navigational feedback for the informed agents only. Each function is named after the paper's
//! equation; the parameters are the `[olfati_saber]` table of the scenario.
//!
//! The control input of agent i (the paper's Eq. 59, with the γ term of Eq. 24 for informed i):
//!
//! ```text
//!     u_i = c1α Σ_{j∈N_i} φ_α(‖q_j − q_i‖_σ) n_ij + c2α Σ_{j∈N_i} a_ij(q) (p_j − p_i)
//!         + c1β Σ_{k∈N_i^β} φ_β(‖q̂_k − q_i‖_σ) n̂_ik + c2β Σ_k b_ik(q) (p̂_k − p_i)
//!         − c1γ σ_1(q_i − q_r) − c2γ (p_i − p_r)
//! ```
//!
//! This project's choices, where a fixed-wing UAV in this world asks for one:
//! - The γ-agent sits at the mission target, q_r = T, with p_r = V_ref · (T − q_i)/|T − q_i| (cruise
//!   speed toward T): with p_r = 0 the damping term brakes a UAV that cannot fly below V_min.
//! - A UAV flagged lost is a body to avoid: it enters the α gradient term only where φ_α < 0
//!   (repulsion) and never the velocity consensus.
//! - Vertical cylinders are the paper's spherical obstacles in the horizontal plane (above the
//!   top, the nearest point of the top disc); boxes are the paper's walls (hyperplanes) of the
//!   nearest face, edge or corner. The force is mapped to commands exactly as the pigeon model's
//!   (docs/model.md §6, `model::command`).
use super::command::command_from_force;
use crate::geometry::Obstacle;
use crate::math::{Vec3, v3};
use crate::wire::{Body, Command, FLAG_LOST, OlfatiParams, ViewRef};

/// σ-norm (Eq. 8): ‖z‖_σ = (√(1 + ε‖z‖²) − 1)/ε.
pub fn sigma_norm(z: Vec3, eps: f64) -> f64 {
    sigma_norm_scalar(z.norm(), eps)
}

/// The σ-norm of a vector of length `len`.
pub fn sigma_norm_scalar(len: f64, eps: f64) -> f64 {
    ((1.0 + eps * len * len).sqrt() - 1.0) / eps
}

/// Gradient of the σ-norm (Eq. 9): σ_ε(z) = z/√(1 + ε‖z‖²) = z/(1 + ε‖z‖_σ); n_ij = σ_ε(q_j − q_i).
pub fn sigma_epsilon(z: Vec3, eps: f64) -> Vec3 {
    z / (1.0 + eps * z.norm_squared()).sqrt()
}

/// Bump function (Eq. 10): 1 on [0, h), ½(1 + cos(π(z − h)/(1 − h))) on [h, 1], 0 otherwise.
pub fn bump(z: f64, h: f64) -> f64 {
    if (0.0..h).contains(&z) {
        1.0
    } else if (h..=1.0).contains(&z) {
        0.5 * (1.0 + crate::trig::sin_cos(std::f64::consts::PI * (z - h) / (1.0 - h)).1)
    } else {
        0.0
    }
}

/// σ_1(z) = z/√(1 + z²) (scalar), the sigmoid of φ and φ_β.
pub fn sigma_1(z: f64) -> f64 {
    z / (1.0 + z * z).sqrt()
}

/// σ_1 of a vector: z/√(1 + ‖z‖²) (the γ gradient term of Eq. 24).
pub fn sigma_1_vec(z: Vec3) -> Vec3 {
    z / (1.0 + z.norm_squared()).sqrt()
}

/// The uneven sigmoid (Eq. 15): φ(z) = ½[(a + b) σ_1(z + c) + (a − b)], c = |a − b|/√(4ab).
pub fn uneven_sigmoid(z: f64, a: f64, b: f64) -> f64 {
    let c = (a - b).abs() / (4.0 * a * b).sqrt();
    0.5 * ((a + b) * sigma_1(z + c) + (a - b))
}

/// Action function (Eq. 15): φ_α(z) = ρ_h(z/r_α) φ(z − d_α), z, r_α, d_α in σ-norm units.
pub fn action_alpha(z: f64, r_alpha: f64, d_alpha: f64, h: f64, a: f64, b: f64) -> f64 {
    bump(z / r_alpha, h) * uneven_sigmoid(z - d_alpha, a, b)
}

/// Repulsive action function of β-agents (Eq. 56): φ_β(z) = ρ_h(z/d_β)(σ_1(z − d_β) − 1).
pub fn action_beta(z: f64, d_beta: f64, h: f64) -> f64 {
    bump(z / d_beta, h) * (sigma_1(z - d_beta) - 1.0)
}

/// Spatial adjacency (Eq. 11): a_ij(q) = ρ_h(‖q_j − q_i‖_σ / r_α).
pub fn adjacency(q_ij: Vec3, r_alpha: f64, eps: f64, h: f64) -> f64 {
    bump(sigma_norm(q_ij, eps) / r_alpha, h)
}

/// The smooth collective potential's gradient term and velocity consensus of one neighbour
/// (Eq. 23): φ_α(‖q_j − q_i‖_σ) n_ij and a_ij (p_j − p_i), unscaled by c1α, c2α.
pub fn alpha_terms(q_ij: Vec3, p_ij: Vec3, o: &OlfatiParams) -> (Vec3, Vec3) {
    let (r_a, d_a) = (sigma_norm_scalar(o.r, o.epsilon), sigma_norm_scalar(o.d, o.epsilon));
    let z = sigma_norm(q_ij, o.epsilon);
    let grad = sigma_epsilon(q_ij, o.epsilon) * action_alpha(z, r_a, d_a, o.h_alpha, o.a, o.b);
    let cons = p_ij * adjacency(q_ij, r_a, o.epsilon, o.h_alpha);
    (grad, cons)
}

/// A β-agent: the projection of agent (q, p) on an obstacle's surface (Lemma 4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BetaAgent {
    pub q: Vec3,
    pub p: Vec3,
}

/// β-agent of a sphere of centre y and radius R (Lemma 4(ii)): μ = R/‖q − y‖, a = (q − y)/‖q − y‖,
/// P = I − a aᵀ, q̂ = μ q + (1 − μ) y, p̂ = μ P p.
pub fn beta_agent_sphere(q: Vec3, p: Vec3, y: Vec3, radius: f64) -> BetaAgent {
    let d = q - y;
    let n = d.norm().max(1e-9);
    let mu = radius / n;
    let a = d / n;
    BetaAgent { q: q * mu + y * (1.0 - mu), p: (p - a * a.dot(&p)) * mu }
}

/// β-agent of a hyperplane through y with unit normal a (Lemma 4(i)): P = I − a aᵀ,
/// q̂ = P q + (I − P) y, p̂ = P p.
pub fn beta_agent_wall(q: Vec3, p: Vec3, y: Vec3, a: Vec3) -> BetaAgent {
    let proj = |v: Vec3| v - a * a.dot(&v);
    BetaAgent { q: proj(q) + a * a.dot(&y), p: proj(p) }
}

/// β-agent of a vertical cylinder: its side is the paper's sphere in the horizontal plane (z
/// kept, the vertical velocity kept); above the top, the nearest point of the top disc, as a wall.
pub fn beta_agent_cylinder(q: Vec3, p: Vec3, center: [f64; 2], radius: f64, height: f64) -> BetaAgent {
    let (cx, cy) = (center[0], center[1]);
    let dh = crate::trig::hypot(q.x - cx, q.y - cy);
    if q.z <= height || dh < radius {
        let (qh, ph) = (Vec3::new(q.x, q.y, 0.0), Vec3::new(p.x, p.y, 0.0));
        let b = beta_agent_sphere(qh, ph, Vec3::new(cx, cy, 0.0), radius);
        if q.z <= height {
            return BetaAgent { q: Vec3::new(b.q.x, b.q.y, q.z), p: Vec3::new(b.p.x, b.p.y, p.z) };
        }
        // Above the top disc: the wall z = height.
        return beta_agent_wall(q, p, Vec3::new(q.x, q.y, height), Vec3::z());
    }
    // Above and outside: the nearest point is on the top rim.
    let k = radius / dh;
    let rim = Vec3::new(cx + (q.x - cx) * k, cy + (q.y - cy) * k, height);
    let a = (q - rim).normalize();
    beta_agent_wall(q, p, rim, a)
}

/// β-agent of an axis-aligned box: the wall of the nearest face (outside: of the nearest point of
/// the box, face, edge or corner, with the normal toward q; inside: the nearest face).
pub fn beta_agent_box(q: Vec3, p: Vec3, min: Vec3, max: Vec3) -> BetaAgent {
    let c = Vec3::new(q.x.clamp(min.x, max.x), q.y.clamp(min.y, max.y), q.z.clamp(min.z, max.z));
    let d = q - c;
    if d.norm() > 1e-9 {
        return beta_agent_wall(q, p, c, d.normalize());
    }
    // Inside: the nearest face.
    let mut best = (f64::INFINITY, Vec3::zeros(), Vec3::zeros());
    for axis in 0..3 {
        for (face, sign) in [(min[axis], -1.0), (max[axis], 1.0)] {
            let dist = (q[axis] - face).abs();
            if dist < best.0 {
                let mut y = q;
                y[axis] = face;
                let mut a = Vec3::zeros();
                a[axis] = sign;
                best = (dist, y, a);
            }
        }
    }
    beta_agent_wall(q, p, best.1, best.2)
}

/// The β-agent of an obstacle for agent (q, p).
pub fn beta_agent(o: &Obstacle, q: Vec3, p: Vec3) -> BetaAgent {
    match *o {
        Obstacle::Cylinder { center, radius, height } => {
            beta_agent_cylinder(q, p, [center.x, center.y], radius, height)
        }
        Obstacle::Box { min, max } => beta_agent_box(q, p, min, max),
    }
}

/// The β terms of one obstacle (Eq. 59): φ_β(‖q̂ − q‖_σ) n̂ and b_ik (p̂ − p), unscaled by c1β,
/// c2β; zero beyond r' (the β-neighbourhood, Eq. 57).
pub fn beta_terms(q: Vec3, p: Vec3, b: &BetaAgent, o: &OlfatiParams) -> (Vec3, Vec3) {
    let rel = b.q - q;
    if rel.norm() >= o.r_beta {
        return (Vec3::zeros(), Vec3::zeros());
    }
    let d_b = sigma_norm_scalar(o.d_beta, o.epsilon);
    let z = sigma_norm(rel, o.epsilon);
    let grad = sigma_epsilon(rel, o.epsilon) * action_beta(z, d_b, o.h_beta);
    let cons = (b.p - p) * bump(z / d_b, o.h_beta);
    (grad, cons)
}

/// Navigational feedback toward the γ-agent (q_r, p_r) (Eq. 24): −c1γ σ_1(q − q_r) − c2γ (p − p_r).
pub fn navigational_feedback(q: Vec3, p: Vec3, q_r: Vec3, p_r: Vec3, c1: f64, c2: f64) -> Vec3 {
    -sigma_1_vec(q - q_r) * c1 - (p - p_r) * c2
}

/// The whole control input u_i of algorithm 3 from one UAV's view (before the mapping to commands).
pub fn olfati_force(view: &ViewRef<'_>) -> Vec3 {
    let o = &view.params.olfati;
    let me = &view.own;
    let (q, p) = (v3(me.pos), v3(me.vel));
    let mut grad_a = Vec3::zeros();
    let mut cons_a = Vec3::zeros();
    let within = |b: &&Body| (v3(b.pos) - q).norm() < o.r;
    for b in view.neighbours().iter().filter(within) {
        let (g, c) = alpha_terms(v3(b.pos) - q, v3(b.vel) - p, o);
        if b.has(FLAG_LOST) {
            // A lost UAV: a body to avoid, never a mate to match.
            if g.dot(&(v3(b.pos) - q)) < 0.0 {
                grad_a += g;
            }
        } else {
            grad_a += g;
            cons_a += c;
        }
    }
    let mut grad_b = Vec3::zeros();
    let mut cons_b = Vec3::zeros();
    for w in view.obstacles() {
        let beta = beta_agent(&w.to_obstacle(), q, p);
        let (g, c) = beta_terms(q, p, &beta, o);
        grad_b += g;
        cons_b += c;
    }
    let mut u = grad_a * o.c1_alpha + cons_a * o.c2_alpha + grad_b * o.c1_beta + cons_b * o.c2_beta;
    if view.own_params.informed != 0 {
        let t = v3(view.own_params.target);
        let to_t = t - q;
        let p_r = to_t * (view.params.v_ref / to_t.norm().max(1e-9));
        u += navigational_feedback(q, p, t, p_r, o.c1_gamma, o.c2_gamma);
    }
    u
}

/// One control tick of the baseline: Σf of algorithm 3, mapped to commands as the pigeon model
/// (docs/model.md §6 steps 4–5). The controller state is echoed untouched (mode E, no temporary target).
pub fn control_olfati(view: &ViewRef<'_>, cmd: &mut Command) {
    let force = olfati_force(view);
    cmd.state.mode_h = 0;
    cmd.state.temp_active = 0;
    cmd.activated = 0;
    command_from_force(view, force, cmd, |_, v_c| v_c);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> OlfatiParams {
        OlfatiParams {
            epsilon: 0.1,
            h_alpha: 0.2,
            h_beta: 0.9,
            a: 5.0,
            b: 5.0,
            d: 40.0,
            r: 48.0,
            d_beta: 24.0,
            r_beta: 28.8,
            c1_alpha: 1.0,
            c2_alpha: 1.0,
            c1_beta: 1.0,
            c2_beta: 1.0,
            c1_gamma: 1.0,
            c2_gamma: 1.0,
        }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn sigma_norm_closed_form_and_its_gradient_is_sigma_epsilon() {
        let eps = 0.1;
        // ‖(3, 4, 0)‖ = 5: (√(1 + 2.5) − 1)/0.1.
        let z = Vec3::new(3.0, 4.0, 0.0);
        assert!(close(sigma_norm(z, eps), (3.5f64.sqrt() - 1.0) / 0.1, 1e-14));
        assert_eq!(sigma_norm(Vec3::zeros(), eps), 0.0);
        // Small z: ‖z‖_σ ≈ ‖z‖²/2.
        assert!(close(sigma_norm_scalar(1e-3, eps), 0.5e-6, 1e-6));
        // Numerical gradient of ‖z‖_σ equals σ_ε(z) = z/(1 + ε‖z‖_σ).
        let z = Vec3::new(7.0, -2.0, 1.5);
        let g = sigma_epsilon(z, eps);
        assert!((g - z / (1.0 + eps * sigma_norm(z, eps))).norm() < 1e-14);
        let hstep = 1e-6;
        for k in 0..3 {
            let mut zp = z;
            let mut zm = z;
            zp[k] += hstep;
            zm[k] -= hstep;
            let num = (sigma_norm(zp, eps) - sigma_norm(zm, eps)) / (2.0 * hstep);
            assert!(close(num, g[k], 1e-7), "axis {k}: {num} vs {}", g[k]);
        }
    }

    #[test]
    fn bump_function_is_one_then_a_smooth_cosine_then_zero() {
        let h = 0.2;
        assert_eq!(bump(0.0, h), 1.0);
        assert_eq!(bump(0.19, h), 1.0);
        assert!(close(bump(0.2, h), 1.0, 1e-15));
        assert!(close(bump(0.6, h), 0.5, 1e-15), "midpoint of [h, 1]");
        assert!(bump(1.0, h).abs() < 1e-15);
        assert_eq!(bump(1.01, h), 0.0);
        assert_eq!(bump(-0.1, h), 0.0);
        // Monotone non-increasing on [0, 1].
        let mut prev = 1.0;
        for k in 0..=100 {
            let v = bump(k as f64 / 100.0, h);
            assert!(v <= prev + 1e-15);
            prev = v;
        }
    }

    #[test]
    fn uneven_sigmoid_and_action_function_closed_forms() {
        // a = b: c = 0, φ(z) = a σ_1(z): φ(0) = 0, odd.
        assert_eq!(uneven_sigmoid(0.0, 5.0, 5.0), 0.0);
        assert!(close(uneven_sigmoid(2.0, 5.0, 5.0), 5.0 * 2.0 / 5f64.sqrt(), 1e-14));
        assert!(close(uneven_sigmoid(-2.0, 5.0, 5.0), -uneven_sigmoid(2.0, 5.0, 5.0), 1e-14));
        // a < b: φ(0) = 0 still (the paper's c makes it so); φ → +a at +∞ and −b at −∞.
        let (a, b) = (2.0, 8.0);
        assert!(uneven_sigmoid(0.0, a, b).abs() < 1e-14);
        assert!(close(uneven_sigmoid(1e9, a, b), a, 1e-9));
        assert!(close(uneven_sigmoid(-1e9, a, b), -b, 1e-9));
        // φ_α: zero at d_α, attractive above (below r_α), repulsive below, zero beyond r_α.
        let o = params();
        let (r_a, d_a) = (sigma_norm_scalar(o.r, o.epsilon), sigma_norm_scalar(o.d, o.epsilon));
        assert!(action_alpha(d_a, r_a, d_a, o.h_alpha, o.a, o.b).abs() < 1e-12);
        assert!(action_alpha(d_a + 5.0, r_a, d_a, o.h_alpha, o.a, o.b) > 0.0);
        assert!(action_alpha(d_a - 5.0, r_a, d_a, o.h_alpha, o.a, o.b) < 0.0);
        assert_eq!(action_alpha(r_a * 1.01, r_a, d_a, o.h_alpha, o.a, o.b), 0.0);
        // Closed form at one point: ρ_h(z/r_α) φ(z − d_α).
        let z = 0.5 * (d_a + r_a);
        let want = bump(z / r_a, 0.2) * 5.0 * sigma_1(z - d_a);
        assert!(close(action_alpha(z, r_a, d_a, 0.2, 5.0, 5.0), want, 1e-14));
    }

    #[test]
    fn action_function_is_minus_the_gradient_of_the_pair_potential_numerically() {
        // ψ_α(z) = ∫_{d_α}^{z} φ_α(s) ds; the gradient term of a pair is ∇_{q_i} ψ_α(‖q_j − q_i‖_σ)
        // with the sign of attraction: φ_α n_ij = −∇_{q_i} ψ_α. Check with a numerical integral.
        let o = params();
        let (r_a, d_a) = (sigma_norm_scalar(o.r, o.epsilon), sigma_norm_scalar(o.d, o.epsilon));
        let psi = |z: f64| {
            let n = 4000;
            let hh = (z - d_a) / n as f64;
            (0..n)
                .map(|k| {
                    let s0 = d_a + k as f64 * hh;
                    (action_alpha(s0, r_a, d_a, o.h_alpha, o.a, o.b)
                        + 4.0 * action_alpha(s0 + hh / 2.0, r_a, d_a, o.h_alpha, o.a, o.b)
                        + action_alpha(s0 + hh, r_a, d_a, o.h_alpha, o.a, o.b))
                        * hh
                        / 6.0
                })
                .sum::<f64>()
        };
        let qj = Vec3::new(30.0, 20.0, 3.0);
        let qi = Vec3::new(2.0, -1.0, 0.5);
        let (g, _) = alpha_terms(qj - qi, Vec3::zeros(), &o);
        let step = 1e-4;
        for k in 0..3 {
            let mut a = qi;
            let mut b = qi;
            a[k] += step;
            b[k] -= step;
            let num = -(psi(sigma_norm(qj - a, o.epsilon)) - psi(sigma_norm(qj - b, o.epsilon))) / (2.0 * step);
            assert!(close(num, g[k], 1e-5), "axis {k}: {num} vs {}", g[k]);
        }
    }

    #[test]
    fn adjacency_and_velocity_consensus() {
        let o = params();
        let r_a = sigma_norm_scalar(o.r, o.epsilon);
        let near = Vec3::new(3.0, 0.0, 0.0);
        assert_eq!(adjacency(near, r_a, o.epsilon, o.h_alpha), 1.0);
        assert_eq!(adjacency(Vec3::new(o.r + 0.1, 0.0, 0.0), r_a, o.epsilon, o.h_alpha), 0.0);
        let (_, c) = alpha_terms(near, Vec3::new(1.0, -2.0, 0.5), &o);
        assert_eq!(c, Vec3::new(1.0, -2.0, 0.5));
        // Symmetric: a_ij = a_ji.
        let q = Vec3::new(20.0, 15.0, -4.0);
        assert_eq!(adjacency(q, r_a, o.epsilon, o.h_alpha), adjacency(-q, r_a, o.epsilon, o.h_alpha));
    }

    #[test]
    fn beta_action_is_repulsive_and_vanishes_beyond_d_beta() {
        let d_b = 50.0;
        assert!(action_beta(10.0, d_b, 0.9) < 0.0);
        assert_eq!(action_beta(d_b * 1.001, d_b, 0.9), 0.0);
        assert!(close(action_beta(10.0, d_b, 0.9), sigma_1(10.0 - d_b) - 1.0, 1e-15));
    }

    #[test]
    fn beta_agents_are_projections_on_the_surface() {
        // Sphere (Lemma 4): q̂ on the surface along the ray from the centre; p̂ tangent.
        let y = Vec3::new(10.0, 0.0, 0.0);
        let b = beta_agent_sphere(Vec3::new(10.0, 30.0, 0.0), Vec3::new(5.0, -3.0, 1.0), y, 20.0);
        assert!((b.q - Vec3::new(10.0, 20.0, 0.0)).norm() < 1e-12);
        assert!((b.p - Vec3::new(5.0, 0.0, 1.0) * (20.0 / 30.0)).norm() < 1e-12);
        // Wall: the foot of the perpendicular, tangential velocity.
        let w =
            beta_agent_wall(Vec3::new(1.0, 2.0, 7.0), Vec3::new(1.0, 1.0, 1.0), Vec3::new(0.0, 0.0, 5.0), Vec3::z());
        assert_eq!(w.q, Vec3::new(1.0, 2.0, 5.0));
        assert_eq!(w.p, Vec3::new(1.0, 1.0, 0.0));
        // Cylinder side: horizontal projection at the UAV's altitude.
        let c = beta_agent_cylinder(Vec3::new(100.0, 0.0, 80.0), Vec3::new(-10.0, 2.0, 0.5), [0.0, 0.0], 40.0, 300.0);
        assert!((c.q - Vec3::new(40.0, 0.0, 80.0)).norm() < 1e-12);
        assert!((c.p - Vec3::new(0.0, 2.0 * 0.4, 0.5)).norm() < 1e-12);
        // Box: the nearest face point, its normal component of velocity removed.
        let bx = beta_agent_box(
            Vec3::new(5.0, 20.0, 50.0),
            Vec3::new(1.0, -4.0, 0.0),
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(10.0, 10.0, 100.0),
        );
        assert_eq!(bx.q, Vec3::new(5.0, 10.0, 50.0));
        assert_eq!(bx.p, Vec3::new(1.0, 0.0, 0.0));
        // Inside a box: the nearest face.
        let bi = beta_agent_box(Vec3::new(9.0, 5.0, 50.0), Vec3::zeros(), Vec3::zeros(), Vec3::new(10.0, 10.0, 100.0));
        assert_eq!(bi.q, Vec3::new(10.0, 5.0, 50.0));
    }

    #[test]
    fn beta_terms_push_away_from_the_obstacle() {
        let o = OlfatiParams { d_beta: 60.0, r_beta: 72.0, ..params() };
        let q = Vec3::new(0.0, 0.0, 100.0);
        let b = beta_agent_cylinder(q, Vec3::new(10.0, 0.0, 0.0), [50.0, 0.0], 20.0, 300.0);
        let (g, c) = beta_terms(q, Vec3::new(10.0, 0.0, 0.0), &b, &o);
        assert!(g.x < 0.0 && g.y.abs() < 1e-12, "{g:?}");
        // Head-on: the tangential β velocity is zero, so consensus brakes the normal component.
        assert!(c.x < 0.0);
        let far = beta_agent_cylinder(q, Vec3::zeros(), [200.0, 0.0], 20.0, 300.0);
        assert_eq!(beta_terms(q, Vec3::zeros(), &far, &o), (Vec3::zeros(), Vec3::zeros()));
    }

    #[test]
    fn navigational_feedback_closed_form() {
        let q = Vec3::new(0.0, 0.0, 0.0);
        let qr = Vec3::new(3.0, 4.0, 0.0);
        let f = navigational_feedback(q, Vec3::new(1.0, 0.0, 0.0), qr, Vec3::zeros(), 2.0, 0.5);
        let want = Vec3::new(3.0, 4.0, 0.0) / 26f64.sqrt() * 2.0 - Vec3::new(0.5, 0.0, 0.0);
        assert!((f - want).norm() < 1e-14);
        // At the target with matched velocity: no force.
        assert_eq!(navigational_feedback(qr, Vec3::zeros(), qr, Vec3::zeros(), 2.0, 0.5), Vec3::zeros());
    }
}
