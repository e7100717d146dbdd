//! The [SCALE] `safety` rule (docs/scale.md): a fixed-wing command is kept only if it leaves the
//! UAV a way out of every sensed obstacle, and otherwise replaced by the escape.
//!
//! A *way out* from a state (position X, heading ψ, speed V) is a manoeuvre within the UAV's own
//! limits: hold ψ for t_s = 0 or up to T (on a grid of T/16 fixed in world time) while slowing to
//! V_min (V_c = V_min), then turn at ψ̇_max to one side, still slowing, for `turn` (180° by
//! default, heading back; 360°: the UAV could circle there), and with `safety_turn_opening` on
//! while the turn still closes on an obstacle.
//! It is free when the straight part and the turn, sampled every 10°, keep `margin` from every
//! sensed obstacle's footprint.
//!
//! [`guard`], in order: keeps the controller's command when one control tick after it a way out
//! is still free (with `safety_unknown_slow`, one within R_sense − margin of the UAV, where every
//! obstacle is sensed; one free only beyond slows the command to V_min); else the same command
//! at V_min when that keeps one; else, while the present
//! state still has one, flies the earliest (turning now, or holding the heading and slowing),
//! preferring one that also keeps clear of the neighbours on their present course ([`Traffic`]),
//! and with `safety_graded`, where none keeps the margin, the earliest that keeps half of it, else
//! one outside every footprint; and when none is left, turns to the side of the last way out
//! while 30° of it is clear, else to the side with more free arc.
use crate::geometry::Obstacle;
use crate::math::{Vec2, Vec3, heading_unit, left_normal, wrap_angle};
use std::f64::consts::{FRAC_PI_2, TAU};

/// The turning limits of one UAV and the autopilot time constants (docs/model.md §5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Turning {
    pub v_min: f64,
    pub v_max: f64,
    /// ψ̇_max (rad/s).
    pub omega: f64,
    pub tau_v: f64,
    pub tau_psi: f64,
}

/// The rule's parameters (scenario `[rules]`: `safety_margin`, `safety_horizon`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Safety {
    /// Clearance a way out keeps from every obstacle's footprint (m).
    pub margin: f64,
    /// T: the longest straight part of a way out (s).
    pub horizon: f64,
    /// The turn a way out must fly clear (rad).
    pub turn: f64,
    /// `safety_turn_opening`: the turn is followed on while it still closes on an obstacle.
    pub until_opening: bool,
    /// World time since the last point of the straight parts' grid at the present state (s; see
    /// [`way_out`]).
    pub phase: f64,
    /// `safety_unknown_slow`: how far from the UAV obstacles are known (R_sense − margin; ∞ off).
    pub known: f64,
    /// The control period: a command is held this long before the next (s).
    pub dt: f64,
    /// `safety_graded`: with no way out that keeps `margin`, the escape takes one that keeps
    /// [`GRADED`] of it, the first that is free.
    pub graded: bool,
}

/// The fractions of the margin a graded escape tries, in order, where none keeps the whole of it
/// (0: outside every footprint).
pub const GRADED: [f64; 2] = [0.5, 0.0];

/// Straight parts tried: t_s = 0 and STEPS more, T/STEPS apart (see [`way_out`]).
pub const STEPS: usize = 16;

/// The spacing of the straight parts' grid for a horizon T (s): T/[`STEPS`].
#[inline]
pub fn straight_grid(horizon: f64) -> f64 {
    horizon / STEPS as f64
}

/// The horizontal state the check needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Craft {
    pub pos: Vec2,
    pub heading: f64,
    pub speed: f64,
}

/// The part of a fixed-wing command the rule may change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    pub v_c: f64,
    pub psi_c: f64,
}

/// A way out: the straight time t_s and the side of the turn (+1 left, −1 right).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WayOut {
    pub t_s: f64,
    pub side: f64,
}

/// The state one control tick `dt` after `c` under setpoint `sp` (docs/model.md §5's heading and
/// speed loops, two half steps).
pub fn predict(c: Craft, sp: Setpoint, t: &Turning, dt: f64) -> Craft {
    let h = 0.5 * dt;
    let mut out = c;
    for _ in 0..2 {
        let rate = (wrap_angle(sp.psi_c - out.heading) / t.tau_psi).clamp(-t.omega, t.omega);
        out.heading = wrap_angle(out.heading + rate * h);
        out.speed = (out.speed + (sp.v_c - out.speed) * (h / t.tau_v)).clamp(t.v_min, t.v_max);
        out.pos += heading_unit(out.heading) * (out.speed * h);
    }
    out
}

/// The disk a turn to `side` starting at `p` with heading unit `h` and speed `v` stays in.
#[inline]
pub fn turn_disk(p: Vec2, h: Vec2, v: f64, side: f64, omega: f64) -> (Vec2, f64) {
    let r = v / omega;
    (p + left_normal(h) * (side * r), r)
}

/// The part of V − V_min left after `dt` at V_c = V_min, e^(−dt/τ_V), by its (1,1) Padé
/// approximant (+, −, ×, ÷ only, so the same bits everywhere).
#[inline]
fn speed_decay(dt: f64, tau_v: f64) -> f64 {
    (2.0 * tau_v - dt) / (2.0 * tau_v + dt)
}

/// Turn steps of [`turn_clear`] and [`free_arc`]: 10°.
const ARC_STEP: f64 = TAU / 36.0;

/// Whether a turn to `side` from `p` (heading unit `h`, speed `v`) at ψ̇_max, slowing to V_min
/// as V_c = V_min makes it, keeps `margin` from every obstacle for `angle` rad (sampled every
/// 10°, each step flown along its chord at the step's mean speed). With `opening`
/// (`safety_turn_opening`), the turn is followed on past `angle`, up to a full circle, while it
/// still closes on an obstacle within reach of its circle (the distance shrinks from one step to
/// the next): a turn that ends closing on a wall has not got away from it. At most
/// [`MAX_CHECKED`] obstacles.
#[allow(clippy::too_many_arguments)]
pub fn turn_clear(
    obstacles: &[Obstacle],
    traffic: Option<(&Traffic, f64)>,
    p: Vec2,
    h: Vec2,
    v: f64,
    side: f64,
    t: &Turning,
    angle: f64,
    margin: f64,
    opening: bool,
    known: Known,
) -> bool {
    let dt = ARC_STEP / t.omega;
    let q = speed_decay(dt, t.tau_v);
    let half = heading_unit(0.5 * side * ARC_STEP);
    let full = heading_unit(side * ARC_STEP);
    let rot = |a: Vec2, r: Vec2| Vec2::new(a.x * r.x - a.y * r.y, a.x * r.y + a.y * r.x);
    let (mut pos, mut dir, mut v) = (p, h, v);
    let chord = 2.0 * crate::trig::sin_cos(0.5 * ARC_STEP).0;
    let mut turned = 0.0;
    let step = |pos: &mut Vec2, dir: &mut Vec2, v: &mut f64, turned: &mut f64| {
        let v_next = t.v_min + (*v - t.v_min) * q;
        let r = 0.5 * (*v + v_next) / t.omega;
        *pos += rot(*dir, half) * (r * chord);
        *dir = rot(*dir, full);
        *v = v_next;
        *turned += ARC_STEP;
    };
    let meets = |pos: Vec2, turned: f64| traffic.is_some_and(|(tr, t0)| tr.meets(pos, t0 + turned / t.omega));
    while turned < angle {
        step(&mut pos, &mut dir, &mut v, &mut turned);
        if obstacles.iter().any(|o| o.footprint_distance(pos) < margin) || meets(pos, turned) || unknown(pos, known) {
            return false;
        }
    }
    if opening {
        debug_assert!(obstacles.len() <= MAX_CHECKED);
        // Each obstacle's distance at the last step; followed on while one within reach of the
        // rest of the circle is still closer than it was.
        let mut prev = [f64::INFINITY; MAX_CHECKED];
        for (d, o) in prev.iter_mut().zip(obstacles) {
            *d = o.footprint_distance(pos);
        }
        while turned < TAU {
            step(&mut pos, &mut dir, &mut v, &mut turned);
            if meets(pos, turned) || unknown(pos, known) {
                return false;
            }
            let reach = margin + 2.0 * v / t.omega;
            let mut closing = false;
            for (d, o) in prev.iter_mut().zip(obstacles) {
                let now = o.footprint_distance(pos);
                if now < margin {
                    return false;
                }
                closing |= now < *d && now < reach;
                *d = now;
            }
            if !closing {
                break;
            }
        }
    }
    true
}

/// Where the obstacles are known: the points within the distance (m) of the position the UAV
/// senses from ([`ANYWHERE`]: everywhere).
pub type Known = (Vec2, f64);

/// Obstacles known everywhere: a way out may pass beyond what the UAV senses.
pub const ANYWHERE: Known = (Vec2::new(0.0, 0.0), f64::INFINITY);

#[inline]
fn unknown(p: Vec2, known: Known) -> bool {
    known.1 < f64::INFINITY && (p - known.0).norm_squared() > known.1 * known.1
}

/// The neighbours a way out must also keep clear of, each flown on at its present velocity for
/// the first `window` seconds ("where two turning circles meet").
#[derive(Debug, Clone, Copy)]
pub struct Traffic<'a> {
    /// Position and velocity of each neighbour (horizontal).
    pub others: &'a [(Vec2, Vec2)],
    /// The distance a way out keeps from each (m).
    pub separation: f64,
    pub window: f64,
}

impl Traffic<'_> {
    /// Whether a way out at `pos`, `at` seconds from now, comes within the separation of one.
    pub fn meets(&self, pos: Vec2, at: f64) -> bool {
        at <= self.window
            && self.others.iter().any(|&(p, v)| (p + v * at - pos).norm_squared() < self.separation * self.separation)
    }
}

/// The earliest free way out from `c`, trying `prefer`'s side first at each t_s; None if none is.
/// With `traffic`, a way out must also keep clear of the neighbours. The straight parts after
/// t_s = 0 end on a grid of T/[`STEPS`] fixed in world time, `phase` s (in [0, T/STEPS)) past its
/// last point at `c`: the way out found one tick ahead is then still on the grid a tick later.
#[allow(clippy::too_many_arguments)]
pub fn way_out(
    obstacles: &[Obstacle],
    traffic: Option<&Traffic>,
    c: Craft,
    t: &Turning,
    s: &Safety,
    prefer: f64,
    phase: f64,
    known: Known,
) -> Option<WayOut> {
    let h = heading_unit(c.heading);
    let dt = straight_grid(s.horizon);
    let first = if phase > 0.0 && phase < dt { dt - phase } else { dt };
    let q = speed_decay(dt, t.tau_v);
    let q_first = if first == dt { q } else { speed_decay(first, t.tau_v) };
    let reach = c.speed * s.horizon;
    let straight = obstacles.iter().map(|o| o.ray_clear_length(c.pos, h, s.margin, reach)).fold(reach, f64::min);
    let (mut d, mut v, mut at) = (0.0, c.speed.max(t.v_min), 0.0);
    for k in 0..=STEPS {
        if d > straight {
            break;
        }
        let p = c.pos + h * d;
        if unknown(p, known) {
            break;
        }
        if let Some(tr) = traffic
            && tr.meets(p, at)
        {
            break;
        }
        for side in [prefer, -prefer] {
            if turn_clear(
                obstacles,
                traffic.map(|tr| (tr, at)),
                p,
                h,
                v,
                side,
                t,
                s.turn,
                s.margin,
                s.until_opening,
                known,
            ) {
                return Some(WayOut { t_s: at, side });
            }
        }
        let (step, q) = if k == 0 { (first, q_first) } else { (dt, q) };
        let excess = v - t.v_min;
        d += t.v_min * step + excess * (1.0 - q) * t.tau_v;
        v = t.v_min + excess * q;
        at += step;
    }
    None
}

/// Free arc of a turn to `side` at the present speed: the turn angle (≤ 2π, in steps of 10°)
/// before the circle comes closer to an obstacle than `floor`.
pub fn free_arc(obstacles: &[Obstacle], traffic: Option<&Traffic>, c: Craft, omega: f64, side: f64, floor: f64) -> f64 {
    const ARC_STEPS: usize = 36;
    let step = ARC_STEP;
    let h = heading_unit(c.heading);
    let (center, _) = turn_disk(c.pos, h, c.speed, side, omega);
    let from = c.pos - center;
    for k in 1..=ARC_STEPS {
        let a = heading_unit(side * step * k as f64);
        // `from` turned by side·k·step.
        let p = center + Vec2::new(from.x * a.x - from.y * a.y, from.x * a.y + from.y * a.x);
        let blocked = obstacles.iter().any(|o| o.footprint_distance(p) < floor)
            || traffic.is_some_and(|tr| tr.meets(p, step * k as f64 / omega));
        if blocked {
            return step * (k - 1) as f64;
        }
    }
    TAU
}

/// The escape command of a way out from `c`: turn now at ψ̇_max (ψ_c = ψ ± π/2, which keeps the
/// heading loop saturated for a whole control tick), or hold the heading; V_c = V_min.
pub fn escape(c: Craft, w: WayOut, t: &Turning) -> Setpoint {
    let psi_c = if w.t_s == 0.0 { wrap_angle(c.heading + w.side * FRAC_PI_2) } else { c.heading };
    Setpoint { v_c: t.v_min, psi_c }
}

/// What the rule decided: the setpoint (None keeps the controller's) and the side of the way out
/// it relied on ([`LEFT`] or [`RIGHT`]; 0 with no obstacle in reach), which the next tick tries
/// first and turns to if no way out is left then.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    pub setpoint: Option<Setpoint>,
    pub committed: i32,
}

/// The rule. `obstacles` are the sensed ones at the UAV's altitude; `committed` is the side of
/// the previous tick's decision.
pub fn guard(
    obstacles: &[Obstacle],
    traffic: &Traffic,
    c: Craft,
    cand: Setpoint,
    committed: i32,
    t: &Turning,
    s: &Safety,
) -> Decision {
    let dt = s.dt;
    // Only obstacles a way out can reach count.
    let reach = c.speed * s.horizon + 2.0 * t.v_max / t.omega + s.margin + c.speed * dt;
    let mut buf = [Obstacle::Cylinder { center: Vec2::zeros(), radius: 0.0, height: 0.0 }; MAX_CHECKED];
    let mut n = 0;
    for o in obstacles.iter().take(buf.len()) {
        if o.footprint_distance(c.pos) < reach {
            buf[n] = *o;
            n += 1;
        }
    }
    if n == 0 {
        return Decision { setpoint: None, committed: 0 };
    }
    let near = &buf[..n];
    let turn = wrap_angle(cand.psi_c - c.heading);
    let prefer = if committed != 0 {
        committed as f64
    } else if turn < 0.0 {
        -1.0
    } else {
        1.0
    };
    let side = |w: WayOut| if w.side > 0.0 { LEFT } else { RIGHT };
    let grid = straight_grid(s.horizon);
    let (now, next) = (s.phase, (s.phase + dt) % grid);
    let after = predict(c, cand, t, dt);
    if let Some(w) = way_out(near, None, after, t, s, prefer, next, (c.pos, s.known)) {
        return Decision { setpoint: None, committed: side(w) };
    }
    // Free only through what the UAV does not sense: the command, slowed.
    if s.known.is_finite()
        && let Some(w) = way_out(near, None, after, t, s, prefer, next, ANYWHERE)
    {
        let sp = if cand.v_c > t.v_min { Some(Setpoint { v_c: t.v_min, ..cand }) } else { None };
        return Decision { setpoint: sp, committed: side(w) };
    }
    let slow = Setpoint { v_c: t.v_min, ..cand };
    if cand.v_c > t.v_min
        && let Some(w) = way_out(near, None, predict(c, slow, t, dt), t, s, prefer, next, ANYWHERE)
    {
        return Decision { setpoint: Some(slow), committed: side(w) };
    }
    // The escape: a way out that keeps clear of the neighbours too, else any; graded, one that
    // keeps part of the margin.
    let graded = |f: f64| way_out(near, None, c, t, &Safety { margin: f * s.margin, ..*s }, prefer, now, ANYWHERE);
    if let Some(w) = way_out(near, Some(traffic), c, t, s, prefer, now, ANYWHERE)
        .or_else(|| way_out(near, None, c, t, s, prefer, now, ANYWHERE))
        .or_else(|| if s.graded { GRADED.into_iter().find_map(graded) } else { None })
    {
        return Decision { setpoint: Some(escape(c, w, t)), committed: side(w) };
    }
    // No way out left: the side of the last way out (free a tick ago) while 30° of its turn
    // is still clear; else the side with more free arc, never closer than the UAV already is.
    let now = near.iter().map(|o| o.footprint_distance(c.pos)).fold(f64::INFINITY, f64::min);
    let floor = now.min(s.margin);
    let left = free_arc(near, None, c, t.omega, 1.0, floor);
    let right = free_arc(near, None, c, t.omega, -1.0, floor);
    let chosen = if (committed == LEFT && left >= 3.0 * ARC_STEP) || (committed == RIGHT && right >= 3.0 * ARC_STEP) {
        committed
    } else if left > right || (left == right && prefer > 0.0) {
        LEFT
    } else {
        RIGHT
    };
    Decision { setpoint: Some(escape(c, WayOut { t_s: 0.0, side: chosen as f64 }, t)), committed: chosen }
}

/// One UAV as the vertical resolution sees it: position and velocity (3-D) and id.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aircraft {
    pub pos: Vec3,
    pub vel: Vec3,
    pub id: u32,
}

/// A vertical resolution: climb (`sense` +1) or descend (−1); `corrective` when the separation
/// must grow (command the full climb rate), else only not shrink (do not descend / climb).
/// `sense` 0 (corrective): hold the present altitude, between a threat above and one below.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Advisory {
    pub sense: f64,
    pub corrective: bool,
}

/// The vertical resolution of UAV–UAV conflicts. A neighbour is a threat when, both flown on at
/// their present velocities, their closest horizontal approach within `window` s comes below
/// `separation` (ahead, or now when they are that close already). Against the most urgent threat
/// (earliest t*, then nearest miss) the higher UAV climbs and the lower descends, ties (Δz = 0)
/// by id, the lower id climbing: both sides of a pair pick opposite senses from the same two
/// states. Corrective while the vertical separation predicted at t* (present vertical speeds) is
/// below `vertical`. Between corrective threats of both senses (one to climb away from, one to
/// descend away from) the UAV holds its altitude, so that the two climb and descend away from it.
pub fn vertical_advisory(
    me: &Aircraft,
    others: &[Aircraft],
    separation: f64,
    vertical: f64,
    window: f64,
) -> Option<Advisory> {
    let mut best: Option<(f64, f64, Advisory)> = None;
    let (mut up, mut down) = (false, false);
    for o in others {
        let r = Vec2::new(o.pos.x - me.pos.x, o.pos.y - me.pos.y);
        let w = Vec2::new(o.vel.x - me.vel.x, o.vel.y - me.vel.y);
        let ww = w.norm_squared();
        let t_star = if ww > 0.0 { (-r.dot(&w) / ww).clamp(0.0, window) } else { 0.0 };
        let miss = (r + w * t_star).norm();
        if miss >= separation {
            continue;
        }
        let dz = me.pos.z - o.pos.z;
        let sense = if dz > 0.0 || (dz == 0.0 && me.id < o.id) { 1.0 } else { -1.0 };
        let dz_star = dz + (me.vel.z - o.vel.z) * t_star;
        let a = Advisory { sense, corrective: sense * dz_star < vertical };
        up |= a.corrective && sense > 0.0;
        down |= a.corrective && sense < 0.0;
        if best.is_none_or(|(t, m, _)| (t_star, miss) < (t, m)) {
            best = Some((t_star, miss, a));
        }
    }
    if up && down {
        return Some(Advisory { sense: 0.0, corrective: true });
    }
    best.map(|(_, _, a)| a)
}

/// Radius of the wall [`dead_end_wall`] puts at the end of what the UAV senses (m): large enough
/// that across a corridor its surface is nearly straight (150 m off the axis it lies 11 m
/// farther).
pub const DEAD_END_RADIUS: f64 = 1000.0;

/// Obstacles the rule checks at most: a view's, and the wall of [`add_dead_end_wall`].
pub const MAX_CHECKED: usize = crate::wire::MAX_OBSTACLES + 1;

/// Fractions of the sensing range at which [`dead_end_wall`] looks across the heading.
const DEAD_END_PROBES: [f64; 3] = [0.75, 0.875, 1.0];

/// docs/scale.md `safety_dead_end`: where the UAV flies into a corridor that is closed on both
/// sides as far as it senses (`range` ahead), the corridor may end just beyond, so a way out must
/// also keep clear of a wall across it there. Closed means: at 0.75, 0.875 and 1 times `range`
/// ahead, a line across the heading meets an obstacle within `range` on each side. The wall is a
/// cylinder of radius [`DEAD_END_RADIUS`] whose surface lies `range` ahead on the heading.
pub fn dead_end_wall(obstacles: &[Obstacle], pos: Vec2, heading: f64, range: f64) -> Option<Obstacle> {
    let h = heading_unit(heading);
    let n = left_normal(h);
    for frac in DEAD_END_PROBES {
        let f = pos + h * (range * frac);
        let closed = |dir: Vec2| obstacles.iter().any(|o| o.ray_clear_length(f, dir, 0.0, range) < range);
        if !(closed(n) && closed(-n)) {
            return None;
        }
    }
    Some(Obstacle::Cylinder { center: pos + h * (range + DEAD_END_RADIUS), radius: DEAD_END_RADIUS, height: f64::MAX })
}

/// Appends [`dead_end_wall`] to the `n` sensed obstacles in `buf` (none sensed: none added, as
/// nothing is in sight); returns the new count. `buf` holds at least `n + 1`.
pub fn add_dead_end_wall(buf: &mut [Obstacle], n: usize, pos: Vec2, heading: f64, range: f64) -> usize {
    if n == 0 {
        return 0;
    }
    match dead_end_wall(&buf[..n], pos, heading, range) {
        Some(wall) => {
            buf[n] = wall;
            n + 1
        }
        None => n,
    }
}

/// [`Decision::committed`] codes.
pub const LEFT: i32 = 1;
pub const RIGHT: i32 = -1;

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const T: Turning =
        Turning { v_min: 12.0, v_max: 25.0, omega: 20.0 * std::f64::consts::PI / 180.0, tau_v: 5.0, tau_psi: 0.75 };
    const S: Safety = Safety {
        margin: 10.0,
        horizon: 8.0,
        turn: TAU,
        until_opening: false,
        phase: 0.0,
        known: f64::INFINITY,
        dt: DT,
        graded: false,
    };
    const DT: f64 = 0.1;
    const NONE: Traffic = Traffic { others: &[], separation: 12.5, window: 5.0 };

    fn cyl(x: f64, y: f64, r: f64) -> Obstacle {
        Obstacle::Cylinder { center: Vec2::new(x, y), radius: r, height: 300.0 }
    }

    fn wall(x0: f64, x1: f64, y0: f64, y1: f64) -> Obstacle {
        Obstacle::Box { min: Vec3::new(x0, y0, 0.0), max: Vec3::new(x1, y1, 300.0) }
    }

    fn east(x: f64, y: f64, v: f64) -> Craft {
        Craft { pos: Vec2::new(x, y), heading: 0.0, speed: v }
    }

    /// Flies `c` for `secs` under the rule with a controller that always wants `want`, with the
    /// dynamics of docs/model.md §5 at dt_sim = 0.01; returns the closest approach to the
    /// obstacles' footprints, the number of ticks the rule replaced the command, and the turn
    /// (ψ_c − ψ) of its first escape that turns.
    fn fly(obstacles: &[Obstacle], c: Craft, want: Setpoint, secs: f64) -> (f64, usize, Option<f64>) {
        fly_sensing(obstacles, c, want, secs, f64::INFINITY, false)
    }

    /// [`fly`] sensing only the obstacles within `range` of the UAV, and with the wall across a
    /// corridor that may end unseen when `dead_end`.
    fn fly_sensing(
        obstacles: &[Obstacle],
        mut c: Craft,
        want: Setpoint,
        secs: f64,
        range: f64,
        dead_end: bool,
    ) -> (f64, usize, Option<f64>) {
        let (mut closest, mut replaced, mut first, mut committed) = (f64::INFINITY, 0, None, 0);
        for tick in 0..(secs / DT) as usize {
            let s = Safety { phase: (tick as f64 * DT).rem_euclid(straight_grid(S.horizon)), ..S };
            let mut sensed: Vec<Obstacle> =
                obstacles.iter().copied().filter(|o| o.footprint_distance(c.pos) < range).collect();
            let n = sensed.len();
            if dead_end {
                sensed.push(cyl(0.0, 0.0, 0.0));
                let m = add_dead_end_wall(&mut sensed, n, c.pos, c.heading, range);
                sensed.truncate(m);
            }
            let d = guard(&sensed, &NONE, c, want, committed, &T, &s);
            committed = d.committed;
            let sp = match d.setpoint {
                Some(sp) => {
                    replaced += 1;
                    let turn = wrap_angle(sp.psi_c - c.heading);
                    if first.is_none() && sp.psi_c != want.psi_c && turn.abs() > 0.1 {
                        first = Some(turn);
                    }
                    sp
                }
                None => want,
            };
            for _ in 0..10 {
                c.speed = (c.speed + (sp.v_c - c.speed) / T.tau_v * 0.01).clamp(T.v_min, T.v_max);
                let rate = (wrap_angle(sp.psi_c - c.heading) / T.tau_psi).clamp(-T.omega, T.omega);
                c.heading = wrap_angle(c.heading + rate * 0.01);
                c.pos += heading_unit(c.heading) * (c.speed * 0.01);
                for o in obstacles {
                    closest = closest.min(o.footprint_distance(c.pos));
                }
            }
        }
        (closest, replaced, first)
    }

    const AHEAD: Setpoint = Setpoint { v_c: 25.0, psi_c: 0.0 };

    #[test]
    fn open_sky_keeps_every_command() {
        let keep = Decision { setpoint: None, committed: 0 };
        assert_eq!(guard(&[], &NONE, east(0.0, 0.0, 25.0), AHEAD, 0, &T, &S), keep);
        // An obstacle out of reach does not count either.
        assert_eq!(guard(&[cyl(2000.0, 0.0, 30.0)], &NONE, east(0.0, 0.0, 25.0), AHEAD, 0, &T, &S), keep);
    }

    #[test]
    fn with_no_way_out_that_keeps_the_margin_the_graded_escape_keeps_half() {
        // At V_min (turning radius r = 34.4 m) a wall r + 7 m ahead: every circle passes 7 m
        // from it, inside the 10 m margin and outside half of it. A wall 3 m beyond the top of
        // the left circle leaves the right turn only, which the last resort (equal free arcs,
        // the left preferred) would not take.
        let c = east(0.0, 0.0, T.v_min);
        let r = T.v_min / T.omega;
        let w = [wall(r + 7.0, 200.0, -500.0, 500.0), wall(-200.0, 200.0, 2.0 * r + 3.0, 300.0)];
        assert_eq!(way_out(&w, None, c, &T, &S, 1.0, 0.0, ANYWHERE), None);
        let half = Safety { margin: 0.5 * S.margin, ..S };
        let w_half = way_out(&w, None, c, &T, &half, 1.0, 0.0, ANYWHERE).expect("a way out with half the margin");
        assert_eq!(w_half, WayOut { t_s: 0.0, side: -1.0 });
        let graded = Safety { graded: true, ..S };
        assert_eq!(guard(&w, &NONE, c, AHEAD, 0, &T, &graded).setpoint, Some(escape(c, w_half, &T)));
        assert_eq!(guard(&w, &NONE, c, AHEAD, 0, &T, &S).committed, LEFT);
        // A wall 2 m beyond every circle: none keeps half the margin either, and the graded
        // escape flies the one that stays outside the footprint.
        let tight = [wall(r + 2.0, 200.0, -500.0, 500.0)];
        assert_eq!(way_out(&tight, None, c, &T, &half, 1.0, 0.0, ANYWHERE), None);
        let w0 = way_out(&tight, None, c, &T, &Safety { margin: 0.0, ..S }, 1.0, 0.0, ANYWHERE).expect("a way out");
        assert_eq!(guard(&tight, &NONE, c, AHEAD, 0, &T, &graded).setpoint, Some(escape(c, w0, &T)));
    }

    #[test]
    fn a_far_wall_dead_ahead_keeps_the_command() {
        // A wall 1 km wide, 600 m ahead: turning later still clears it.
        let w = [wall(600.0, 650.0, -500.0, 500.0)];
        assert_eq!(guard(&w, &NONE, east(0.0, 0.0, 25.0), AHEAD, 0, &T, &S).setpoint, None);
    }

    #[test]
    fn a_wall_dead_ahead_is_never_entered() {
        let w = [wall(600.0, 650.0, -500.0, 500.0)];
        let (closest, replaced, _) = fly(&w, east(0.0, 0.0, 25.0), AHEAD, 120.0);
        assert!(closest >= 0.5 * S.margin, "closest {closest}");
        assert!(replaced > 0);
    }

    #[test]
    fn the_escape_turns_to_the_side_with_more_room() {
        // A wall ahead and a wall 60 m to the right, too close for any turn: the escape turns
        // left even when the controller asks to turn right.
        let w = [wall(300.0, 350.0, -1000.0, 120.0), wall(-200.0, 350.0, -110.0, -60.0)];
        let right = Setpoint { v_c: 25.0, psi_c: -0.3 };
        let (closest, _, first) = fly(&w, east(0.0, 0.0, 25.0), right, 120.0);
        assert!(closest >= 0.5 * S.margin, "closest {closest}");
        assert!(first.expect("an escape") > 0.0, "{first:?}");
    }

    #[test]
    fn a_corner_is_never_entered() {
        // An L: a wall ahead and one to the right; the controller pulls into the corner.
        let w = [wall(500.0, 550.0, -600.0, 300.0), wall(-300.0, 550.0, -150.0, -100.0)];
        let into = Setpoint { v_c: 25.0, psi_c: -0.5 };
        let (closest, replaced, _) = fly(&w, east(0.0, 0.0, 25.0), into, 180.0);
        assert!(closest >= 0.5 * S.margin, "closest {closest}");
        assert!(replaced > 0);
    }

    #[test]
    fn a_closing_u_of_cylinders_is_never_entered() {
        // A U of touching cylinders open toward the UAV, 200 m wide and 300 m deep, and a
        // controller that wants to fly straight to its end.
        let mut u = Vec::new();
        for k in 0..=10 {
            u.push(cyl(300.0 + 30.0 * k as f64, 115.0, 15.0));
            u.push(cyl(300.0 + 30.0 * k as f64, -115.0, 15.0));
        }
        for k in 0..8 {
            u.push(cyl(600.0, -105.0 + 30.0 * k as f64, 15.0));
        }
        let (closest, replaced, _) = fly(&u, east(0.0, 0.0, 25.0), AHEAD, 200.0);
        assert!(closest >= 0.5 * S.margin, "closest {closest}");
        assert!(replaced > 0);
    }

    /// A canyon 110 m wide and 600 m deep, open toward the UAV: at V_min (34 m turning radius
    /// here) a UAV can turn in it, at 25 m/s (72 m) it cannot.
    fn canyon() -> [Obstacle; 3] {
        [wall(200.0, 800.0, 55.0, 100.0), wall(200.0, 800.0, -100.0, -55.0), wall(800.0, 850.0, -100.0, 100.0)]
    }

    #[test]
    fn the_dead_end_wall_stands_only_across_a_corridor_closed_as_far_as_sensed() {
        let r = 120.0;
        // Inside the canyon, its end unseen: a wall r ahead, across the heading.
        let c = canyon();
        let w = dead_end_wall(&c[..2], Vec2::new(300.0, 0.0), 0.0, r).expect("a dead-end wall");
        assert!((w.footprint_distance(Vec2::new(300.0, 0.0)) - r).abs() < 1e-9);
        assert!((w.footprint_distance(Vec2::new(300.0 + r, 50.0)) - 1.25).abs() < 0.01);
        // Heading out of it: the line across 0.75 r ahead is open.
        assert_eq!(dead_end_wall(&c[..2], Vec2::new(300.0, 0.0), PI, r), None);
        // Near its mouth, where the probes 0.75 r ahead are still outside.
        assert_eq!(dead_end_wall(&c[..2], Vec2::new(100.0, 0.0), 0.0, r), None);
        // One wall only.
        assert_eq!(dead_end_wall(&c[..1], Vec2::new(300.0, 0.0), 0.0, r), None);
        // A gap between two cylinders 60 m ahead, open beyond.
        let gap = [cyl(60.0, 40.0, 20.0), cyl(60.0, -40.0, 20.0)];
        assert_eq!(dead_end_wall(&gap, Vec2::zeros(), 0.0, r), None);
        // Walls farther across than the range do not close it.
        let wide = [wall(0.0, 800.0, 130.0, 160.0), wall(0.0, 800.0, -160.0, -130.0)];
        assert_eq!(dead_end_wall(&wide, Vec2::zeros(), 0.0, r), None);
    }

    #[test]
    fn a_canyon_deeper_than_sensed_is_not_flown_into_its_end() {
        // Sensing 120 m, the controller pulls straight ahead: with the dead-end wall the UAV slows
        // and turns inside the canyon while it can.
        let c = canyon();
        let (closest, replaced, _) = fly_sensing(&c, east(0.0, 0.0, 25.0), AHEAD, 200.0, 120.0, true);
        assert!(closest >= 0.5 * S.margin, "closest {closest}");
        assert!(replaced > 0);
    }

    #[test]
    fn the_escape_keeps_clear_of_a_neighbour_on_its_turn() {
        // A wall ahead with room on both sides: the left way out is free, unless a neighbour
        // sits where the left turn takes the UAV 3 s from now.
        let w = [wall(300.0, 350.0, -1000.0, 1000.0)];
        let c = east(200.0, 0.0, 20.0);
        let free = way_out(&w, Some(&NONE), c, &T, &S, 1.0, 0.0, ANYWHERE).expect("a way out");
        assert_eq!(free, WayOut { t_s: 0.0, side: 1.0 });
        let r = 20.0 / T.omega;
        let a = 3.0 * T.omega;
        let on_turn = Vec2::new(200.0 + r * a.sin(), r * (1.0 - a.cos()));
        let others = [(on_turn, Vec2::zeros())];
        let traffic = Traffic { others: &others, separation: 12.5, window: 5.0 };
        let w2 = way_out(&w, Some(&traffic), c, &T, &S, 1.0, 0.0, ANYWHERE).expect("a way out");
        assert_eq!(w2, WayOut { t_s: 0.0, side: -1.0 });
        // Beyond the window a neighbour does not count.
        assert!(traffic.meets(on_turn, 1.0) && !traffic.meets(on_turn + Vec2::new(20.0, 0.0), 1.0));
        assert!(!traffic.meets(on_turn, 6.0));
    }

    #[test]
    fn prediction_and_disks_match_the_closed_forms() {
        // A saturated turn for one tick: heading ψ̇_max·dt, speed toward V_c.
        let c = predict(east(0.0, 0.0, 20.0), Setpoint { v_c: 20.0, psi_c: 1.5 }, &T, S.dt);
        assert!((c.heading - T.omega * DT).abs() < 1e-12);
        assert!((c.pos.norm() - 20.0 * DT).abs() < 1e-3);
        let (center, r) = turn_disk(Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), 20.0, -1.0, T.omega);
        assert!((r - 20.0 / T.omega).abs() < 1e-12);
        assert!((center - Vec2::new(0.0, -r)).norm() < 1e-12);
        // A half turn right at constant speed (V = V_min) ends 2r to the right: a cylinder there
        // blocks it, one as far to the left does not.
        let h = Vec2::new(1.0, 0.0);
        let rm = T.v_min / T.omega;
        let below = [cyl(0.0, -2.0 * rm, 5.0)];
        let turn =
            |side, angle| turn_clear(&below, None, Vec2::zeros(), h, T.v_min, side, &T, angle, 10.0, false, ANYWHERE);
        assert!(!turn(-1.0, PI));
        assert!(turn(1.0, PI));
        // A quarter turn stops short of it.
        assert!(turn(-1.0, 0.4 * PI));
        let _ = (center, r);
        // Free arc: a cylinder on the left circle a quarter turn along it.
        let rl = 20.0 / T.omega;
        let o = [cyl(rl, rl, 5.0)];
        let a = free_arc(&o, None, east(0.0, 0.0, 20.0), T.omega, 1.0, 10.0);
        assert!(a > 0.0 && a < FRAC_PI_2, "{a}");
        assert_eq!(free_arc(&o, None, east(0.0, 0.0, 20.0), T.omega, -1.0, 10.0), TAU);
    }

    #[test]
    fn a_half_turn_that_still_closes_on_a_wall_is_followed_until_it_opens() {
        // Heading 26° toward a lower wall, a left half turn at V_min ends heading 154°, still
        // closing on the wall above: the top of its circle lies r(1 − cos 26°) beyond the end.
        let a = 26f64.to_radians();
        let h = Vec2::new(a.cos(), -a.sin());
        let r = T.v_min / T.omega;
        let (y_end, y_top) = (2.0 * r * a.cos(), r * (1.0 + a.cos()));
        let margin = 10.0;
        // A straight wall above (a cylinder large enough to be flat here) whose margin lies
        // between the two.
        let above = |y: f64| [cyl(r * a.sin(), y + 5000.0, 5000.0)];
        let between = above(0.5 * (y_end + y_top) + margin);
        // 18 steps of 10°: the half turn.
        let half = 17.5 * ARC_STEP;
        let turn = |o: &[Obstacle], opening| {
            turn_clear(o, None, Vec2::zeros(), h, T.v_min, 1.0, &T, half, margin, opening, ANYWHERE)
        };
        assert!(turn(&between, false), "the half turn alone is clear");
        assert!(!turn(&between, true), "followed on, the turn meets the wall's margin");
        // A wall beyond the top of the circle: the turn is followed until its distance grows.
        assert!(turn(&above(y_top + margin + 1.0), true));
        // Open sky: nothing to close on.
        assert!(turn(&[], true));
    }

    #[test]
    fn a_way_out_found_one_tick_ahead_is_still_on_the_grid_a_tick_later() {
        // A corridor 80 m wide (too narrow to turn in at V_min) that opens 60 m ahead: the
        // earliest way out holds the heading until the turn fits.
        let w = [wall(-200.0, 60.0, 40.0, 80.0), wall(-200.0, 60.0, -80.0, -40.0)];
        let c = east(0.0, 0.0, T.v_min);
        let grid = straight_grid(S.horizon);
        let s = Safety { margin: 5.0, turn: PI, ..S };
        let first = way_out(&w, None, c, &T, &s, 1.0, 0.2, ANYWHERE).expect("a way out");
        assert!(first.t_s > 1.0, "{first:?}");
        assert!(((first.t_s + 0.2) / grid - ((first.t_s + 0.2) / grid).round()).abs() < 1e-9, "{first:?}");
        // Held a tick at V_min, the same way out is found, a tick shorter.
        let later = east(T.v_min * DT, 0.0, T.v_min);
        let next = way_out(&w, None, later, &T, &s, 1.0, 0.3, ANYWHERE).expect("a way out");
        assert_eq!(next.side, first.side);
        assert!((next.t_s - (first.t_s - DT)).abs() < 1e-9, "{first:?} then {next:?}");
    }

    #[test]
    fn a_way_out_free_only_beyond_sensing_slows_the_command() {
        // A wall 150 m ahead; from 25 m/s the half turn away from it reaches farther to the side
        // than the 80 m (R_sense − margin) the UAV senses; at V_min it is 69 m across.
        let w = [wall(150.0, 200.0, -500.0, 500.0)];
        let fast = east(0.0, 0.0, 25.0);
        let s = Safety { margin: 10.0, turn: PI, known: 80.0, ..S };
        let d = guard(&w, &NONE, fast, AHEAD, 0, &T, &s);
        assert_eq!(d.setpoint, Some(Setpoint { v_c: T.v_min, psi_c: AHEAD.psi_c }));
        // Known everywhere, the command stands; at V_min the turn fits inside.
        assert_eq!(guard(&w, &NONE, fast, AHEAD, 0, &T, &Safety { known: f64::INFINITY, ..s }).setpoint, None);
        let slow = Setpoint { v_c: T.v_min, psi_c: 0.0 };
        assert_eq!(guard(&w, &NONE, east(0.0, 0.0, T.v_min), slow, 0, &T, &s).setpoint, None);
    }

    fn craft3(x: f64, y: f64, z: f64, vx: f64, vy: f64, id: u32) -> Aircraft {
        Aircraft { pos: Vec3::new(x, y, z), vel: Vec3::new(vx, vy, 0.0), id }
    }

    #[test]
    fn a_head_on_pair_resolves_in_opposite_senses() {
        // Level, head-on, 150 m apart at 36 m/s closing: the lower id climbs, the other descends.
        let a = craft3(0.0, 0.0, 100.0, 18.0, 0.0, 3);
        let b = craft3(150.0, 0.0, 100.0, -18.0, 0.0, 7);
        let ra = vertical_advisory(&a, &[b], 12.5, 12.5, 5.0);
        let rb = vertical_advisory(&b, &[a], 12.5, 12.5, 5.0);
        assert_eq!(ra, Some(Advisory { sense: 1.0, corrective: true }));
        assert_eq!(rb, Some(Advisory { sense: -1.0, corrective: true }));
        // The higher one climbs whatever the ids; once the separation predicted at the closest
        // approach reaches 12.5 m the advisory only keeps it from shrinking.
        let b_low = Aircraft { pos: Vec3::new(150.0, 0.0, 95.0), ..b };
        assert_eq!(vertical_advisory(&b_low, &[a], 12.5, 12.5, 5.0).unwrap().sense, -1.0);
        let mut a_climbing = Aircraft { vel: Vec3::new(18.0, 0.0, 1.0), ..a };
        assert!(vertical_advisory(&a_climbing, &[b_low], 12.5, 12.5, 5.0).unwrap().corrective);
        a_climbing.vel.z = 3.0;
        // 5 m now + 3 m/s · t* (150/36 s) = 17.5 m ≥ 12.5 m (at 1 m/s: 9.2 m, corrective).
        assert_eq!(
            vertical_advisory(&a_climbing, &[b_low], 12.5, 12.5, 5.0),
            Some(Advisory { sense: 1.0, corrective: false })
        );
    }

    #[test]
    fn only_a_close_approach_within_the_window_is_a_threat() {
        let a = craft3(0.0, 0.0, 100.0, 18.0, 0.0, 1);
        // Head-on with a lateral offset: the miss distance is the offset (closed form).
        let near = craft3(100.0, 12.0, 100.0, -18.0, 0.0, 2);
        let wide = craft3(100.0, 13.0, 100.0, -18.0, 0.0, 2);
        assert!(vertical_advisory(&a, &[near], 12.5, 12.5, 5.0).is_some());
        assert!(vertical_advisory(&a, &[wide], 12.5, 12.5, 5.0).is_none());
        // Closest approach after the window (400 m at 36 m/s: 11 s): at t* = 5 s still 220 m.
        assert!(vertical_advisory(&a, &[craft3(400.0, 0.0, 100.0, -18.0, 0.0, 2)], 12.5, 12.5, 5.0).is_none());
        // Parting, or flying abreast 30 m apart: none; abreast 10 m apart: a threat (t* = 0).
        assert!(vertical_advisory(&a, &[craft3(-50.0, 0.0, 100.0, -18.0, 0.0, 2)], 12.5, 12.5, 5.0).is_none());
        assert!(vertical_advisory(&a, &[craft3(0.0, 30.0, 100.0, 18.0, 0.0, 2)], 12.5, 12.5, 5.0).is_none());
        assert!(vertical_advisory(&a, &[craft3(0.0, 10.0, 100.0, 18.0, 0.0, 2)], 12.5, 12.5, 5.0).is_some());
        // The most urgent threat decides: one above meeting in 1 s beats one below in 4 s that
        // is clear below already.
        let soon_above = craft3(36.0, 0.0, 103.0, -18.0, 0.0, 5);
        let late_below = craft3(144.0, 0.0, 97.0, -18.0, 0.0, 6);
        let clear_below = craft3(144.0, 0.0, 80.0, -18.0, 0.0, 6);
        let r = vertical_advisory(&a, &[clear_below, soon_above], 12.5, 12.5, 5.0).unwrap();
        assert_eq!(r, Advisory { sense: -1.0, corrective: true });
        // Between two that both need more: hold the altitude.
        let r = vertical_advisory(&a, &[late_below, soon_above], 12.5, 12.5, 5.0).unwrap();
        assert_eq!(r, Advisory { sense: 0.0, corrective: true });
    }
}
