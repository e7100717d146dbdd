//! From a scenario to the numbers the controller and the dynamics use.
use crate::scenario::{Scenario, TangentReference, Toggle};
use columba_model::wire::{self, ControllerParams, rule};

/// Which controller the agents run (docs/model.md §3 variants; `--controller`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// The full model: mode switch and temporary targets.
    #[default]
    Pigeon,
    /// Always egalitarian.
    Egalitarian,
    /// Always hierarchical.
    Hierarchical,
    /// The full switch without temporary targets.
    NoTempTargets,
    /// The Olfati-Saber (2006) flocking baseline (`model::olfati`).
    OlfatiSaber,
}

impl Variant {
    pub fn wire(self) -> u32 {
        match self {
            Variant::Pigeon => wire::VARIANT_PIGEON,
            Variant::Egalitarian => wire::VARIANT_EGALITARIAN,
            Variant::Hierarchical => wire::VARIANT_HIERARCHICAL,
            Variant::NoTempTargets => wire::VARIANT_NO_TEMP_TARGETS,
            Variant::OlfatiSaber => wire::VARIANT_OLFATI_SABER,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Variant::Pigeon => "pigeon",
            Variant::Egalitarian => "egalitarian",
            Variant::Hierarchical => "hierarchical",
            Variant::NoTempTargets => "no-temp-targets",
            Variant::OlfatiSaber => "olfati-saber",
        }
    }
}

/// The swarm-wide controller parameters of a scenario.
pub fn controller_params(s: &Scenario, variant: Variant) -> ControllerParams {
    let p = &s.params;
    let r = &s.rules;
    let mut rules = 0;
    let mut on = |t: Toggle, bit: u32| {
        if let Toggle::On(v) = t {
            rules |= bit;
            v
        } else {
            0.0
        }
    };
    let ft_max = on(r.ft_max, rule::FT_MAX);
    let informed_attraction_scale = on(r.informed_attraction_scale, rule::INFORMED_ATTRACTION_SCALE);
    let informed_turn_angle = on(r.informed_turn_angle_deg, rule::INFORMED_TURN_ANGLE).to_radians();
    let lead_speed_margin = on(r.lead_speed_margin, rule::LEAD_SPEED_MARGIN);
    let obstacle_tangent_gain = on(r.obstacle_tangent_gain, rule::OBSTACLE_TANGENT);
    let obstacle_lookahead_radii = on(r.obstacle_lookahead_radii, rule::OBSTACLE_LOOKAHEAD);
    let collision_lookahead = on(r.collision_lookahead, rule::COLLISION_LOOKAHEAD);
    let target_turn_gain = on(r.target_turn_gain, rule::TARGET_TURN);
    let rejoin_horizon = on(r.rejoin_horizon, rule::REJOIN);
    let safety_margin = on(r.safety_margin, rule::SAFETY);
    if r.formation_includes_leaders {
        rules |= rule::FORMATION_INCLUDES_LEADERS;
    }
    if r.speed_along_heading {
        rules |= rule::SPEED_ALONG_HEADING;
    }
    if r.temp_target_walk {
        rules |= rule::TEMP_TARGET_WALK;
    }
    if r.safety_dead_end {
        rules |= rule::SAFETY_DEAD_END;
    }
    if r.safety_turn_opening {
        rules |= rule::SAFETY_TURN_OPENING;
    }
    if r.safety_unknown_slow {
        rules |= rule::SAFETY_UNKNOWN_SLOW;
    }
    if r.safety_graded {
        rules |= rule::SAFETY_GRADED;
    }
    if r.obstacle_lookahead_one_side {
        rules |= rule::LOOKAHEAD_ONE_SIDE;
    }
    if r.obstacle_tangent_reference == TangentReference::Flow {
        rules |= rule::TANGENT_FLOW;
    }
    ControllerParams {
        mass: p.mass,
        damping: p.damping,
        t_c: p.t_c,
        t_h: p.t_h,
        k_f: p.k_f,
        r_desire: p.r_desire,
        r_comm: p.r_comm,
        k_t: p.k_t,
        target_floor: p.target_floor,
        r_lim1: p.r_lim1,
        r_lim2: p.r_lim2,
        margin: p.margin,
        k_o: p.k_o,
        k_c: p.k_c,
        r_safe: p.r_safe,
        k_vn_e: p.k_vn_e,
        k_vn_h: p.k_vn_h,
        lambda: p.lambda,
        k_ve: p.k_ve,
        v_ref: p.v_ref,
        k_he: p.k_he,
        h_ref: p.h_ref,
        theta_turn: p.theta_turn_deg.to_radians(),
        t_hold: p.t_hold,
        t_stall: p.t_stall,
        stall_progress: p.stall_progress,
        blocked_penalty: p.blocked_penalty,
        dt_ctrl: p.dt_ctrl,
        rho_min: p.rho_min,
        r_arrive: s.mission.r_arrive,
        w_h: p.w_h,
        ft_max,
        informed_attraction_scale,
        informed_turn_angle,
        lead_speed_margin,
        obstacle_tangent_gain,
        obstacle_lookahead_radii,
        obstacle_lookahead_range: r.obstacle_lookahead_range,
        collision_lookahead,
        collision_lookahead_range: r.collision_lookahead_range,
        collision_lookahead_floor: r.collision_lookahead_floor,
        target_turn_gain,
        rejoin_horizon,
        rejoin_course_time: r.rejoin_course_time,
        safety_margin,
        safety_horizon: r.safety_horizon,
        safety_turn: r.safety_turn_deg.to_radians(),
        safety_separation: r.safety_separation,
        tau_v: p.tau_v,
        tau_psi: p.tau_psi,
        tau_a: p.tau_a,
        tau_b: p.tau_b,
        rules,
        variant: variant.wire(),
        dynamics: match s.dynamics {
            crate::scenario::Dynamics::FixedWing => wire::DYNAMICS_FIXED_WING,
            crate::scenario::Dynamics::PointMass => wire::DYNAMICS_POINT_MASS,
        },
        stall_ticks: (p.t_stall / p.dt_ctrl).round().clamp(1.0, wire::STALL_SLOTS as f64) as u32,
        olfati: olfati_params(&s.olfati_saber),
    }
}

/// The `[olfati_saber]` table as the baseline controller reads it.
pub fn olfati_params(o: &crate::scenario::OlfatiSaber) -> wire::OlfatiParams {
    wire::OlfatiParams {
        epsilon: o.epsilon,
        h_alpha: o.h_alpha,
        h_beta: o.h_beta,
        a: o.a,
        b: o.b,
        d: o.d,
        r: o.r,
        d_beta: o.d_beta,
        r_beta: o.r_beta,
        c1_alpha: o.c1_alpha,
        c2_alpha: o.c2_alpha,
        c1_beta: o.c1_beta,
        c2_beta: o.c2_beta,
        c1_gamma: o.c1_gamma,
        c2_gamma: o.c2_gamma,
    }
}

/// Ranks (1 = top): informed first by id, then by R_sense (larger first), then by id.
pub fn ranks(r_sense: &[f64], informed: &[bool]) -> Vec<u32> {
    let n = r_sense.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| {
        let ka = if informed[a] { a } else { 0 };
        let kb = if informed[b] { b } else { 0 };
        (!informed[a]).cmp(&!informed[b]).then(ka.cmp(&kb)).then(r_sense[b].total_cmp(&r_sense[a])).then(a.cmp(&b))
    });
    let mut rank = vec![0u32; n];
    for (k, &i) in order.iter().enumerate() {
        rank[i] = k as u32 + 1;
    }
    rank
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_follow_informed_then_sensing_then_id() {
        let rs = [150.0, 120.0, 200.0, 150.0, 200.0];
        let inf = [false, false, false, true, false];
        assert_eq!(ranks(&rs, &inf), vec![4, 5, 2, 1, 3]);
    }
}
