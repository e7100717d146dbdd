//! Value checks run after parsing: each failure names the field, dotted as in the TOML file
//! (`params.dt_ctrl`, `types.A.v_min`, `cylinder[3].radius`), with a one-line message.
//!
//! Order, so that the message is the most specific one: first every field on its own (finite,
//! then sign or bounds), section by section; then the relations within a section (v_min ≤ v_max,
//! dt_ctrl a multiple of dt_sim, ...); then the swarm against the types; last the relations across
//! sections (start box against the swarm size, obstacles against the start box and the target).
use super::{BoxObstacle, Cylinder, Scenario, Toggle};

/// Wire capacity: neighbours a view carries (`wire::MAX_NEIGHBOURS`), the upper bound of k_max.
const MAX_NEIGHBOURS: u32 = 32;
/// The most control ticks a run may have (t_max / dt_ctrl): ten million.
const MAX_TICKS: f64 = 1e7;
/// Wire capacity: extra leaders a view carries (`wire::MAX_LEADERS`), the upper bound of max_leaders.
const MAX_LEADERS: u32 = 64;
/// Wire capacity: control ticks of the Stalled window (`wire::STALL_SLOTS`), the upper bound of
/// round(t_stall / dt_ctrl).
const STALL_SLOTS: f64 = 128.0;
/// dt_ctrl must be an integer multiple of dt_sim within this relative tolerance.
const DT_TOLERANCE: f64 = 1e-9;
/// Start box: the N spheres of diameter min_spacing may fill at most this share of the box grown
/// by min_spacing on each axis (random sequential packing jams well above it).
const START_PACKING: f64 = 0.3;

type Check = Result<(), (String, String)>;

fn fail(field: impl Into<String>, message: impl Into<String>) -> Check {
    Err((field.into(), message.into()))
}

fn finite(field: &str, v: f64) -> Check {
    if v.is_finite() { Ok(()) } else { fail(field, format!("must be a finite number, not {v}")) }
}

fn positive(field: &str, v: f64) -> Check {
    finite(field, v)?;
    if v > 0.0 { Ok(()) } else { fail(field, format!("must be > 0, not {v}")) }
}

fn non_negative(field: &str, v: f64) -> Check {
    finite(field, v)?;
    if v >= 0.0 { Ok(()) } else { fail(field, format!("must be >= 0, not {v}")) }
}

/// An angle in degrees in [0, 180] (larger angles are never exceeded by a wrapped difference).
fn angle_deg(field: &str, v: f64) -> Check {
    non_negative(field, v)?;
    if v <= 180.0 { Ok(()) } else { fail(field, format!("must be at most 180 degrees, not {v}")) }
}

fn toggle(field: &str, t: Toggle, check: fn(&str, f64) -> Check) -> Check {
    match t {
        Toggle::Off => Ok(()),
        Toggle::On(v) => check(field, v),
    }
}

fn finite_all(field: &str, v: &[f64]) -> Check {
    match v.iter().position(|x| !x.is_finite()) {
        Some(k) => fail(field, format!("element {k} must be a finite number, not {}", v[k])),
        None => Ok(()),
    }
}

/// A range `[a, b]` of finite numbers with a ≤ b.
fn range(field: &str, r: [f64; 2]) -> Check {
    finite_all(field, &r)?;
    if r[0] <= r[1] { Ok(()) } else { fail(field, format!("empty range: {} > {}", r[0], r[1])) }
}

fn count_in(field: &str, v: u32, lo: u32, hi: u32, why: &str) -> Check {
    if (lo..=hi).contains(&v) { Ok(()) } else { fail(field, format!("must be in {lo}..={hi} ({why}), not {v}")) }
}

/// A TOML key as it would be written in the file: bare when it can be, else quoted and escaped,
/// so that a field name never spans lines.
fn key(k: &str) -> String {
    if !k.is_empty() && k.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-') {
        k.to_string()
    } else {
        format!("\"{}\"", k.escape_debug())
    }
}

/// Returns `(field, message)` for the first invalid value.
pub(crate) fn validate(s: &Scenario) -> Check {
    mission(s)?;
    start(s)?;
    params(s)?;
    run_length(s)?;
    rules(s)?;
    olfati_saber(s)?;
    types(s)?;
    comm(s)?;
    obstacles(s)?;
    swarm(s)?;
    pinned(s)?;
    start_room(s)?;
    obstacle_placement(s)
}

fn mission(s: &Scenario) -> Check {
    let m = &s.mission;
    finite_all("mission.target", &m.target)?;
    positive("mission.r_arrive", m.r_arrive)?;
    positive("mission.t_max", m.t_max)
}

/// At most [`MAX_TICKS`] control ticks: a run that cannot end is a mistake.
fn run_length(s: &Scenario) -> Check {
    let ticks = (s.mission.t_max / s.params.dt_ctrl).round();
    if ticks > MAX_TICKS {
        return fail("mission.t_max", format!("{} s is {ticks} control ticks: at most {MAX_TICKS}", s.mission.t_max));
    }
    Ok(())
}

fn start(s: &Scenario) -> Check {
    let b = &s.start;
    range("start.x", b.x)?;
    range("start.y", b.y)?;
    range("start.z", b.z)?;
    non_negative("start.min_spacing", b.min_spacing)?;
    range("start.speed", b.speed)?;
    if b.speed[0] < 0.0 {
        return fail("start.speed", format!("speeds must be >= 0, not {}", b.speed[0]));
    }
    range("start.heading", b.heading)
}

fn params(s: &Scenario) -> Check {
    let p = &s.params;
    positive("params.mass", p.mass)?;
    positive("params.damping", p.damping)?;
    positive("params.t_c", p.t_c)?;
    positive("params.t_h", p.t_h)?;
    non_negative("params.k_f", p.k_f)?;
    positive("params.r_desire", p.r_desire)?;
    positive("params.r_comm", p.r_comm)?;
    count_in("params.k_max", p.k_max, 1, MAX_NEIGHBOURS, "wire capacity")?;
    non_negative("params.k_t", p.k_t)?;
    non_negative("params.target_floor", p.target_floor)?;
    positive("params.r_lim1", p.r_lim1)?;
    positive("params.r_lim2", p.r_lim2)?;
    non_negative("params.margin", p.margin)?;
    non_negative("params.k_o", p.k_o)?;
    non_negative("params.k_c", p.k_c)?;
    positive("params.r_safe", p.r_safe)?;
    non_negative("params.k_vn_e", p.k_vn_e)?;
    non_negative("params.k_vn_h", p.k_vn_h)?;
    non_negative("params.lambda", p.lambda)?;
    non_negative("params.k_ve", p.k_ve)?;
    positive("params.v_ref", p.v_ref)?;
    non_negative("params.k_he", p.k_he)?;
    positive("params.h_ref", p.h_ref)?;
    angle_deg("params.theta_turn_deg", p.theta_turn_deg)?;
    non_negative("params.t_hold", p.t_hold)?;
    positive("params.t_stall", p.t_stall)?;
    non_negative("params.stall_progress", p.stall_progress)?;
    non_negative("params.blocked_penalty", p.blocked_penalty)?;
    positive("params.tau_v", p.tau_v)?;
    positive("params.tau_psi", p.tau_psi)?;
    positive("params.tau_a", p.tau_a)?;
    positive("params.tau_b", p.tau_b)?;
    positive("params.dt_sim", p.dt_sim)?;
    positive("params.dt_ctrl", p.dt_ctrl)?;
    positive("params.rho_min", p.rho_min)?;
    positive("params.r_collision", p.r_collision)?;
    non_negative("params.collision_grace", p.collision_grace)?;
    positive("params.w_h", p.w_h)?;
    non_negative("params.spec_target_floor", p.spec_target_floor)?;
    positive("params.spec_w_h", p.spec_w_h)?;

    // Relations between parameters.
    if p.r_safe >= p.r_desire {
        return fail(
            "params.r_safe",
            format!("must be below r_desire (docs/model.md §2: R_safe < R_desire), not {} >= {}", p.r_safe, p.r_desire),
        );
    }
    let ratio = p.dt_ctrl / p.dt_sim;
    let steps = ratio.round();
    if !(steps >= 1.0 && (ratio - steps).abs() <= DT_TOLERANCE * ratio) {
        return fail(
            "params.dt_ctrl",
            format!("must be an integer multiple of dt_sim = {}, not {} ({ratio} steps)", p.dt_sim, p.dt_ctrl),
        );
    }
    let ticks = (p.t_stall / p.dt_ctrl).round();
    if !(1.0..=STALL_SLOTS).contains(&ticks) {
        return fail(
            "params.t_stall",
            format!("must be 1 to {STALL_SLOTS} control ticks (wire capacity), not {ticks} (t_stall / dt_ctrl)"),
        );
    }
    Ok(())
}

fn rules(s: &Scenario) -> Check {
    let r = &s.rules;
    toggle("rules.ft_max", r.ft_max, positive)?;
    toggle("rules.informed_attraction_scale", r.informed_attraction_scale, non_negative)?;
    count_in("rules.max_leaders", r.max_leaders, 1, MAX_LEADERS, "wire capacity")?;
    toggle("rules.informed_turn_angle_deg", r.informed_turn_angle_deg, angle_deg)?;
    toggle("rules.lead_speed_margin", r.lead_speed_margin, non_negative)?;
    toggle("rules.obstacle_tangent_gain", r.obstacle_tangent_gain, non_negative)?;
    toggle("rules.obstacle_lookahead_radii", r.obstacle_lookahead_radii, non_negative)?;
    positive("rules.obstacle_lookahead_range", r.obstacle_lookahead_range)?;
    toggle("rules.collision_lookahead", r.collision_lookahead, non_negative)?;
    positive("rules.collision_lookahead_range", r.collision_lookahead_range)?;
    positive("rules.collision_lookahead_floor", r.collision_lookahead_floor)?;
    toggle("rules.target_turn_gain", r.target_turn_gain, non_negative)?;
    toggle("rules.rejoin_horizon", r.rejoin_horizon, non_negative)?;
    positive("rules.rejoin_course_time", r.rejoin_course_time)?;
    toggle("rules.safety_margin", r.safety_margin, non_negative)?;
    positive("rules.safety_horizon", r.safety_horizon)?;
    positive("rules.safety_turn_deg", r.safety_turn_deg)?;
    non_negative("rules.safety_separation", r.safety_separation)?;
    if r.safety_turn_deg > 360.0 {
        return fail("rules.safety_turn_deg", format!("must be <= 360, not {}", r.safety_turn_deg));
    }
    Ok(())
}

fn olfati_saber(s: &Scenario) -> Check {
    let o = &s.olfati_saber;
    positive("olfati_saber.epsilon", o.epsilon)?;
    for (f, h) in [("olfati_saber.h_alpha", o.h_alpha), ("olfati_saber.h_beta", o.h_beta)] {
        finite(f, h)?;
        if !(0.0..1.0).contains(&h) {
            return fail(f, format!("the bump function needs 0 <= h < 1, not {h}"));
        }
    }
    positive("olfati_saber.a", o.a)?;
    positive("olfati_saber.b", o.b)?;
    positive("olfati_saber.d", o.d)?;
    positive("olfati_saber.r", o.r)?;
    positive("olfati_saber.d_beta", o.d_beta)?;
    positive("olfati_saber.r_beta", o.r_beta)?;
    for (f, c) in [
        ("olfati_saber.c1_alpha", o.c1_alpha),
        ("olfati_saber.c2_alpha", o.c2_alpha),
        ("olfati_saber.c1_beta", o.c1_beta),
        ("olfati_saber.c2_beta", o.c2_beta),
        ("olfati_saber.c1_gamma", o.c1_gamma),
        ("olfati_saber.c2_gamma", o.c2_gamma),
    ] {
        non_negative(f, c)?;
    }
    if o.a > o.b {
        return fail("olfati_saber.a", format!("the uneven sigmoid needs 0 < a <= b, not {} > {}", o.a, o.b));
    }
    if o.r <= o.d {
        return fail("olfati_saber.r", format!("must exceed d (the paper: r = 1.2 d), not {} <= {}", o.r, o.d));
    }
    if o.r_beta < o.d_beta {
        return fail("olfati_saber.r_beta", format!("must be at least d_beta, not {} < {}", o.r_beta, o.d_beta));
    }
    Ok(())
}

fn types(s: &Scenario) -> Check {
    for (name, t) in &s.types {
        let f = |k: &str| format!("types.{}.{k}", key(name));
        positive(&f("v_min"), t.v_min)?;
        positive(&f("v_max"), t.v_max)?;
        positive(&f("turn_rate_deg"), t.turn_rate_deg)?;
        positive(&f("climb_max"), t.climb_max)?;
        positive(&f("r_sense"), t.r_sense)?;
        if t.v_min > t.v_max {
            return fail(f("v_min"), format!("must not exceed v_max: {} > {}", t.v_min, t.v_max));
        }
    }
    Ok(())
}

fn comm(s: &Scenario) -> Check {
    let c = &s.comm;
    finite("comm.loss", c.loss)?;
    if !(0.0..=1.0).contains(&c.loss) {
        return fail("comm.loss", format!("a probability must be in [0, 1], not {}", c.loss));
    }
    // A delay longer than the whole run is a mistake (and would size a history for nothing).
    let run_ticks = (s.mission.t_max / s.params.dt_ctrl).round();
    if f64::from(c.delay_ticks) > run_ticks {
        return fail(
            "comm.delay_ticks",
            format!("{} ticks is longer than the run (t_max / dt_ctrl = {run_ticks} ticks)", c.delay_ticks),
        );
    }
    Ok(())
}

fn obstacles(s: &Scenario) -> Check {
    for (k, c) in s.cylinders.iter().enumerate() {
        finite(&format!("cylinder[{k}].x"), c.x)?;
        finite(&format!("cylinder[{k}].y"), c.y)?;
        positive(&format!("cylinder[{k}].radius"), c.radius)?;
        positive(&format!("cylinder[{k}].height"), c.height)?;
    }
    for (k, b) in s.boxes.iter().enumerate() {
        finite_all(&format!("box[{k}].min"), &b.min)?;
        finite_all(&format!("box[{k}].max"), &b.max)?;
        if let Some(a) = (0..3).find(|&a| b.min[a] >= b.max[a]) {
            return fail(
                format!("box[{k}].min"),
                format!("must be below max on every axis: min[{a}] = {} >= max[{a}] = {}", b.min[a], b.max[a]),
            );
        }
    }
    Ok(())
}

fn swarm(s: &Scenario) -> Check {
    let groups = &s.swarm.groups;
    if groups.is_empty() {
        return fail("swarm.groups", "the swarm has no UAV (no group)");
    }
    for (k, g) in groups.iter().enumerate() {
        if g.count == 0 {
            return fail(format!("swarm.groups[{k}].count"), "a group must have at least one UAV");
        }
        if let Some(b) = &g.start {
            range(&format!("swarm.groups[{k}].start.x"), b.x)?;
            range(&format!("swarm.groups[{k}].start.y"), b.y)?;
            range(&format!("swarm.groups[{k}].start.z"), b.z)?;
        }
        if g.types.is_empty() {
            return fail(format!("swarm.groups[{k}].types"), "empty type list");
        }
        if let Some(t) = g.types.iter().find(|t| !s.types.contains_key(*t)) {
            let known: Vec<String> = s.types.keys().map(|t| key(t)).collect();
            return fail(
                format!("swarm.groups[{k}].types"),
                format!("unknown UAV type {} (the [types] are {})", key(t), known.join(", ")),
            );
        }
    }
    let n = s.n_uavs();
    let informed = &s.swarm.informed;
    if informed.is_empty() {
        return fail("swarm.informed", "no informed UAV: nobody knows the target");
    }
    for (k, &i) in informed.iter().enumerate() {
        if i as usize >= n {
            return fail("swarm.informed", format!("id {i} out of range (the swarm has {n} UAVs, ids 0..{n})"));
        }
        if informed[..k].contains(&i) {
            return fail("swarm.informed", format!("id {i} is listed twice"));
        }
    }
    Ok(())
}

/// Every start box must hold the UAVs drawn in it at min_spacing: N·(π/6)·s³ ≤
/// 0.3·(dx+s)(dy+s)(dz+s), for `[start]` (the UAVs of groups without a box of their own) and for
/// each group's box. Computed divided by s³ so that huge values do not overflow into inf ≤ inf.
fn start_room(s: &Scenario) -> Check {
    let sp = s.start.min_spacing;
    if sp == 0.0 {
        return Ok(());
    }
    // UAVs drawn in group k's box (Some) or in [start] (None): counted, never listed (a swarm's
    // size is not bounded here).
    let in_box = |g: usize, k: Option<usize>| match k {
        Some(k) => g == k,
        None => s.swarm.groups[g].start.is_none(),
    };
    let drawn = |k: Option<usize>| {
        let all: usize =
            (0..s.swarm.groups.len()).filter(|&g| in_box(g, k)).map(|g| s.swarm.groups[g].count as usize).sum();
        let pinned = s.pinned.iter().filter(|p| s.group_of(p.id as usize).is_some_and(|g| in_box(g, k))).count();
        all.saturating_sub(pinned)
    };
    let b = &s.start;
    let boxes = std::iter::once(("start".to_string(), (b.x, b.y, b.z), drawn(None))).chain(
        s.swarm.groups.iter().enumerate().filter_map(|(k, g)| {
            g.start.as_ref().map(|gs| (format!("swarm.groups[{k}].start"), (gs.x, gs.y, gs.z), drawn(Some(k))))
        }),
    );
    for (field, (x, y, z), n) in boxes {
        if n < 2 {
            continue;
        }
        let grown = |r: [f64; 2]| (r[1] - r[0]) / sp + 1.0;
        let room = START_PACKING * grown(x) * grown(y) * grown(z);
        let need = n as f64 * std::f64::consts::PI / 6.0;
        if need > room {
            return fail(
                field,
                format!(
                    "the box is too small for its {n} UAVs {sp} m apart (their spheres would fill {:.0}% of it, at most {:.0}%)",
                    100.0 * START_PACKING * need / room,
                    100.0 * START_PACKING
                ),
            );
        }
    }
    Ok(())
}

/// Pinned UAVs (`[[uav]]`): an id of the swarm, once; a finite position outside every obstacle and
/// min_spacing from every other pinned UAV; a speed within its type's limits; a finite heading.
fn pinned(s: &Scenario) -> Check {
    let n = s.n_uavs();
    for (k, p) in s.pinned.iter().enumerate() {
        let f = |what: &str| format!("uav[{k}].{what}");
        if p.id as usize >= n {
            return fail(f("id"), format!("{} out of range (the swarm has {n} UAVs, ids 0..{n})", p.id));
        }
        if let Some(j) = s.pinned[..k].iter().position(|q| q.id == p.id) {
            return fail(f("id"), format!("UAV {} is pinned twice (also uav[{j}])", p.id));
        }
        finite_all(&f("pos"), &p.pos)?;
        finite(&f("heading"), p.heading)?;
        let t = &s.types[s.type_of(p.id as usize).expect("an id of the swarm")];
        finite(&f("speed"), p.speed)?;
        if !(t.v_min..=t.v_max).contains(&p.speed) {
            return fail(f("speed"), format!("{} m/s is outside its type's {}..={} m/s", p.speed, t.v_min, t.v_max));
        }
        for (j, q) in s.pinned[..k].iter().enumerate() {
            let d = (0..3).map(|a| (p.pos[a] - q.pos[a]).powi(2)).sum::<f64>().sqrt();
            if d < s.start.min_spacing {
                return fail(
                    f("pos"),
                    format!(
                        "UAV {} is {d:.1} m from UAV {} (uav[{j}]), closer than start.min_spacing = {} m",
                        p.id, q.id, s.start.min_spacing
                    ),
                );
            }
        }
        if let Some(c) = s.cylinders.iter().position(|c| cylinder_distance(c, p.pos) <= 0.0) {
            return fail(f("pos"), format!("UAV {} starts inside cylinder[{c}]", p.id));
        }
        if let Some(b) = s.boxes.iter().position(|b| box_distance(b, p.pos) <= 0.0) {
            return fail(f("pos"), format!("UAV {} starts inside box[{b}]", p.id));
        }
    }
    Ok(())
}

/// Horizontal distance from (x, y) to the rectangle `[x0, x1] × [y0, y1]` (0 inside).
fn rect_distance(x: f64, y: f64, rx: [f64; 2], ry: [f64; 2]) -> f64 {
    let dx = (rx[0] - x).max(x - rx[1]).max(0.0);
    let dy = (ry[0] - y).max(y - ry[1]).max(0.0);
    dx.hypot(dy)
}

/// 3-D distance from `p` to the solid cylinder (standing on the ground, z = 0) (0 inside).
fn cylinder_distance(c: &Cylinder, p: [f64; 3]) -> f64 {
    let dh = ((p[0] - c.x).hypot(p[1] - c.y) - c.radius).max(0.0);
    let dz = (-p[2]).max(p[2] - c.height).max(0.0);
    dh.hypot(dz)
}

/// 3-D distance from `p` to the solid box (0 inside).
fn box_distance(b: &BoxObstacle, p: [f64; 3]) -> f64 {
    let d: Vec<f64> = (0..3).map(|a| (b.min[a] - p[a]).max(p[a] - b.max[a]).max(0.0)).collect();
    d[0].hypot(d[1]).hypot(d[2])
}

/// Obstacles must leave the start box free (horizontal footprints) and keep clear of the target:
/// the target neither inside an obstacle nor within r_lim1 of its surface (there f_t is off and
/// f_o pushes away: the informed UAVs could never settle on it).
fn obstacle_placement(s: &Scenario) -> Check {
    let (sx, sy) = (s.start.x, s.start.y);
    let t = s.mission.target;
    let r_lim1 = s.params.r_lim1;
    let near_target = |field: String, d: f64| {
        if d <= 0.0 {
            fail(field, format!("contains the mission target {t:?}"))
        } else if d < r_lim1 {
            fail(field, format!("its surface is {d:.1} m from the mission target, within r_lim1 = {r_lim1} m"))
        } else {
            Ok(())
        }
    };
    let group_boxes: Vec<(usize, [f64; 2], [f64; 2])> =
        s.swarm.groups.iter().enumerate().filter_map(|(k, g)| g.start.as_ref().map(|b| (k, b.x, b.y))).collect();
    for (k, c) in s.cylinders.iter().enumerate() {
        if rect_distance(c.x, c.y, sx, sy) < c.radius {
            return fail(format!("cylinder[{k}]"), "overlaps the start box (horizontal footprints)");
        }
        if let Some(&(g, _, _)) = group_boxes.iter().find(|(_, x, y)| rect_distance(c.x, c.y, *x, *y) < c.radius) {
            return fail(format!("cylinder[{k}]"), format!("overlaps the start box of swarm.groups[{g}]"));
        }
        near_target(format!("cylinder[{k}]"), cylinder_distance(c, t))?;
    }
    for (k, b) in s.boxes.iter().enumerate() {
        let overlaps =
            |x: [f64; 2], y: [f64; 2]| b.min[0] < x[1] && b.max[0] > x[0] && b.min[1] < y[1] && b.max[1] > y[0];
        if overlaps(sx, sy) {
            return fail(format!("box[{k}]"), "overlaps the start box (horizontal footprints)");
        }
        if let Some(&(g, _, _)) = group_boxes.iter().find(|(_, x, y)| overlaps(*x, *y)) {
            return fail(format!("box[{k}]"), format!("overlaps the start box of swarm.groups[{g}]"));
        }
        near_target(format!("box[{k}]"), box_distance(b, t))?;
    }
    Ok(())
}
