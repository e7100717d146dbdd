//! The vehicle models the host integrates at dt_sim with the latest command held:
//! the fixed-wing UAV with velocity, heading and altitude hold (docs/model.md §5) and the point mass of
//! Eq. 1.
use columba_model::math::wrap_angle;
use columba_model::trig::{atan2, hypot, sin_cos};

/// The kinematic state of one UAV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UavState {
    pub pos: [f64; 3],
    /// Fixed wing: airspeed V; point mass: |v_h|.
    pub speed: f64,
    /// Fixed wing: ψ; point mass: atan2(v_y, v_x).
    pub heading: f64,
    /// Fixed wing: ż; point mass: v_z.
    pub zdot: f64,
    /// Point mass: the velocity of Eq. 1 (unused for the fixed wing).
    pub vel_pm: [f64; 3],
}

impl UavState {
    /// The velocity vector (fixed wing: V cos ψ, V sin ψ, ż).
    pub fn velocity(&self, point_mass: bool) -> [f64; 3] {
        if point_mass {
            self.vel_pm
        } else {
            let (s, c) = sin_cos(self.heading);
            [self.speed * c, self.speed * s, self.zdot]
        }
    }
}

/// Limits of a UAV type (docs/model.md §7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub v_min: f64,
    pub v_max: f64,
    /// ψ̇_max (rad/s).
    pub turn_rate: f64,
    pub climb_max: f64,
}

/// The autopilot time constants of §5.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Autopilot {
    pub tau_v: f64,
    pub tau_psi: f64,
    pub tau_a: f64,
    pub tau_b: f64,
}

/// One dt step of the fixed-wing model (semi-implicit Euler: the position moves with the updated
/// speed, heading and climb rate):
/// dV/dt = (V_c − V)/τ_V, V ∈ [V_min, V_max];
/// dψ/dt = wrap(ψ_c − ψ)/τ_ψ, |dψ/dt| ≤ ψ̇_max;
/// d²z/dt² = −(1/τ_a + 1/τ_b) ż + (h_c − z)/(τ_a τ_b), |ż| ≤ ż_max;
/// dx/dt = V cos ψ, dy/dt = V sin ψ, dz/dt = ż.
#[inline]
pub fn fixed_wing_step(s: &mut UavState, v_c: f64, psi_c: f64, h_c: f64, lim: &Limits, ap: &Autopilot, dt: f64) {
    s.speed = (s.speed + (v_c - s.speed) / ap.tau_v * dt).clamp(lim.v_min, lim.v_max);
    let dpsi = (wrap_angle(psi_c - s.heading) / ap.tau_psi).clamp(-lim.turn_rate, lim.turn_rate);
    s.heading = wrap_angle(s.heading + dpsi * dt);
    let zdd = -(1.0 / ap.tau_a + 1.0 / ap.tau_b) * s.zdot + (h_c - s.pos[2]) / (ap.tau_a * ap.tau_b);
    s.zdot = (s.zdot + zdd * dt).clamp(-lim.climb_max, lim.climb_max);
    let (sin, cos) = sin_cos(s.heading);
    s.pos[0] += s.speed * cos * dt;
    s.pos[1] += s.speed * sin * dt;
    s.pos[2] += s.zdot * dt;
}

/// One dt step of Eq. 1: m dv/dt = u − k v, dX/dt = v (semi-implicit Euler).
pub fn point_mass_step(s: &mut UavState, u: [f64; 3], mass: f64, damping: f64, dt: f64) {
    for (k, uk) in u.iter().enumerate() {
        s.vel_pm[k] += (uk - damping * s.vel_pm[k]) / mass * dt;
        s.pos[k] += s.vel_pm[k] * dt;
    }
    s.speed = hypot(s.vel_pm[0], s.vel_pm[1]);
    s.heading = atan2(s.vel_pm[1], s.vel_pm[0]);
    s.zdot = s.vel_pm[2];
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const LIM: Limits = Limits { v_min: 12.0, v_max: 25.0, turn_rate: 20.0 * PI / 180.0, climb_max: 5.0 };
    const AP: Autopilot = Autopilot { tau_v: 5.0, tau_psi: 0.75, tau_a: 0.3075, tau_b: 3.85 };

    fn state(speed: f64, heading: f64) -> UavState {
        UavState { pos: [0.0, 0.0, 100.0], speed, heading, zdot: 0.0, vel_pm: [0.0; 3] }
    }

    #[test]
    fn autopilot_limits_are_respected() {
        let mut s = state(20.0, 0.0);
        let mut prev = s;
        for _ in 0..3000 {
            fixed_wing_step(&mut s, 100.0, 3.0, 400.0, &LIM, &AP, 0.01);
            assert!(s.speed <= LIM.v_max && s.speed >= LIM.v_min);
            assert!(wrap_angle(s.heading - prev.heading).abs() <= LIM.turn_rate * 0.01 + 1e-12);
            assert!(s.zdot.abs() <= LIM.climb_max);
            prev = s;
        }
        assert_eq!(s.speed, LIM.v_max);
        assert!((s.heading - 3.0).abs() < 1e-3);
        let mut s = state(20.0, 0.0);
        for _ in 0..3000 {
            fixed_wing_step(&mut s, 0.0, 0.0, 0.0, &LIM, &AP, 0.01);
        }
        assert_eq!(s.speed, LIM.v_min);
    }

    #[test]
    fn speed_follows_the_first_order_lag() {
        // dV/dt = (V_c − V)/τ_V: after one τ_V, 1 − e^{−1} of the step (Euler at dt = 1 ms).
        let mut s = state(14.0, 0.0);
        for _ in 0..5000 {
            fixed_wing_step(&mut s, 24.0, 0.0, 100.0, &LIM, &AP, 0.001);
        }
        assert!((s.speed - (14.0 + 10.0 * (1.0 - (-1.0f64).exp()))).abs() < 5e-3, "{}", s.speed);
    }

    #[test]
    fn heading_wraps_at_pi() {
        // Heading 170°, command −170°: the short way is +20° through ±π.
        let mut s = state(20.0, 170.0 * PI / 180.0);
        fixed_wing_step(&mut s, 20.0, -170.0 * PI / 180.0, 100.0, &LIM, &AP, 0.01);
        assert!(s.heading > 170.0 * PI / 180.0, "turned the long way: {}", s.heading);
        for _ in 0..1000 {
            fixed_wing_step(&mut s, 20.0, -170.0 * PI / 180.0, 100.0, &LIM, &AP, 0.01);
            assert!((-PI..PI).contains(&s.heading));
        }
        assert!((s.heading + 170.0 * PI / 180.0).abs() < 1e-3);
    }

    #[test]
    fn a_setpoint_held_a_fixed_height_away_climbs_at_that_height_over_tau_a_plus_tau_b() {
        // h_c − z held at c: dż/dt = −(1/τ_a + 1/τ_b) ż + c/(τ_a τ_b), so ż → c/(τ_a + τ_b),
        // at most ż_max (the safety rule's climb holds c = ż_max (τ_a + τ_b)).
        let full = LIM.climb_max * (AP.tau_a + AP.tau_b);
        for (c, want) in [
            (2.0 * LIM.climb_max, 2.0 * LIM.climb_max / (AP.tau_a + AP.tau_b)),
            (full, LIM.climb_max),
            (-full, -LIM.climb_max),
            (2.0 * full, LIM.climb_max),
        ] {
            let mut s = state(20.0, 0.0);
            for _ in 0..1000 {
                let h_c = s.pos[2] + c;
                fixed_wing_step(&mut s, 20.0, 0.0, h_c, &LIM, &AP, 0.01);
            }
            assert!((s.zdot - want).abs() < 1e-6, "c = {c}: ż = {} (want {want})", s.zdot);
        }
    }

    #[test]
    fn altitude_hold_settles_at_the_command() {
        let mut s = state(20.0, 0.0);
        for _ in 0..6000 {
            fixed_wing_step(&mut s, 20.0, 0.0, 110.0, &LIM, &AP, 0.01);
        }
        assert!((s.pos[2] - 110.0).abs() < 0.05, "{}", s.pos[2]);
    }

    #[test]
    fn point_mass_has_the_exponential_closed_form() {
        // u = 0: v(t) = v0 e^{−kt/m}.
        let mut s = state(0.0, 0.0);
        s.vel_pm = [10.0, 0.0, 0.0];
        for _ in 0..10_000 {
            point_mass_step(&mut s, [0.0; 3], 1.0, 0.5, 1e-4);
        }
        assert!((s.vel_pm[0] - 10.0 * (-0.5f64).exp()).abs() < 1e-3);
        // u = k v (Eq. 2 with Σf = 0) keeps the velocity.
        let mut s = state(0.0, 0.0);
        s.vel_pm = [3.0, 4.0, 0.0];
        for _ in 0..100 {
            let u = [0.5 * s.vel_pm[0], 0.5 * s.vel_pm[1], 0.5 * s.vel_pm[2]];
            point_mass_step(&mut s, u, 1.0, 0.5, 0.01);
        }
        assert!((s.vel_pm[0] - 3.0).abs() < 1e-12 && (s.speed - 5.0).abs() < 1e-12);
    }
}
