//! From forces to commands (docs/model.md §6, steps 4–6) and Eq. 2's damping cancellation.
use crate::math::{Vec2, Vec3, heading_unit, v3};
use crate::trig::atan2;
use crate::wire::{Command, DYNAMICS_POINT_MASS, ViewRef, WIRE_VERSION};

/// Step 4: propagate Eq. 1 (with u of Eq. 2, whose k·v cancels the damping) over T_c:
/// v_d = v + (T_c/m) Σf.
pub fn desired_velocity(v: Vec3, force: Vec3, t_c: f64, mass: f64) -> Vec3 {
    v + force * (t_c / mass)
}

/// Fixed-wing setpoints (step 5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoints {
    pub v_c: f64,
    pub psi_c: f64,
    pub h_c: f64,
}

/// Step 5: V_c = clamp(|v_d,h|, V_min, V_max), ψ_c = atan2(v_d,y, v_d,x),
/// h_c = z + clamp(v_d,z, ±ż_max)·T_h.
pub fn fixed_wing_setpoints(v_d: Vec3, z: f64, v_min: f64, v_max: f64, climb_max: f64, t_h: f64) -> Setpoints {
    Setpoints {
        v_c: v_d.xy().norm().clamp(v_min, v_max),
        psi_c: atan2(v_d.y, v_d.x),
        h_c: z + v_d.z.clamp(-climb_max, climb_max) * t_h,
    }
}

/// The horizon a fixed-wing command's altitude is checked over, |h_c − z| ≤ ż_max · it: T_h, or
/// τ_a + τ_b where longer (held that far away, the altitude autopilot climbs at ż_max, as the
/// safety rule's climb does).
pub fn climb_horizon(t_h: f64, tau_a: f64, tau_b: f64) -> f64 {
    t_h.max(tau_a + tau_b)
}

/// docs/scale.md `speed_along_heading`: V_c = clamp(v_d,h · ĥ, V_min, V_max), the desired
/// velocity's component along the heading ψ instead of its magnitude. A hard turn command (v_d
/// across or behind the heading) then slows the UAV, so it turns on a tighter circle
/// (V/ψ̇_max), instead of speeding it up to V_max.
pub fn speed_along_heading(v_d: Vec3, heading: f64, v_min: f64, v_max: f64) -> f64 {
    speed_along(v_d, heading_unit(heading), v_min, v_max)
}

/// [`speed_along_heading`] with the heading given as its unit vector ĥ = (cos ψ, sin ψ).
#[inline]
pub fn speed_along(v_d: Vec3, h: Vec2, v_min: f64, v_max: f64) -> f64 {
    (v_d.x * h.x + v_d.y * h.y).clamp(v_min, v_max)
}

/// Step 6 [SCALE] `lead_speed_margin`: an informed UAV caps V_c at the mean speed of its view's
/// neighbours plus the margin, never below V_min; no neighbours, no cap.
pub fn lead_speed_cap(v_c: f64, neighbour_mean_speed: Option<f64>, margin: f64, v_min: f64) -> f64 {
    match neighbour_mean_speed {
        Some(ms) => v_c.min(ms + margin).max(v_min),
        None => v_c,
    }
}

/// Eq. 2: u = Σf + k v (per axis), so that m dv/dt = u − k v = Σf.
pub fn point_mass_input(force: Vec3, v: Vec3, damping: f64) -> Vec3 {
    force + v * damping
}

/// docs/model.md §6 steps 4–5 for any controller: the command's header and the summed force mapped to
/// the inputs of the view's dynamics (point mass: u; fixed wing: V_c, ψ_c, h_c).
/// `adjust_speed(v_d, V_c)` may change the fixed-wing speed command (the pigeon model's [SCALE]
/// rules); `activated` and the controller state are the caller's.
pub fn command_from_force(
    view: &ViewRef<'_>,
    force: Vec3,
    cmd: &mut Command,
    adjust_speed: impl FnOnce(Vec3, f64) -> f64,
) {
    let p = &view.params;
    let me = &view.own;
    let own = &view.own_params;
    let v = v3(me.vel);
    cmd.version = WIRE_VERSION;
    cmd.uav = view.uav;
    cmd.tick = view.tick;
    cmd.incarnation = view.incarnation;
    cmd.kind = p.dynamics;
    cmd.recv_stamp_ns = 0;
    cmd.send_stamp_ns = 0;
    cmd.overridden = 0;
    cmd.force = [force.x, force.y, force.z];
    if p.dynamics == DYNAMICS_POINT_MASS {
        let u = point_mass_input(force, v, p.damping);
        cmd.u = [u.x, u.y, u.z];
        (cmd.v_c, cmd.psi_c, cmd.h_c) = (0.0, 0.0, 0.0);
    } else {
        cmd.u = [0.0; 3];
        let vd = desired_velocity(v, force, p.t_c, p.mass);
        let sp = fixed_wing_setpoints(vd, me.pos[2], own.v_min, own.v_max, own.climb_max, p.t_h);
        cmd.v_c = adjust_speed(vd, sp.v_c);
        cmd.psi_c = sp.psi_c;
        cmd.h_c = sp.h_c;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_climb_horizon_is_the_longer_of_t_h_and_tau_a_plus_tau_b() {
        assert_eq!(climb_horizon(2.0, 0.3075, 3.85), 0.3075 + 3.85);
        assert_eq!(climb_horizon(5.0, 0.5, 1.5), 5.0);
    }

    #[test]
    fn damping_cancellation_of_eq_2() {
        let v = Vec3::new(12.0, -3.0, 0.5);
        let f = Vec3::new(1.5, 2.0, -0.25);
        let u = point_mass_input(f, v, 0.5);
        // m dv/dt = u − k v must equal Σf exactly.
        assert!(((u - v * 0.5) - f).norm() < 1e-15);
        let vd = desired_velocity(v, f, 2.0, 1.0);
        assert!((vd - (v + f * 2.0)).norm() < 1e-15);
    }

    #[test]
    fn setpoints_respect_the_autopilot_limits() {
        let s = fixed_wing_setpoints(Vec3::new(40.0, 0.0, 10.0), 100.0, 12.0, 25.0, 5.0, 2.0);
        assert_eq!(s.v_c, 25.0);
        assert_eq!(s.h_c, 110.0);
        let s = fixed_wing_setpoints(Vec3::new(-1.0, -1.0, -10.0), 100.0, 12.0, 25.0, 5.0, 2.0);
        assert_eq!(s.v_c, 12.0);
        assert_eq!(s.h_c, 90.0);
        assert!((s.psi_c + 0.75 * std::f64::consts::PI).abs() < 1e-12);
    }

    #[test]
    fn speed_along_heading_slows_hard_turns() {
        use std::f64::consts::FRAC_PI_2;
        // Along the heading: the magnitude, clamped as before.
        assert_eq!(speed_along_heading(Vec3::new(18.0, 0.0, 3.0), 0.0, 12.0, 25.0), 18.0);
        assert_eq!(speed_along_heading(Vec3::new(40.0, 0.0, 0.0), 0.0, 12.0, 25.0), 25.0);
        // At 60°: half the magnitude.
        let a = 60f64.to_radians();
        let vd = Vec3::new(40.0 * a.cos(), 40.0 * a.sin(), 0.0);
        assert!((speed_along_heading(vd, 0.0, 12.0, 25.0) - 20.0).abs() < 1e-9);
        // Across or behind the heading: V_min (|v_d| would command V_max).
        assert_eq!(speed_along_heading(Vec3::new(0.0, 200.0, 0.0), 0.0, 12.0, 25.0), 12.0);
        assert_eq!(speed_along_heading(Vec3::new(-30.0, 5.0, 0.0), 0.0, 12.0, 25.0), 12.0);
        assert_eq!(speed_along_heading(Vec3::new(0.0, 20.0, 0.0), FRAC_PI_2, 12.0, 25.0), 20.0);
        assert_eq!(fixed_wing_setpoints(Vec3::new(0.0, 200.0, 0.0), 100.0, 12.0, 25.0, 5.0, 2.0).v_c, 25.0);
    }

    #[test]
    fn lead_cap() {
        assert_eq!(lead_speed_cap(25.0, Some(15.0), 2.0, 14.0), 17.0);
        assert_eq!(lead_speed_cap(25.0, Some(10.0), 2.0, 14.0), 14.0);
        assert_eq!(lead_speed_cap(25.0, None, 2.0, 14.0), 25.0);
        assert_eq!(lead_speed_cap(15.0, Some(20.0), 2.0, 14.0), 15.0);
    }
}
