//! Local minima and temporary targets (docs/model.md §4), for informed UAVs: Blocked, Stalled,
//! Choose, Release. Distances are horizontal; the persistent part lives in [`ControllerState`].
use crate::geometry::Obstacle;
use crate::math::{Vec2, left_normal};
use crate::wire::{ControllerState, MAX_OBSTACLES, STALL_SLOTS};

/// An obstacle within the UAV's R_sense.
#[derive(Debug, Clone, Copy)]
pub struct Sensed {
    pub id: u32,
    pub obstacle: Obstacle,
    /// 3-D distance to its surface.
    pub rho: f64,
}

/// The parameters of §4.
#[derive(Debug, Clone, Copy)]
pub struct TempTargetParams {
    pub margin: f64,
    pub r_lim2: f64,
    pub r_arrive: f64,
    pub t_stall: f64,
    pub stall_ticks: usize,
    pub stall_progress: f64,
    pub blocked_penalty: f64,
    /// `no-temp-targets` variant: never choose.
    pub disabled: bool,
    /// docs/scale.md `temp_target_walk`: a chosen point whose segment from X is blocked is
    /// replaced by a side point of the obstacle that blocks it, up to [`WALK_STEPS`] times.
    pub walk: bool,
    /// The UAV's heading ĥ and turning radius V/ψ̇_max (the release of a walked target).
    pub heading: Vec2,
    pub turn_radius: f64,
}

/// `temp_target_walk`: at most this many replacements per choice.
pub const WALK_STEPS: usize = 8;

/// [`ControllerState::temp_blocked`] bits: chosen because the line to T was blocked; moved by
/// the walk.
pub const TEMP_BLOCKED: u32 = 1;
pub const TEMP_WALKED: u32 = 2;

/// Blocked: the segment X→T passes within r_o + margin/2 of the obstacle (distance to the
/// footprint below margin/2).
pub fn blocks(o: &Obstacle, x: Vec2, t: Vec2, margin: f64) -> bool {
    o.segment_footprint_distance(x, t) < margin / 2.0
}

/// Choose: the side point of `o` (pushed past touching obstacles) that minimises the detour,
/// or `None` when the geometry is degenerate. `avoid_side`: when stalled with a target active,
/// the sign of n·(c − X) of the current target, whose side is not taken again.
pub fn choose_side_point(
    o: &Obstacle,
    x: Vec2,
    t: Vec2,
    sensed: &[Sensed],
    p: &TempTargetParams,
    avoid_side: Option<f64>,
) -> Option<(Vec2, bool)> {
    let e = t - x;
    let l = e.norm();
    if l < 1e-9 {
        return None;
    }
    let n = left_normal(e / l);
    let mut cands: [(f64, f64, Vec2, bool); 2] = [(0.0, 0.0, Vec2::zeros(), false); 2];
    for (k, sg) in [1.0, -1.0].into_iter().enumerate() {
        let c0 = side_point(o, n, sg, sensed, p.margin);
        let (c, walked) = if p.walk { walk_to_visible(x, t, c0, sensed, p.margin) } else { (c0, false) };
        let seg_blocked = sensed.iter().any(|s| blocks(&s.obstacle, x, c, p.margin));
        let cost = (x - c).norm() + (c - t).norm() + if seg_blocked { p.blocked_penalty } else { 0.0 };
        cands[k] = (signum0(n.dot(&(c0 - x))), cost, c, walked);
    }
    let mut pool: &[(f64, f64, Vec2, bool)] = &cands;
    let other: Vec<(f64, f64, Vec2, bool)>;
    if let Some(cs) = avoid_side {
        other = cands.iter().copied().filter(|c| c.0 != cs).collect();
        if !other.is_empty() {
            pool = &other;
        }
    }
    let mut best = pool[0];
    for c in &pool[1..] {
        if c.1 < best.1 {
            best = *c;
        }
    }
    Some((best.2, best.3))
}

/// The side point c_o + sg·(r_o + margin)·n of `o`, pushed further out along sg·n past every
/// sensed obstacle it lies within margin of, repeatedly (a row of touching obstacles is rounded
/// as one).
fn side_point(o: &Obstacle, n: Vec2, sg: f64, sensed: &[Sensed], margin: f64) -> Vec2 {
    let c0 = o.center_h();
    let mut tcoord = sg * (o.half_width(n) + margin);
    for _ in 0..60 {
        let mut moved = false;
        for s in sensed {
            let q = c0 + n * tcoord;
            if s.obstacle.footprint_distance(q) < margin - 1e-9 {
                let tn = (s.obstacle.center_h() - c0).dot(&n) + sg * (s.obstacle.half_width(n) + margin);
                if sg * (tn - tcoord) > 0.0 {
                    tcoord = tn;
                    moved = true;
                }
            }
        }
        if !moved {
            break;
        }
    }
    c0 + n * tcoord
}

/// docs/scale.md `temp_target_walk`: while the segment X→c is blocked by a sensed obstacle, c is
/// replaced by that obstacle's side point (n ⟂ c − X, pushed past touching obstacles), the
/// obstacle nearest to X first; at most [`WALK_STEPS`] times. The side is the side of the line
/// X→T that c lies on, kept at every step, so the direction X→c turns one way only: inside a
/// concave trap the point walks along the wall to where the wall ends. Returns the point and
/// whether it moved.
pub fn walk_to_visible(x: Vec2, t: Vec2, c: Vec2, sensed: &[Sensed], margin: f64) -> (Vec2, bool) {
    let e = t - x;
    let d0 = c - x;
    let sg = if e.x * d0.y - e.y * d0.x < 0.0 { -1.0 } else { 1.0 };
    let mut c = c;
    let mut moved = false;
    for _ in 0..WALK_STEPS {
        let mut nearest: Option<(f64, &Sensed)> = None;
        for s in sensed {
            if blocks(&s.obstacle, x, c, margin) {
                let d = s.obstacle.footprint_distance(x);
                if nearest.is_none_or(|(b, _)| d < b) {
                    nearest = Some((d, s));
                }
            }
        }
        let Some((_, s)) = nearest else { break };
        let dir = c - x;
        let l = dir.norm();
        if l < 1e-9 {
            break;
        }
        let n = left_normal(dir / l);
        let next = side_point(&s.obstacle, n, sg, sensed, margin);
        if (next - c).norm() < 1e-6 {
            break;
        }
        c = next;
        moved = true;
    }
    (c, moved)
}

fn signum0(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// One control tick of §4 for an informed UAV at `x` with mission target `t`. Updates the
/// state and returns true when a temporary target was chosen (an activation).
pub fn update_temp_target(
    st: &mut ControllerState,
    x: Vec2,
    t: Vec2,
    sensed: &[Sensed],
    tick: u64,
    time: f64,
    p: &TempTargetParams,
) -> bool {
    let e = t - x;
    let dt = e.norm();
    // Blocked: the blocking obstacle whose surface is nearest.
    let mut blocking: Option<&Sensed> = None;
    for s in sensed {
        if blocks(&s.obstacle, x, t, p.margin) && blocking.is_none_or(|b| s.rho < b.rho) {
            blocking = Some(s);
        }
    }
    // Stalled: the distance to T has not decreased by stall_progress over t_stall.
    let slot = (tick % p.stall_ticks.clamp(1, STALL_SLOTS) as u64) as usize;
    let d_old = st.stall_hist[slot];
    let stalled = dt > p.r_arrive && time - st.stall_window_start >= p.t_stall - 1e-9 && d_old - dt < p.stall_progress;
    st.stall_hist[slot] = dt;
    // Release.
    let mut active = st.temp_active != 0;
    let c = Vec2::new(st.temp_target[0], st.temp_target[1]);
    // A walked target may lie behind the line to T (the way out of a trap): it is released once
    // passed, behind the heading within one turning radius, not once behind the line to T.
    let behind = if st.temp_blocked & TEMP_WALKED != 0 {
        (c - x).dot(&p.heading) <= 0.0 && (c - x).norm() < p.r_lim2 + p.turn_radius
    } else {
        (c - x).dot(&e) <= 0.0
    };
    if active && ((c - x).norm() < p.r_lim2 || behind || (st.temp_blocked & TEMP_BLOCKED != 0 && blocking.is_none())) {
        active = false;
    }
    // An active target inside or within margin of a newly sensed obstacle is invalid.
    let prev = &st.sensed_prev[..(st.n_sensed_prev as usize).min(MAX_OBSTACLES)];
    let invalid = active && sensed.iter().any(|s| !prev.contains(&s.id) && s.obstacle.footprint_distance(c) < p.margin);
    // Choose when none is active and the line is blocked or the UAV stalled, when stalled with one
    // active, or when the active one became invalid.
    let need = !p.disabled && (stalled || invalid || (!active && blocking.is_some()));
    let mut activated = false;
    if need {
        let chosen = if let Some(b) = blocking {
            Some((b, true))
        } else if stalled {
            // The nearest sensed obstacle ahead: its centre projects between X and T.
            let l2 = e.norm_squared();
            let mut best: Option<&Sensed> = None;
            for s in sensed {
                let proj = (s.obstacle.center_h() - x).dot(&e);
                if proj > 0.0 && proj < l2 && best.is_none_or(|b| s.rho < b.rho) {
                    best = Some(s);
                }
            }
            best.map(|b| (b, false))
        } else {
            None
        };
        let avoid = if stalled && active {
            let n = left_normal(e / dt.max(1e-12));
            Some(signum0(n.dot(&(c - x))))
        } else {
            None
        };
        match chosen.and_then(|(o, blk)| choose_side_point(&o.obstacle, x, t, sensed, p, avoid).map(|c| (c, blk))) {
            Some(((c, walked), blk)) => {
                st.temp_target = [c.x, c.y];
                st.temp_blocked = if blk { TEMP_BLOCKED } else { 0 } | if walked { TEMP_WALKED } else { 0 };
                active = true;
                st.stall_window_start = time;
                activated = true;
            }
            None => {
                if invalid {
                    active = false;
                }
            }
        }
    }
    st.temp_active = active as u32;
    let n = sensed.len().min(MAX_OBSTACLES);
    for (k, s) in sensed.iter().take(n).enumerate() {
        st.sensed_prev[k] = s.id;
    }
    st.n_sensed_prev = n as u32;
    activated
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> TempTargetParams {
        TempTargetParams {
            margin: 35.0,
            r_lim2: 30.0,
            r_arrive: 150.0,
            t_stall: 10.0,
            stall_ticks: 100,
            stall_progress: 10.0,
            blocked_penalty: 1e6,
            disabled: false,
            walk: false,
            heading: Vec2::new(1.0, 0.0),
            turn_radius: 50.0,
        }
    }

    fn cyl(id: u32, x: f64, y: f64, r: f64, rho: f64) -> Sensed {
        Sensed { id, obstacle: Obstacle::Cylinder { center: Vec2::new(x, y), radius: r, height: 300.0 }, rho }
    }

    #[test]
    fn blocked_line_chooses_a_side_point_and_releases_when_clear() {
        let mut st = ControllerState::initial();
        let wall = [cyl(0, 700.0, 10.0, 60.0, 100.0)];
        let x = Vec2::new(540.0, 0.0);
        let t = Vec2::new(2000.0, 0.0);
        assert!(update_temp_target(&mut st, x, t, &wall, 5, 0.5, &params()));
        assert_eq!(st.temp_active, 1);
        assert_eq!(st.temp_blocked, 1);
        // The side points are (700, 10 ± 95); the cheaper detour is the lower one.
        assert!((st.temp_target[0] - 700.0).abs() < 1e-9 && (st.temp_target[1] + 85.0).abs() < 1e-9);
        // Once the line to T is clear, a target chosen because of blocking is dropped.
        assert!(!update_temp_target(&mut st, Vec2::new(650.0, -200.0), t, &wall, 6, 0.6, &params()));
        assert_eq!(st.temp_active, 0);
    }

    #[test]
    fn touching_row_is_rounded_as_one() {
        // Three touching cylinders along y: the side point is pushed past the outer ones.
        let row =
            [cyl(0, 700.0, 0.0, 60.0, 100.0), cyl(1, 700.0, 110.0, 55.0, 110.0), cyl(2, 700.0, -110.0, 55.0, 110.0)];
        let c =
            choose_side_point(&row[0].obstacle, Vec2::new(500.0, 5.0), Vec2::new(2000.0, 0.0), &row, &params(), None)
                .unwrap()
                .0;
        assert!(c.y.abs() > 195.0, "{c:?}");
    }

    #[test]
    fn release_behind_and_within_r_lim2() {
        let mut st = ControllerState::initial();
        st.temp_active = 1;
        st.temp_target = [100.0, 50.0];
        update_temp_target(&mut st, Vec2::new(120.0, 50.0), Vec2::new(2000.0, 0.0), &[], 1, 0.1, &params());
        assert_eq!(st.temp_active, 0, "behind the UAV");
        st.temp_active = 1;
        st.temp_target = [110.0, 70.0];
        update_temp_target(&mut st, Vec2::new(100.0, 50.0), Vec2::new(2000.0, 0.0), &[], 2, 0.2, &params());
        assert_eq!(st.temp_active, 0, "within R_lim2");
    }

    #[test]
    fn stalled_chooses_the_obstacle_ahead_and_the_other_side() {
        let mut st = ControllerState::initial();
        let p = params();
        let obs = [cyl(3, 800.0, 40.0, 20.0, 150.0)];
        let x = Vec2::new(600.0, 0.0);
        let t = Vec2::new(2000.0, 0.0);
        // No progress for t_stall: the history holds the same distance.
        for k in 0..100u64 {
            update_temp_target(&mut st, x, t, &obs, k, k as f64 * 0.1, &p);
        }
        assert_eq!(st.temp_active, 0, "not blocked, not yet stalled");
        assert!(update_temp_target(&mut st, x, t, &obs, 100, 10.0, &p), "stalled after t_stall");
        let first = st.temp_target;
        assert_eq!(st.temp_blocked, 0);
        // Stalled again with the target active: the other side.
        for k in 101..200u64 {
            update_temp_target(&mut st, x, t, &obs, k, k as f64 * 0.1, &p);
        }
        assert!(update_temp_target(&mut st, x, t, &obs, 200, 20.0, &p));
        assert!((first[1] + 15.0).abs() < 1e-9, "{first:?}");
        assert!((st.temp_target[1] - 95.0).abs() < 1e-9, "{:?}", st.temp_target);
    }

    /// A U open toward the UAV: a back wall across x = 800 from y = −150 to 150 and two arms
    /// along y = ±150 from x = 500 to 800, touching cylinders of radius 20 m every 30 m.
    fn pocket() -> Vec<Sensed> {
        let mut v = Vec::new();
        let mut id = 0;
        for k in 0..=10 {
            v.push(cyl(id, 800.0, -150.0 + 30.0 * k as f64, 20.0, 50.0));
            id += 1;
        }
        for k in 0..10 {
            for sg in [1.0, -1.0] {
                v.push(cyl(id, 500.0 + 30.0 * k as f64, sg * 150.0, 20.0, 50.0));
                id += 1;
            }
        }
        v
    }

    #[test]
    fn walk_leads_out_of_a_pocket() {
        let obs = pocket();
        let x = Vec2::new(700.0, 20.0);
        let t = Vec2::new(2000.0, 0.0);
        let p = TempTargetParams { walk: true, ..params() };
        // Without the walk the side point lies behind the wall's end, through an arm.
        let (c0, w0) = choose_side_point(&obs[5].obstacle, x, t, &obs, &params(), None).unwrap();
        assert!(!w0 && obs.iter().any(|s| blocks(&s.obstacle, x, c0, 35.0)), "{c0:?}");
        // With it: a point reachable in a straight line, past the end of an arm.
        let (c, walked) = choose_side_point(&obs[5].obstacle, x, t, &obs, &p, None).unwrap();
        assert!(walked);
        assert!(!obs.iter().any(|s| blocks(&s.obstacle, x, c, 35.0)), "{c:?}");
        assert!(c.x < 600.0, "back toward the mouth: {c:?}");
        let mut st = ControllerState::initial();
        let p = TempTargetParams { heading: Vec2::new(-1.0, 0.0), ..p };
        assert!(update_temp_target(&mut st, x, t, &obs, 1, 0.1, &p));
        assert_eq!(st.temp_blocked, TEMP_BLOCKED | TEMP_WALKED);
        // A walked target behind the line to T is kept while ahead of the heading ...
        let mut st = ControllerState::initial();
        st.temp_active = 1;
        st.temp_blocked = TEMP_WALKED;
        st.temp_target = [500.0, 0.0];
        update_temp_target(&mut st, Vec2::new(600.0, 0.0), t, &[], 2, 0.2, &p);
        assert_eq!(st.temp_active, 1, "kept while ahead of the heading");
        // ... and released once passed: behind the heading within R_lim2 + one turning radius.
        update_temp_target(&mut st, Vec2::new(460.0, 0.0), t, &[], 3, 0.3, &p);
        assert_eq!(st.temp_active, 0);
        // Not walked: released as soon as it is behind the line to T.
        st.temp_active = 1;
        st.temp_blocked = 0;
        update_temp_target(&mut st, Vec2::new(600.0, 0.0), t, &[], 4, 0.4, &p);
        assert_eq!(st.temp_active, 0);
    }

    #[test]
    fn disabled_never_chooses() {
        let mut st = ControllerState::initial();
        let p = TempTargetParams { disabled: true, ..params() };
        let wall = [cyl(0, 700.0, 0.0, 60.0, 100.0)];
        assert!(!update_temp_target(&mut st, Vec2::new(540.0, 0.0), Vec2::new(2000.0, 0.0), &wall, 1, 0.1, &p));
        assert_eq!(st.temp_active, 0);
    }
}
