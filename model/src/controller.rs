//! One control tick of one UAV (docs/model.md §6): view in, command out, nothing else.
use super::command::{command_from_force, lead_speed_cap, speed_along};
use super::forces::{
    Approach, Mate, altitude_force, collision_lookahead_term, collision_term, course_update,
    expected_velocity_force_along, formation_term, formation_total, migration_force, obstacle_force,
    obstacle_lookahead_force, obstacle_tangent, rejoin_point, square_bound, target_turn, velocity_alignment,
};
use super::mode::{Triggers, mode_switch};
use super::safety::{
    Aircraft, Craft, MAX_CHECKED, Safety, Setpoint, Traffic, Turning, add_dead_end_wall, guard, vertical_advisory,
};
use super::temp_target::{Sensed, TempTargetParams, update_temp_target};
use crate::geometry::Obstacle;
use crate::math::{Vec2, Vec3, heading_unit, horizontal, v3, wrap_angle};
use crate::trig::atan2;
use crate::wire::{
    Body, Command, DYNAMICS_POINT_MASS, FLAG_LEADER, FLAG_LOST, FLAG_MODE_H, MAX_NEIGHBOURS, MAX_OBSTACLES,
    OVERRIDE_ALTITUDE, OVERRIDE_COURSE, VARIANT_EGALITARIAN, VARIANT_HIERARCHICAL, VARIANT_NO_TEMP_TARGETS,
    VARIANT_OLFATI_SABER, View, ViewRef, rule,
};

/// Runs the pigeon controller on `view` and writes the command (with the updated controller
/// state) into `cmd`. Pure: the same view gives the same command, bit for bit. Stamps and the
/// incarnation are left to the caller.
pub fn control(view: &View, cmd: &mut Command) {
    cmd.state = view.state;
    control_on_state(&view.parts(), cmd);
}

/// [`control`] into a buffer that holds only this UAV's commands, all written by this function,
/// starting from zeros (a command service's shared-memory chunk): an uninformed UAV's state tail
/// (`stall_hist`, `sensed_prev`), zero in the view and in the buffer the whole run, is not copied
/// (see `ControllerState::copy_head_from`). The same command as [`control`], with 1,280 bytes
/// fewer to read and write.
pub fn control_own(view: &View, cmd: &mut Command) {
    cmd.state.copy_from(&view.state, view.own_params.informed != 0);
    control_on_state(&view.parts(), cmd);
}

/// [`control`] for a `cmd` whose `state` already equals the view's state (the in-process
/// simulator reuses its buffers and copies only the part of the state that differs; an agent
/// copies the state out of a batch's record). Of the state, only an informed UAV's controller
/// touches `stall_hist` and `sensed_prev` (docs/model.md §4).
pub fn control_on_state(view: &ViewRef<'_>, cmd: &mut Command) {
    if view.params.variant == VARIANT_OLFATI_SABER {
        return super::olfati::control_olfati(view, cmd);
    }
    let terms = force_terms(view, &mut cmd.state);
    write_command(view, &terms, cmd);
}

/// The force terms of one control tick (docs/model.md §2) and what the command step needs, for
/// tracing which term dominated (`examples/forces.rs`) as well as for the command itself.
#[derive(Debug, Clone, Copy, Default)]
pub struct Terms {
    /// Formation f_f.
    pub f_f: Vec2,
    /// Migration f_t (mission, temporary target or rejoin point), after its rules.
    pub f_t: Vec2,
    /// Obstacles f_o: Eq. 8, look-ahead and tangent.
    pub f_o: Vec2,
    /// Collision avoidance f_c with its look-ahead.
    pub f_c: Vec2,
    /// Neighbour alignment f_a_vn.
    pub f_vn: Vec2,
    /// Expected-velocity alignment f_a_ve (3-D).
    pub f_ve: Vec3,
    /// Altitude hold f_a_he (z).
    pub f_he: f64,
    /// The summed force.
    pub force: Vec3,
    /// The heading's unit vector (cos ψ, sin ψ).
    pub h: Vec2,
    /// H this tick, with leaders in view (the H interaction set is used).
    pub use_h: bool,
    /// Leaders in view.
    pub n_leaders: usize,
    /// Flock neighbours in view.
    pub n_flock: usize,
    /// Mean speed of the flock neighbours (0 with none).
    pub mean_speed: f64,
    /// A temporary target was chosen this tick.
    pub activated: bool,
    /// The point an uninformed UAV steers to under `rejoin`.
    pub rejoin: Option<Vec2>,
}

/// The pigeon controller's forces for `view`, updating `st` (which must start as `view.state`)
/// as [`control`] does. Not for the Olfati-Saber variant.
pub fn force_terms(view: &ViewRef<'_>, st: &mut crate::wire::ControllerState) -> Terms {
    let p = &view.params;
    let me = &view.own;
    let own = &view.own_params;
    let x = v3(me.pos);
    let xh = horizontal(me.pos);
    let v = v3(me.vel);
    let vh = horizontal(me.vel);
    let h = heading_unit(me.heading);
    let informed = own.informed != 0;

    // Sensed obstacles (within R_sense of their surface, 3-D), each surface distance once.
    // (Uninitialised storage: most views sense nothing, and zeroing 64 entries would cost more.)
    let mut sensed_buf = [const { std::mem::MaybeUninit::<Sensed>::uninit() }; MAX_OBSTACLES];
    let mut n_sensed = 0;
    for w in view.obstacles() {
        let o = w.to_obstacle();
        let rho = o.surface_distance(x).rho;
        if rho < own.r_sense {
            sensed_buf[n_sensed].write(Sensed { id: w.id, obstacle: o, rho });
            n_sensed += 1;
        }
    }
    // SAFETY: the first n_sensed entries were written above (view.obstacles() holds at most
    // MAX_OBSTACLES), and MaybeUninit<Sensed> has the layout of Sensed.
    let sensed: &[Sensed] = unsafe { std::slice::from_raw_parts(sensed_buf.as_ptr().cast::<Sensed>(), n_sensed) };
    let obstacles = || sensed.iter().map(|s| s.obstacle);

    // Temporary targets first (§4), so trigger 2 sees this tick's target.
    let mission = horizontal(own.target);
    let mut activated = false;
    if informed {
        let tp = TempTargetParams {
            margin: p.margin,
            r_lim2: p.r_lim2,
            r_arrive: p.r_arrive,
            t_stall: p.t_stall,
            stall_ticks: p.stall_ticks as usize,
            stall_progress: p.stall_progress,
            blocked_penalty: p.blocked_penalty,
            disabled: p.variant == VARIANT_NO_TEMP_TARGETS,
            walk: p.rule(rule::TEMP_TARGET_WALK),
            heading: h,
            turn_radius: me.speed / own.turn_rate,
        };
        activated = update_temp_target(st, xh, mission, sensed, view.tick, view.t, &tp);
    } else {
        st.temp_active = 0;
    }
    let temp_active = st.temp_active != 0;
    let target_h = if temp_active { Vec2::new(st.temp_target[0], st.temp_target[1]) } else { mission };

    // Neighbours and leaders.
    let neighbours = view.neighbours();
    let extra = view.extra_leaders();
    let is_flock = |b: &Body| !b.has(FLAG_LOST);
    let mut n_flock = 0usize;
    let mut sum_dv_all = Vec2::zeros();
    let mut sum_v_all = Vec2::zeros();
    let mut sum_speed = 0.0;
    let mut n_leaders = 0usize;
    let mut sum_v_lead = Vec2::zeros();
    let mut sum_x_lead = Vec2::zeros();
    let mut leader_in_h = false;
    // One pass for the flock and the leader sums (each in view order: neighbours, then the
    // extra leaders).
    for b in neighbours {
        if !is_flock(b) {
            continue;
        }
        let bv = horizontal(b.vel);
        n_flock += 1;
        sum_dv_all += bv - vh;
        sum_v_all += bv;
        sum_speed += b.speed;
        // Whether a neighbour leads is as unpredictable as the ranks: a follower adds +0 to the
        // leader sums instead of a branch (the same bits, as a sum from +0 is never −0).
        let lead = b.has(FLAG_LEADER);
        n_leaders += lead as usize;
        sum_v_lead += keep_if(bv, lead);
        sum_x_lead += keep_if(horizontal(b.pos), lead);
        leader_in_h |= lead & b.has(FLAG_MODE_H);
    }
    for b in extra.iter().filter(|b| is_flock(b)) {
        n_leaders += 1;
        sum_v_lead += horizontal(b.vel);
        sum_x_lead += horizontal(b.pos);
        leader_in_h |= b.has(FLAG_MODE_H);
    }

    // [SCALE] rejoin: remember the leaders; with none in view, an uninformed UAV steers to where
    // they should be now, as an informed UAV steers to its target.
    let rejoin = if p.rule(rule::REJOIN) && !informed {
        if n_leaders > 0 {
            let k = 1.0 / n_leaders as f64;
            let course = Vec2::new(st.lead_mem_vel[0], st.lead_mem_vel[1]);
            let first = st.lead_mem_t < -1e8;
            let c = course_update(course, sum_v_lead * k, p.dt_ctrl, p.rejoin_course_time, first);
            st.lead_mem_t = view.t;
            st.lead_mem_pos = [sum_x_lead.x * k, sum_x_lead.y * k];
            st.lead_mem_vel = [c.x, c.y];
            None
        } else if st.lead_mem_t > -1e8 {
            let pos = Vec2::new(st.lead_mem_pos[0], st.lead_mem_pos[1]);
            let vel = Vec2::new(st.lead_mem_vel[0], st.lead_mem_vel[1]);
            Some(rejoin_point(pos, vel, view.t - st.lead_mem_t, p.rejoin_horizon))
        } else {
            None
        }
    } else {
        None
    };

    // Mode (§3).
    let lead_turn = n_leaders > 0 && wrap_angle(atan2(sum_v_lead.y, sum_v_lead.x) - me.heading).abs() > p.theta_turn;
    let steer_to = if informed { Some(target_h) } else { rejoin };
    let informed_turn = p.rule(rule::INFORMED_TURN_ANGLE)
        && steer_to.is_some_and(|g| {
            let b = g - xh;
            wrap_angle(atan2(b.y, b.x) - me.heading).abs() > p.informed_turn_angle
        });
    let triggers = Triggers {
        obstacle_sensed: n_sensed > 0,
        temp_target: temp_active,
        leader_in_h,
        sudden_turn: lead_turn,
        informed_turn,
    };
    let mut mode_h = mode_switch(triggers, view.t, p.t_hold, &mut st.t_last_trigger);
    match p.variant {
        VARIANT_EGALITARIAN => mode_h = false,
        VARIANT_HIERARCHICAL => mode_h = true,
        _ => {}
    }
    st.mode_h = mode_h as u32;
    let use_h = mode_h && n_leaders > 0;

    // Formation (Eq. 3) over the neighbours, and in H also the leaders outside them; collision
    // avoidance (and its look-ahead) over every body in the view, lost ones included. One pass
    // over the bodies for the three sums, each in view order (neighbours, then extra leaders).
    let with_extra = use_h && p.rule(rule::FORMATION_INCLUDES_LEADERS);
    let attraction =
        if informed && p.rule(rule::INFORMED_ATTRACTION_SCALE) { p.informed_attraction_scale } else { 1.0 };
    let lookahead = p.rule(rule::COLLISION_LOOKAHEAD);
    let horizon = p.collision_lookahead / own.turn_rate;
    let r_safe2 = square_bound(p.r_safe);
    let range2 = square_bound(p.collision_lookahead_range);
    let pair = PairTerms { p, x, vh, attraction, lookahead, horizon, r_safe2, range2 };
    let mut acc = PairSums::default();
    for b in neighbours {
        // (w_H for a leader in H: a select, as whether a neighbour leads is unpredictable.)
        let heavy = use_h & b.has(FLAG_LEADER);
        pair.add(&mut acc, b, is_flock(b).then_some(select(heavy, p.w_h, 1.0)));
    }
    for b in extra {
        pair.add(&mut acc, b, (is_flock(b) && with_extra).then_some(p.w_h));
    }
    let PairSums { sum_f, wsum, mut f_c, f_cl } = acc;
    let f_f = formation_total(sum_f, wsum, p.k_f);
    if lookahead {
        f_c += f_cl;
    }

    // Migration (Eq. 5).
    let f_t = if informed {
        let ft_max = if p.rule(rule::FT_MAX) { Some(p.ft_max) } else { None };
        let f = migration_force(target_h - xh, p.k_t, p.r_lim1, p.target_floor, temp_active, ft_max);
        if p.rule(rule::TARGET_TURN) { target_turn(f, h, p.target_turn_gain) } else { f }
    } else if let Some(g) = rejoin {
        let ft_max = if p.rule(rule::FT_MAX) { Some(p.ft_max) } else { None };
        let f = migration_force(g - xh, p.k_t, p.r_lim1, p.target_floor, false, ft_max);
        if p.rule(rule::TARGET_TURN) { target_turn(f, h, p.target_turn_gain) } else { f }
    } else {
        Vec2::zeros()
    };

    // Obstacles (Eqs. 6–9), look-ahead and tangent.
    let mut f_o = obstacle_force(obstacles(), x, p.k_o, own.r_sense, p.rho_min);
    if p.rule(rule::OBSTACLE_LOOKAHEAD) {
        let len = p.obstacle_lookahead_radii * me.speed / own.turn_rate;
        let one_side = p.rule(rule::LOOKAHEAD_ONE_SIDE).then_some(f_o);
        f_o +=
            obstacle_lookahead_force(obstacles(), xh, h, len, p.obstacle_lookahead_range, p.k_o, p.rho_min, one_side);
    }
    if p.rule(rule::OBSTACLE_TANGENT) {
        let reference = if p.rule(rule::TANGENT_FLOW) {
            let mean_v = if n_flock > 0 { sum_v_all / n_flock as f64 } else { Vec2::zeros() };
            let fr = vh + mean_v;
            fr / fr.norm().max(1e-9)
        } else {
            h
        };
        f_o = obstacle_tangent(f_o, h, reference, p.obstacle_tangent_gain);
    }

    // Alignment.
    let mean_all = if n_flock > 0 { sum_dv_all / n_flock as f64 } else { Vec2::zeros() };
    let mean_lead = use_h.then(|| sum_v_lead / n_leaders as f64 - vh);
    let f_vn = velocity_alignment(mean_all, mean_lead, p.k_vn_e, p.k_vn_h, p.lambda);
    // (h = (cos ψ, sin ψ) of this tick: the same values, computed once.)
    let f_ve = expected_velocity_force_along(v, h, p.k_ve, p.v_ref);
    let f_he = altitude_force(me.pos[2], p.h_ref, p.k_he);

    let fh = f_f + f_c + f_vn + f_t + f_o + f_ve.xy();
    let force = Vec3::new(fh.x, fh.y, f_he + f_ve.z);
    Terms {
        f_f,
        f_t,
        f_o,
        f_c,
        f_vn,
        f_ve,
        f_he,
        force,
        h,
        use_h,
        n_leaders,
        n_flock,
        mean_speed: if n_flock > 0 { sum_speed / n_flock as f64 } else { 0.0 },
        activated,
        rejoin,
    }
}

/// What the pass over the view's bodies needs of UAV i (see [`force_terms`]).
struct PairTerms<'a> {
    p: &'a crate::wire::ControllerParams,
    x: Vec3,
    vh: Vec2,
    attraction: f64,
    lookahead: bool,
    horizon: f64,
    r_safe2: f64,
    range2: f64,
}

/// The sums of that pass, each in view order: formation (Eq. 3) and its weights, collision
/// avoidance and its look-ahead.
#[derive(Default)]
struct PairSums {
    sum_f: Vec2,
    wsum: f64,
    f_c: Vec2,
    f_cl: Vec2,
}

impl PairTerms<'_> {
    /// Adds body `b`; `weight` is Some(w_j) for a body in the formation sum.
    #[inline(always)]
    fn add(&self, acc: &mut PairSums, b: &Body, weight: Option<f64>) {
        let p = self.p;
        let rel3 = v3(b.pos) - self.x;
        if let Some(weight) = weight {
            let rel = rel3.xy();
            let m = Mate { rel, dist: rel.norm(), weight };
            acc.sum_f += formation_term(&m, p.r_desire, p.rho_min, self.attraction);
            acc.wsum += weight;
        }
        if let Some(t) = collision_term(&rel3, p.k_c, p.r_safe, self.r_safe2, p.rho_min) {
            acc.f_c -= t;
        }
        if self.lookahead {
            let a = Approach { rel: rel3, dv: horizontal(b.vel) - self.vh };
            if let Some(t) = collision_lookahead_term(
                &a,
                self.horizon,
                p.k_c,
                p.r_safe,
                p.rho_min,
                p.collision_lookahead_range,
                self.range2,
                p.collision_lookahead_floor,
            ) {
                acc.f_cl -= t;
            }
        }
    }
}

/// `v` if `keep`, else +0, without a branch.
#[inline]
fn keep_if(v: Vec2, keep: bool) -> Vec2 {
    let m = (keep as u64).wrapping_neg();
    Vec2::new(f64::from_bits(v.x.to_bits() & m), f64::from_bits(v.y.to_bits() & m))
}

/// `if c { a } else { b }` without a branch. (x86 selects floats by branching, and LLVM turns
/// bit-mask selects back into such unless the mask's origin is hidden from it.)
#[inline]
fn select(c: bool, a: f64, b: f64) -> f64 {
    let m = std::hint::black_box((c as u64).wrapping_neg());
    f64::from_bits((a.to_bits() & m) | (b.to_bits() & !m))
}

/// Steps 4–6 of docs/model.md §6: the command from the summed force, with the [SCALE] speed rules.
fn write_command(view: &ViewRef<'_>, terms: &Terms, cmd: &mut Command) {
    let p = &view.params;
    let own = &view.own_params;
    let informed = own.informed != 0;
    command_from_force(view, terms.force, cmd, |vd, mut v_c| {
        if p.rule(rule::SPEED_ALONG_HEADING) {
            v_c = speed_along(vd, terms.h, own.v_min, own.v_max);
        }
        if informed && p.rule(rule::LEAD_SPEED_MARGIN) {
            let ms = (terms.n_flock > 0).then_some(terms.mean_speed);
            v_c = lead_speed_cap(v_c, ms, p.lead_speed_margin, own.v_min);
        }
        v_c
    });
    cmd.activated = terms.activated as u32;
    if p.rule(rule::SAFETY) && p.dynamics != DYNAMICS_POINT_MASS {
        apply_safety(view, cmd);
    }
}

/// How long `safety` follows the neighbours on their present course (s).
const SAFETY_TRAFFIC_WINDOW: f64 = 5.0;

/// docs/scale.md `safety`: the speed and heading checked against the sensed obstacles at the
/// UAV's altitude (`model::safety::guard`), replaced where they leave no way out; then the
/// altitude setpoint resolved against the neighbours (`model::safety::vertical_advisory`).
fn apply_safety(view: &ViewRef<'_>, cmd: &mut Command) {
    let p = &view.params;
    let own = &view.own_params;
    let me = &view.own;
    let z = me.pos[2];
    let m = p.safety_margin;
    let in_band = |o: &Obstacle, lo: f64, hi: f64| {
        let bottom = match o {
            Obstacle::Cylinder { .. } => 0.0,
            Obstacle::Box { min, .. } => min.z,
        };
        lo < o.top() + m && hi > bottom - m
    };
    let traffic_separation = 0.5 * p.r_safe;
    // Neighbours within reach of a way out's first seconds.
    let reach2 = (2.0 * SAFETY_TRAFFIC_WINDOW * own.v_max).powi(2);
    let craft = Craft { pos: horizontal(me.pos), heading: me.heading, speed: me.speed };
    let mut near = [Aircraft { pos: Vec3::zeros(), vel: Vec3::zeros(), id: 0 }; MAX_NEIGHBOURS];
    let mut others = [(Vec2::zeros(), Vec2::zeros()); MAX_NEIGHBOURS];
    let (mut n_near, mut k) = (0, 0);
    for b in view.neighbours() {
        let pos = horizontal(b.pos);
        if (pos - craft.pos).norm_squared() >= reach2 {
            continue;
        }
        near[n_near] = Aircraft { pos: v3(b.pos), vel: v3(b.vel), id: b.id };
        n_near += 1;
        if b.flags & FLAG_LOST == 0 {
            others[k] = (pos, horizontal(b.vel));
            k += 1;
        }
    }
    let turning =
        Turning { v_min: own.v_min, v_max: own.v_max, omega: own.turn_rate, tau_v: p.tau_v, tau_psi: p.tau_psi };
    let mut buf = [Obstacle::Cylinder { center: Vec2::zeros(), radius: 0.0, height: 0.0 }; MAX_CHECKED];
    let mut n = 0;
    for w in view.obstacles() {
        let o = w.to_obstacle();
        if in_band(&o, z, z) {
            buf[n] = o;
            n += 1;
        }
    }
    if p.rule(rule::SAFETY_DEAD_END) {
        n = add_dead_end_wall(&mut buf, n, craft.pos, craft.heading, own.r_sense);
    }
    if n == 0 {
        cmd.state.escape_side = 0;
    } else {
        let safety = Safety {
            margin: m,
            horizon: p.safety_horizon,
            turn: p.safety_turn,
            until_opening: p.rule(rule::SAFETY_TURN_OPENING),
            known: if p.rule(rule::SAFETY_UNKNOWN_SLOW) { own.r_sense - m } else { f64::INFINITY },
            phase: view.t.rem_euclid(super::safety::straight_grid(p.safety_horizon)),
            dt: p.dt_ctrl,
            graded: p.rule(rule::SAFETY_GRADED),
        };
        let cand = Setpoint { v_c: cmd.v_c, psi_c: cmd.psi_c };
        let traffic = Traffic { others: &others[..k], separation: traffic_separation, window: SAFETY_TRAFFIC_WINDOW };
        let d = guard(&buf[..n], &traffic, craft, cand, cmd.state.escape_side, &turning, &safety);
        cmd.state.escape_side = d.committed;
        if let Some(sp) = d.setpoint {
            cmd.v_c = sp.v_c;
            cmd.psi_c = sp.psi_c;
            cmd.overridden |= OVERRIDE_COURSE;
        }
    }
    if n_near == 0 {
        return;
    }
    // A conflict: a closest approach below half the separation; resolved to all of it vertically.
    let me_a = Aircraft { pos: v3(me.pos), vel: v3(me.vel), id: me.id };
    let sep = p.safety_separation;
    let Some(a) = vertical_advisory(&me_a, &near[..n_near], 0.5 * sep, sep, SAFETY_TRAFFIC_WINDOW) else {
        return;
    };
    // Not into an obstacle that the present altitude clears.
    let reach = z + a.sense * (sep + m);
    let (lo, hi) = (z.min(reach), z.max(reach));
    if view.obstacles().iter().map(|w| w.to_obstacle()).any(|o| in_band(&o, lo, hi) && !in_band(&o, z, z)) {
        return;
    }
    let h_c = if a.corrective {
        z + a.sense * own.climb_max * (p.tau_a + p.tau_b)
    } else if a.sense > 0.0 {
        cmd.h_c.max(z)
    } else {
        cmd.h_c.min(z)
    };
    if h_c != cmd.h_c {
        cmd.h_c = h_c;
        cmd.overridden |= OVERRIDE_ALTITUDE;
    }
}
