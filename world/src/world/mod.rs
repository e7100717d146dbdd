//! What the host owns: world time, the UAV dynamics, the obstacles, the communication model
//! (who sees whom) and the record of the run. One tick:
//! [`World::prepare_tick`] → [`World::fill_view`] per UAV → controller → [`World::apply_command`]
//! per UAV → [`World::step`]. `columba sim` and the distributed host both drive it this way.
pub mod dynamics;
pub mod grid;
pub mod metrics;
pub mod setup;
mod shard;
mod verlet;

use crate::scenario::{Dynamics, LossPolicy, Scenario, ScenarioError, generate_starts};
use columba_model::geometry::Obstacle;
use columba_model::math::{Vec2, Vec3};
use columba_model::wire::{
    Body, Command, ControllerParams, ControllerState, FLAG_INFORMED, FLAG_LEADER, FLAG_LOST, FLAG_MODE_H, MAX_LEADERS,
    MAX_NEIGHBOURS, MAX_OBSTACLES, ObstacleWire, OwnParams, View, WIRE_VERSION,
};
use dynamics::{Autopilot, Limits, UavState, fixed_wing_step, point_mass_step};
pub use metrics::{Metrics, Summary};
pub use setup::{Variant, controller_params, ranks};
pub use shard::{Frozen, Lists, Scratch};
use std::collections::VecDeque;

/// The command a UAV's dynamics hold between control ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held {
    pub v_c: f64,
    pub psi_c: f64,
    pub h_c: f64,
    pub u: [f64; 3],
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    Arrived,
    TimedOut,
}

/// Candidates checked at every dynamics step: pairs and (UAV, obstacle) within reach of a
/// collision or a penetration during the coming control period.
pub(super) const CHECK_REACH: f64 = 12.0;
/// Extra leaders up to this many are put in rank order by counting (see `place_by_rank`).
const SMALL_RANK_SORT: usize = 24;
/// Cell side of the obstacle grid (m).
const OBSTACLE_CELL: f64 = 100.0;

pub struct World {
    pub scenario: Scenario,
    pub seed: u64,
    pub variant: Variant,
    pub params: ControllerParams,
    n: usize,
    point_mass: bool,
    nsub: usize,
    dt_sim: f64,
    limits: Vec<Limits>,
    autopilot: Autopilot,
    own: Vec<OwnParams>,
    rank: Vec<u32>,
    informed: Vec<bool>,
    state: Vec<UavState>,
    held: Vec<Held>,
    ctrl: Vec<ControllerState>,
    mode_h: Vec<bool>,
    /// The safety rule replaced UAV i's last command.
    safety: Vec<bool>,
    lost: Vec<bool>,
    obstacles: Vec<Obstacle>,
    obstacle_wire: Vec<ObstacleWire>,
    obstacle_cells: ObstacleCells,
    current: Vec<Body>,
    history: VecDeque<Vec<Body>>,
    nbr: Vec<u32>,
    n_nbr: Vec<u8>,
    extra: Vec<u32>,
    n_extra: Vec<u8>,
    sensed: Vec<(f64, u32)>,
    n_sensed: Vec<u8>,
    tick: u64,
    pub metrics: Metrics,
    inside: Vec<(u32, u32)>,
    scratch_pairs: Vec<(u32, u32)>,
    scratch_obs: Vec<(u32, u32)>,
    scratch_parent: Vec<u32>,
    /// Per UAV: its row in `sub_pos` when a substep check needs it, else u32::MAX.
    check_slot: Vec<u32>,
    /// Substep positions of the checked UAVs (row-major: slot · nsub + substep).
    sub_pos: Vec<[f64; 3]>,
    /// Per UAV: its rank, or u32::MAX when lost (as seen this tick).
    key_of: Vec<u32>,
    /// Scratch of the neighbourhood search, one per range of a split tick (`shard.rs`).
    scratch: Vec<Scratch>,
    /// Horizontal positions as seen this tick (after the delay) and as they are.
    seen_xy: Vec<[f64; 2]>,
    own_xy: Vec<[f64; 2]>,
    /// Per UAV, every UAV that can be within R_comm until the lists are rebuilt.
    candidates: verlet::Candidates,
    /// The UAV of each rank.
    id_of_rank: Vec<u32>,
    hasher: xxhash_rust::xxh3::Xxh3,
    outcome: Option<Outcome>,
}

impl World {
    /// Builds the world of a (validated) scenario with the starts of `seed`.
    pub fn new(scenario: &Scenario, seed: u64, variant: Variant) -> Result<World, ScenarioError> {
        let s = scenario.clone();
        let n = s.n_uavs();
        let starts = generate_starts(&s, seed)?;
        let types = s.uav_types();
        let mut informed = vec![false; n];
        for &i in &s.swarm.informed {
            informed[i as usize] = true;
        }
        let r_sense: Vec<f64> = types.iter().map(|t| s.types[*t].r_sense).collect();
        let rank = ranks(&r_sense, &informed);
        let limits: Vec<Limits> = types
            .iter()
            .map(|t| {
                let ty = &s.types[*t];
                Limits {
                    v_min: ty.v_min,
                    v_max: ty.v_max,
                    turn_rate: ty.turn_rate_deg.to_radians(),
                    climb_max: ty.climb_max,
                }
            })
            .collect();
        let own: Vec<OwnParams> = (0..n)
            .map(|i| OwnParams {
                v_min: limits[i].v_min,
                v_max: limits[i].v_max,
                turn_rate: limits[i].turn_rate,
                climb_max: limits[i].climb_max,
                r_sense: r_sense[i],
                target: s.mission.target,
                informed: informed[i] as u32,
                rank: rank[i],
            })
            .collect();
        let point_mass = s.dynamics == Dynamics::PointMass;
        let state: Vec<UavState> = starts
            .iter()
            .map(|st| {
                let mut s = UavState { pos: st.pos, speed: st.speed, heading: st.heading, zdot: 0.0, vel_pm: [0.0; 3] };
                // (Both models start from the fixed-wing velocity of the start heading.)
                s.vel_pm = s.velocity(false);
                s
            })
            .collect();
        let held =
            starts.iter().map(|st| Held { v_c: st.speed, psi_c: st.heading, h_c: st.pos[2], u: [0.0; 3] }).collect();
        let mut obstacles = Vec::new();
        for c in &s.cylinders {
            obstacles.push(Obstacle::Cylinder { center: Vec2::new(c.x, c.y), radius: c.radius, height: c.height });
        }
        for b in &s.boxes {
            obstacles.push(Obstacle::Box { min: Vec3::from(b.min), max: Vec3::from(b.max) });
        }
        let obstacle_wire =
            obstacles.iter().enumerate().map(|(k, o)| ObstacleWire::from_obstacle(k as u32, o)).collect();
        let max_sense = r_sense.iter().cloned().fold(0.0, f64::max);
        let obstacle_cells = ObstacleCells::new(&obstacles, max_sense);
        let params = controller_params(&s, variant);
        let nsub = (s.params.dt_ctrl / s.params.dt_sim).round().max(1.0) as usize;
        // Ranks are 1..=n, each once.
        let mut id_of_rank = vec![u32::MAX; n + 1];
        for (i, &r) in rank.iter().enumerate() {
            id_of_rank[r as usize] = i as u32;
        }
        Ok(World {
            seed,
            variant,
            params,
            n,
            point_mass,
            nsub,
            dt_sim: s.params.dt_sim,
            limits,
            autopilot: Autopilot {
                tau_v: s.params.tau_v,
                tau_psi: s.params.tau_psi,
                tau_a: s.params.tau_a,
                tau_b: s.params.tau_b,
            },
            own,
            rank,
            informed,
            state,
            held,
            ctrl: vec![ControllerState::initial(); n],
            mode_h: vec![false; n],
            safety: vec![false; n],
            lost: vec![false; n],
            obstacles,
            obstacle_wire,
            obstacle_cells,
            current: vec![Body::zeroed(); n],
            history: VecDeque::new(),
            nbr: vec![0; n * MAX_NEIGHBOURS],
            n_nbr: vec![0; n],
            extra: vec![0; n * MAX_LEADERS],
            n_extra: vec![0; n],
            sensed: vec![(0.0, 0); n * MAX_OBSTACLES],
            n_sensed: vec![0; n],
            tick: 0,
            metrics: Metrics::default(),
            inside: Vec::new(),
            scratch_pairs: Vec::new(),
            scratch_obs: Vec::new(),
            scratch_parent: Vec::new(),
            check_slot: Vec::new(),
            sub_pos: Vec::new(),
            key_of: Vec::new(),
            scratch: vec![Scratch::new(n)],
            seen_xy: Vec::new(),
            own_xy: Vec::new(),
            candidates: verlet::Candidates::default(),
            id_of_rank,
            hasher: xxhash_rust::xxh3::Xxh3::new(),
            outcome: None,
            scenario: s,
        })
    }

    pub fn n_uavs(&self) -> usize {
        self.n
    }
    pub fn tick(&self) -> u64 {
        self.tick
    }
    /// Simulated time at the current tick (s).
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.scenario.params.dt_ctrl
    }
    pub fn outcome(&self) -> Option<Outcome> {
        self.outcome
    }
    pub fn uav_state(&self, i: usize) -> &UavState {
        &self.state[i]
    }
    pub fn controller_state(&self, i: usize) -> &ControllerState {
        &self.ctrl[i]
    }
    pub fn mode_h(&self, i: usize) -> bool {
        self.mode_h[i]
    }
    /// Whether the safety rule replaced UAV i's last command.
    pub fn safety_active(&self, i: usize) -> bool {
        self.safety[i]
    }
    pub fn rank(&self, i: usize) -> u32 {
        self.rank[i]
    }
    /// UAV `i`'s own parameters (its type's limits, sensing range, rank), as its view carries them.
    pub fn own_params(&self, i: usize) -> &OwnParams {
        &self.own[i]
    }
    pub fn is_informed(&self, i: usize) -> bool {
        self.informed[i]
    }
    pub fn is_lost(&self, i: usize) -> bool {
        self.lost[i]
    }
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }
    /// UAV `i`'s neighbours in its last view, nearest first.
    pub fn neighbours(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        self.nbr[i * MAX_NEIGHBOURS..][..self.n_nbr[i] as usize].iter().map(|&j| (j & !(1 << 31)) as usize)
    }
    /// Marks a UAV's agent lost: its UAV holds its last command; others avoid it, never follow it.
    pub fn set_lost(&mut self, i: usize, lost: bool) {
        self.lost[i] = lost;
    }

    /// Whether a lost UAV under the `land` policy has reached the ground.
    pub fn is_landed(&self, i: usize) -> bool {
        self.lost[i] && self.scenario.faults.loss_policy == LossPolicy::Land && self.state[i].pos[2] <= 0.0
    }

    /// The command a lost UAV flies under the scenario's loss policy (`None`: hold the last one).
    fn loss_policy_command(&self, i: usize) -> Option<Held> {
        let s = &self.state[i];
        let lim = &self.limits[i];
        match self.scenario.faults.loss_policy {
            LossPolicy::Hold => None,
            // Circle in place: the slowest speed, a heading command a quarter turn ahead (the
            // turn rate limit makes it the tightest circle), the current altitude.
            LossPolicy::Loiter => Some(Held {
                v_c: lim.v_min,
                psi_c: columba_model::math::wrap_angle(s.heading + std::f64::consts::FRAC_PI_2),
                h_c: s.pos[2],
                u: loiter_force(s, self.scenario.params.damping),
            }),
            // Descend at the type's climb limit (the altitude command stays one horizon below).
            LossPolicy::Land => Some(Held {
                v_c: lim.v_min,
                psi_c: s.heading,
                h_c: s.pos[2] - lim.climb_max * self.scenario.params.t_h,
                u: [0.0, 0.0, -self.scenario.params.mass * lim.climb_max],
            }),
        }
    }

    /// Snapshots the bodies, applies the communication model and computes every UAV's
    /// neighbours, leaders and sensed obstacles for this tick.
    pub fn prepare_tick(&mut self) {
        self.prepare_snapshot();
        for i in 0..self.n {
            self.prepare_uav(i);
        }
    }

    /// The first half of [`World::prepare_tick`]: the bodies of this tick, the communication
    /// delay and the neighbour grid. Then [`World::prepare_uav`] for every UAV, in any order
    /// (each writes only its own UAV's lists and checks; the step reads every UAV's), before
    /// [`World::step`]; a UAV's view can be filled as soon as its own `prepare_uav` is done.
    pub fn prepare_snapshot(&mut self) {
        self.prepare_snapshot_split(&[], &mut crate::pool::Serial);
    }

    /// [`World::prepare_snapshot`] with the candidate lists' rebuild split at `cuts` (as
    /// [`World::split`]), the ranges run side by side by `exec`; the result does not depend on
    /// the cuts.
    pub fn prepare_snapshot_split(&mut self, cuts: &[usize], exec: &mut dyn crate::pool::Exec) {
        for i in 0..self.n {
            let s = &self.state[i];
            let mut flags = 0;
            if self.informed[i] {
                flags |= FLAG_INFORMED;
            }
            if self.mode_h[i] {
                flags |= FLAG_MODE_H;
            }
            if self.lost[i] {
                flags |= FLAG_LOST;
            }
            self.current[i] = Body {
                id: i as u32,
                rank: self.rank[i],
                flags,
                _pad: 0,
                pos: s.pos,
                vel: s.velocity(self.point_mass),
                speed: s.speed,
                heading: s.heading,
            };
        }
        let delay = self.scenario.comm.delay_ticks as usize;
        if delay > 0 {
            let mut snap = self.history.pop_front().filter(|_| self.history.len() >= delay).unwrap_or_default();
            snap.clear();
            snap.extend_from_slice(&self.current);
            self.history.push_back(snap);
            while self.history.len() > delay + 1 {
                self.history.pop_front();
            }
        }
        let seen: &[Body] = if delay > 0 { &self.history[0] } else { &self.current };
        let r_comm = self.scenario.params.r_comm;
        // A leader is a better-ranked UAV that is not lost: key = rank, or u32::MAX when lost.
        self.key_of.clear();
        self.key_of.extend(seen.iter().map(|b| if b.flags & FLAG_LOST != 0 { u32::MAX } else { b.rank }));
        self.seen_xy.clear();
        self.seen_xy.extend(seen.iter().map(|b| [b.pos[0], b.pos[1]]));
        self.own_xy.clear();
        self.own_xy.extend(self.current.iter().map(|b| [b.pos[0], b.pos[1]]));
        self.candidates.refresh(&self.own_xy, &self.seen_xy, r_comm, cuts, exec);
        for s in &mut self.scratch {
            s.checks.clear();
        }
    }

    /// Writes UAV `i`'s view of this tick into `v` (every field the controller reads).
    pub fn fill_view(&self, i: usize, v: &mut View) {
        self.fill_view_with(i, v, true, true);
    }

    /// [`World::fill_view`] for a view batch (`columba_model::batch`), which carries no state
    /// tail of an uninformed UAV: of its controller state only the head is written, since its
    /// tail (`stall_hist`, `sensed_prev`) is zero the whole run (see
    /// [`ControllerState::copy_head_from`]). 1,280 of a view's bytes fewer to write per
    /// uninformed UAV, and for its agent to read.
    pub fn fill_own_view(&self, i: usize, v: &mut View) {
        self.fill_view_with(i, v, self.informed[i], true);
    }

    /// [`World::apply_command`] that stores only the head of the controller state unless `tail`
    /// (for a UAV whose `stall_hist` and `sensed_prev` the command left as they were).
    pub(crate) fn apply_command_head(&mut self, i: usize, c: &Command, tail: bool) {
        let h = &mut self.held[i];
        if self.point_mass {
            h.u = c.u;
        } else {
            h.v_c = c.v_c;
            h.psi_c = c.psi_c;
            h.h_c = c.h_c;
        }
        self.ctrl[i].copy_from(&c.state, tail);
        self.mode_h[i] = c.state.mode_h != 0;
        self.safety[i] = c.overridden != 0;
        self.metrics.activations += c.activated as u64;
        self.metrics.safety_overrides += (c.overridden != 0) as u64;
        self.metrics.add_effort(c.force);
    }

    /// Holds UAV `i`'s command until the next tick and keeps its controller state for the echo;
    /// of an uninformed UAV's state only the head (its tail stays zero, see
    /// [`ControllerState::copy_head_from`], whatever a command carries there).
    pub fn apply_command(&mut self, i: usize, c: &Command) {
        self.apply_command_head(i, c, self.informed[i]);
    }

    /// Records the tick, integrates dt_ctrl in dt_sim steps, checks penetrations and collisions
    /// at every step, and ends the run on arrival or at t_max.
    pub fn step(&mut self) {
        self.step_split(&[], &mut crate::pool::Serial);
    }

    /// [`World::step`] with the UAVs' integration split at `cuts` (increasing UAV indices, as
    /// [`World::split`]), the ranges run side by side by `exec` (at most `exec.width()` of them).
    /// UAVs do not interact within a control period, so the result does not depend on the cuts.
    pub fn step_split(&mut self, cuts: &[usize], exec: &mut dyn crate::pool::Exec) {
        let p = self.scenario.params.clone();
        let p = &p;
        let target = Vec3::from(self.scenario.mission.target);
        let t = self.time();
        // Tick metrics on the state the controllers saw.
        let m = &mut self.metrics;
        m.ticks += 1;
        m.h_share_sum += self.mode_h.iter().filter(|&&h| h).count() as f64 / self.n as f64;
        let mut vsum = Vec3::zeros();
        let mut vnorm = 0.0;
        let mut dsum = 0.0;
        for b in &self.current {
            let v = Vec3::from(b.vel);
            vsum += v;
            vnorm += v.norm();
            dsum += (Vec3::from(b.pos) - target).norm();
        }
        let order = if vnorm > 0.0 { vsum.norm() / vnorm } else { 1.0 };
        m.order_sum += order;
        m.order_min = m.order_min.min(order);
        m.mean_distance_sum += dsum / self.n as f64;
        // The dynamics-step checks and the separation / clearance at the tick, as each UAV's
        // preparation gathered them (sorted, so they do not depend on who prepared which UAV).
        self.scratch_pairs.clear();
        self.scratch_obs.clear();
        let mut min_sep2 = f64::INFINITY;
        for s in &self.scratch {
            let c = &s.checks;
            self.scratch_pairs.extend_from_slice(&c.pairs);
            self.scratch_obs.extend_from_slice(&c.obs);
            min_sep2 = min_sep2.min(c.min_sep2);
            m.min_clearance = m.min_clearance.min(c.min_clearance);
        }
        m.min_separation = m.min_separation.min(min_sep2.sqrt());
        self.scratch_pairs.sort_unstable();
        self.scratch_pairs.dedup();
        self.scratch_obs.sort_unstable();
        self.scratch_obs.dedup();
        if self.tick.is_multiple_of(10) {
            let (nbr, n_nbr) = (&self.nbr, &self.n_nbr);
            let edges = (0..self.n).flat_map(|i| {
                (0..n_nbr[i] as usize).map(move |k| (i as u32, nbr[i * MAX_NEIGHBOURS + k] & !(1 << 31)))
            });
            let c = metrics::components(self.n, edges, &mut self.scratch_parent);
            self.metrics.components_max = self.metrics.components_max.max(c);
            self.metrics.components_last = c;
        }
        // Lost UAVs follow the loss policy.
        for i in 0..self.n {
            if self.lost[i]
                && let Some(h) = self.loss_policy_command(i)
            {
                self.held[i] = h;
            }
        }
        // Dynamics: each UAV through all substeps in turn (UAVs do not interact within a control
        // period), keeping the substep positions of the UAVs a check needs, in slots numbered in
        // UAV order (so each range of UAVs has a contiguous run of slots).
        let nsub = self.nsub;
        self.check_slot.clear();
        self.check_slot.resize(self.n, u32::MAX);
        for &(i, j) in &self.scratch_pairs {
            self.check_slot[i as usize] = 0;
            self.check_slot[j as usize] = 0;
        }
        for &(i, _) in &self.scratch_obs {
            self.check_slot[i as usize] = 0;
        }
        let mut n_checked = 0u32;
        let mut slot_cuts = Vec::with_capacity(cuts.len());
        let mut next_cut = cuts.iter().peekable();
        for (u, slot) in self.check_slot.iter_mut().enumerate() {
            while next_cut.next_if(|&&c| c <= u).is_some() {
                slot_cuts.push(n_checked as usize);
            }
            if *slot != u32::MAX {
                *slot = n_checked;
                n_checked += 1;
            }
        }
        slot_cuts.extend(next_cut.map(|_| n_checked as usize));
        self.sub_pos.clear();
        self.sub_pos.resize(n_checked as usize * nsub, [0.0; 3]);
        let dyn_ = Integrator {
            held: &self.held,
            limits: &self.limits,
            lost: &self.lost,
            check_slot: &self.check_slot,
            autopilot: &self.autopilot,
            point_mass: self.point_mass,
            land: self.scenario.faults.loss_policy == LossPolicy::Land,
            nsub,
            dt: self.dt_sim,
            mass: p.mass,
            damping: p.damping,
        };
        let mut state = &mut self.state[..];
        let mut sub_pos = &mut self.sub_pos[..];
        let (mut lo, mut slot_lo) = (0, 0);
        let mut ranges = Vec::with_capacity(cuts.len() + 1);
        for (&hi, &slot_hi) in cuts.iter().chain([&self.n]).zip(slot_cuts.iter().chain([&(n_checked as usize)])) {
            let st = shard::take(&mut state, hi - lo);
            let sp = shard::take(&mut sub_pos, (slot_hi - slot_lo) * nsub);
            ranges.push((lo, st, sp, slot_lo));
            (lo, slot_lo) = (hi, slot_hi);
        }
        let dyn_ = &dyn_;
        let mut jobs: Vec<_> = ranges
            .into_iter()
            .map(|(lo, st, sp, base)| {
                let mut job = Some((st, sp));
                move || {
                    if let Some((st, sp)) = job.take() {
                        dyn_.integrate(lo, st, sp, base)
                    }
                }
            })
            .collect();
        let mut refs: Vec<&mut (dyn FnMut() + Send)> = jobs.iter_mut().map(|j| j as _).collect();
        exec.run(&mut refs);
        let dt = self.dt_sim;
        // The checks at every substep, from the kept positions.
        let at = |u: u32, k: usize| Vec3::from(self.sub_pos[self.check_slot[u as usize] as usize * nsub + k]);
        for k in 0..nsub {
            for &(i, o) in &self.scratch_obs {
                let inside = self.obstacles[o as usize].contains(at(i, k));
                let pos = self.inside.iter().position(|&q| q == (i, o));
                match (inside, pos) {
                    (true, None) => {
                        self.inside.push((i, o));
                        self.metrics.penetrations += 1;
                    }
                    (false, Some(q)) => {
                        self.inside.swap_remove(q);
                    }
                    _ => {}
                }
            }
            let tsub = t + (k + 1) as f64 * dt;
            if tsub > p.collision_grace {
                for &(i, j) in &self.scratch_pairs {
                    let d = (at(i, k) - at(j, k)).norm();
                    self.metrics.min_separation = self.metrics.min_separation.min(d);
                    if d < p.r_collision {
                        self.metrics.collision_pairs.insert((i, j));
                    }
                }
            }
        }
        // The trajectory hash: every UAV's state and mode after every control tick.
        // (One update per UAV of the same bytes: a streaming hash of the same byte sequence.)
        for i in 0..self.n {
            let s = &self.state[i];
            let mut rec = [0u8; 50];
            for (k, v) in [s.pos[0], s.pos[1], s.pos[2], s.speed, s.heading, s.zdot].into_iter().enumerate() {
                rec[8 * k..8 * k + 8].copy_from_slice(&v.to_bits().to_le_bytes());
            }
            rec[48] = self.mode_h[i] as u8;
            rec[49] = self.ctrl[i].temp_active as u8;
            self.hasher.update(&rec);
        }
        self.tick += 1;
        let r_arrive = self.scenario.mission.r_arrive;
        let all_in = (0..self.n).all(|i| self.lost[i] || (Vec3::from(self.state[i].pos) - target).norm() < r_arrive);
        let any_live = self.lost.iter().any(|l| !l);
        if all_in && any_live {
            self.outcome = Some(Outcome::Arrived);
        } else if self.tick >= (self.scenario.mission.t_max / p.dt_ctrl).round() as u64 {
            self.outcome = Some(Outcome::TimedOut);
        }
    }

    /// The hex trajectory hash so far.
    pub fn trajectory_hash(&self) -> String {
        format!("{:016x}", self.hasher.digest())
    }

    /// UAVs within R_arrive of the target now.
    pub fn arrived_count(&self) -> usize {
        let target = Vec3::from(self.scenario.mission.target);
        let r = self.scenario.mission.r_arrive;
        self.state.iter().filter(|s| (Vec3::from(s.pos) - target).norm() < r).count()
    }

    /// The run summary (docs/model.md §9 metrics).
    pub fn summary(&self, wall_s: f64) -> Summary {
        let m = &self.metrics;
        let ticks = m.ticks.max(1) as f64;
        let arrived = self.outcome == Some(Outcome::Arrived);
        let collisions = m.collision_pairs.len();
        Summary {
            scenario: self.scenario.name.clone(),
            seed: self.seed,
            controller: self.variant.name().to_string(),
            dynamics: match self.scenario.dynamics {
                Dynamics::FixedWing => "fixed-wing".into(),
                Dynamics::PointMass => "point-mass".into(),
            },
            n_uavs: self.n,
            arrived,
            arrived_count: self.arrived_count(),
            arrival_time_s: arrived.then(|| self.time()),
            min_separation_m: finite_or(m.min_separation, -1.0),
            collisions,
            min_clearance_m: finite_or(m.min_clearance, -1.0),
            penetrations: m.penetrations,
            clean: arrived && collisions == 0 && m.penetrations == 0,
            order_mean: m.order_sum / ticks,
            order_min: m.order_min,
            hierarchical_share: m.h_share_sum / ticks,
            temp_target_activations: m.activations,
            safety_overrides: m.safety_overrides,
            control_effort_mean: m.effort_mean(),
            mean_distance_m: m.mean_distance_sum / ticks,
            components_max: m.components_max,
            components_final: m.components_last,
            ticks: m.ticks,
            sim_time_s: self.time(),
            wall_s,
            trajectory_hash: self.trajectory_hash(),
        }
    }
}

/// Point mass loitering: cancel the damping and turn the velocity at a constant rate.
fn loiter_force(s: &UavState, damping: f64) -> [f64; 3] {
    let v = s.vel_pm;
    let omega = 0.2;
    [damping * v[0] - omega * v[1], damping * v[1] + omega * v[0], damping * v[2] - v[2]]
}

/// What the integration of one control period reads (see [`World::step_split`]).
struct Integrator<'a> {
    held: &'a [Held],
    limits: &'a [Limits],
    lost: &'a [bool],
    /// Per UAV: its row of substep positions, or u32::MAX.
    check_slot: &'a [u32],
    autopilot: &'a Autopilot,
    point_mass: bool,
    land: bool,
    nsub: usize,
    dt: f64,
    mass: f64,
    damping: f64,
}

impl Integrator<'_> {
    /// Integrates the UAVs `lo..lo + state.len()` through every substep; `sub_pos` holds the
    /// substep rows from slot `slot_base` on.
    fn integrate(&self, lo: usize, state: &mut [UavState], sub_pos: &mut [[f64; 3]], slot_base: usize) {
        let nsub = self.nsub;
        for (k, s) in state.iter_mut().enumerate() {
            let i = lo + k;
            let slot = self.check_slot[i];
            let h = self.held[i];
            let lim = &self.limits[i];
            let lost = self.lost[i];
            for q in 0..nsub {
                if lost && self.land && s.pos[2] <= 0.0 {
                    // Landed: it stays where it touched down.
                    s.pos[2] = 0.0;
                    s.zdot = 0.0;
                    s.speed = 0.0;
                    s.vel_pm = [0.0; 3];
                } else if self.point_mass {
                    point_mass_step(s, h.u, self.mass, self.damping, self.dt);
                } else {
                    fixed_wing_step(s, h.v_c, h.psi_c, h.h_c, lim, self.autopilot, self.dt);
                }
                if slot != u32::MAX {
                    sub_pos[(slot as usize - slot_base) * nsub + q] = s.pos;
                }
            }
        }
    }
}

fn finite_or(v: f64, d: f64) -> f64 {
    if v.is_finite() { v } else { d }
}

/// A UAV within R_comm, packed as d² bits (d² ≥ +0, so the bits order like the values) : id :
/// key (rank, or u32::MAX when lost), so integer order is the view's order of neighbours (by d²,
/// ties by id) and a comparison cannot mispredict.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord)]
struct Cand(u128);

impl Cand {
    #[inline]
    fn new(d2: f64, j: u32, key: u32) -> Cand {
        Cand((d2.to_bits() as u128) << 64 | (j as u128) << 32 | key as u128)
    }
    #[inline]
    fn j(self) -> u32 {
        (self.0 >> 32) as u32
    }
    #[inline]
    fn key(self) -> u32 {
        self.0 as u32
    }
    #[inline]
    fn d2(self) -> f64 {
        f64::from_bits((self.0 >> 64) as u64)
    }
}

/// A set of ranks (1..=n) as a bitmap, empty between uses: iterating its bits visits the ranks in
/// order, so inserting k ranks and draining them sorts them in O(k + n/64).
#[derive(Debug)]
struct RankSet {
    bits: Vec<u64>,
    /// The words that may hold a bit (lo > hi: none).
    lo: usize,
    hi: usize,
}

impl RankSet {
    fn new(n: usize) -> RankSet {
        RankSet { bits: vec![0; n / 64 + 1], lo: usize::MAX, hi: 0 }
    }

    fn insert(&mut self, rank: u32) {
        let w = rank as usize >> 6;
        self.bits[w] |= 1u64 << (rank & 63);
        self.lo = self.lo.min(w);
        self.hi = self.hi.max(w);
    }

    /// Calls `f` with every rank, smallest first, and empties the set.
    fn drain(&mut self, mut f: impl FnMut(u32)) {
        if self.lo <= self.hi {
            for (k, word) in self.bits[self.lo..=self.hi].iter_mut().enumerate() {
                let mut b = std::mem::take(word);
                while b != 0 {
                    f(((self.lo + k) << 6) as u32 | b.trailing_zeros());
                    b &= b - 1;
                }
            }
        }
        (self.lo, self.hi) = (usize::MAX, 0);
    }

    /// The n-th smallest rank (n ≥ 1; u32::MAX with fewer), and empties the set.
    fn take_nth(&mut self, n: usize) -> u32 {
        let (mut seen, mut nth) = (0, u32::MAX);
        self.drain(|rank| {
            seen += 1;
            if seen == n {
                nth = rank;
            }
        });
        nth
    }
}

/// Writes `ids[a]` at `out[place]` for a < ne, place = how many of `keys[..ne]` are smaller than
/// `keys[a]` (distinct keys): in key order. The places of all SMALL_RANK_SORT slots are counted at
/// once, one branch-free pass over them per key (the slots from ne on hold i32::MAX and are not
/// written). For ne ≤ SMALL_RANK_SORT; more extra leaders go through the rank bitmap (k + n/64
/// steps, with a branch per rank).
#[inline]
fn place_by_rank(keys: &[i32; MAX_LEADERS + 1], ids: &[u32], ne: usize, out: &mut [u32]) {
    let window: &[i32; SMALL_RANK_SORT] = keys[..SMALL_RANK_SORT].try_into().unwrap();
    let mut place = [0u32; SMALL_RANK_SORT];
    for &kb in &keys[..ne] {
        for (p, &ka) in place.iter_mut().zip(window) {
            *p += (kb < ka) as u32;
        }
    }
    for (&p, &id) in place[..ne].iter().zip(ids) {
        out[p as usize] = id;
    }
}

/// Sorts `v`; a pass when it is nearly sorted already (the candidates in last tick's order).
fn insertion_sort(v: &mut [Cand]) {
    for a in 1..v.len() {
        let x = v[a];
        let mut b = a;
        while b > 0 && v[b - 1].0 > x.0 {
            v[b] = v[b - 1];
            b -= 1;
        }
        v[b] = x;
    }
}

#[inline]
fn lt(a: (f64, u32), b: (f64, u32)) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 < b.1)
}

/// Seeded, order-independent link loss: a link (i sees j) drops at a tick with probability `p`.
fn link_dropped(seed: u64, tick: u64, i: u32, j: u32, p: f64) -> bool {
    let mut z = seed
        ^ tick.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ ((i as u64) << 32 | j as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    // splitmix64 finaliser
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    ((z >> 11) as f64 / (1u64 << 53) as f64) < p
}

/// Obstacles by grid cell, each registered in every cell within the largest R_sense of it.
struct ObstacleCells {
    x0: f64,
    y0: f64,
    nx: i64,
    ny: i64,
    cells: Vec<Vec<u32>>,
    empty: Vec<u32>,
}

impl ObstacleCells {
    fn new(obstacles: &[Obstacle], reach: f64) -> Self {
        if obstacles.is_empty() {
            return ObstacleCells { x0: 0.0, y0: 0.0, nx: 0, ny: 0, cells: vec![], empty: vec![] };
        }
        let (mut lo, mut hi) = (Vec2::repeat(f64::INFINITY), Vec2::repeat(f64::NEG_INFINITY));
        for o in obstacles {
            let (a, b) = o.footprint_rect();
            lo = lo.inf(&a);
            hi = hi.sup(&b);
        }
        lo -= Vec2::repeat(reach);
        hi += Vec2::repeat(reach);
        let nx = ((hi.x - lo.x) / OBSTACLE_CELL).ceil() as i64 + 1;
        let ny = ((hi.y - lo.y) / OBSTACLE_CELL).ceil() as i64 + 1;
        let mut cells = vec![Vec::new(); (nx * ny) as usize];
        for (k, o) in obstacles.iter().enumerate() {
            let (a, b) = o.footprint_rect();
            let (a, b) = (a - Vec2::repeat(reach), b + Vec2::repeat(reach));
            let (xa, xb) =
                (((a.x - lo.x) / OBSTACLE_CELL).floor() as i64, ((b.x - lo.x) / OBSTACLE_CELL).floor() as i64);
            let (ya, yb) =
                (((a.y - lo.y) / OBSTACLE_CELL).floor() as i64, ((b.y - lo.y) / OBSTACLE_CELL).floor() as i64);
            for y in ya.max(0)..=yb.min(ny - 1) {
                for x in xa.max(0)..=xb.min(nx - 1) {
                    cells[(y * nx + x) as usize].push(k as u32);
                }
            }
        }
        ObstacleCells { x0: lo.x, y0: lo.y, nx, ny, cells, empty: vec![] }
    }

    /// Obstacles that may be within the largest R_sense of `p` (a superset).
    fn near(&self, p: [f64; 2]) -> &[u32] {
        let cx = ((p[0] - self.x0) / OBSTACLE_CELL).floor() as i64;
        let cy = ((p[1] - self.y0) / OBSTACLE_CELL).floor() as i64;
        if cx < 0 || cy < 0 || cx >= self.nx || cy >= self.ny {
            return &self.empty;
        }
        &self.cells[(cy * self.nx + cx) as usize]
    }
}

#[cfg(test)]
mod own_buffer_tests {
    use super::*;
    use columba_model::{control, control_own};

    /// Views and commands in per-UAV buffers that skip the state tail of uninformed UAVs
    /// (`fill_own_view`, `control_own`, as over iceoryx2) fly the same trajectory, command for
    /// command, as full copies through one shared buffer; uninformed tails are zero throughout.
    #[test]
    fn own_buffers_skip_only_tails_that_stay_zero() {
        for scn in ["trap", "swarm30"] {
            let s = crate::scenario::load(scn).unwrap();
            let mut full = World::new(&s, 2, Variant::Pigeon).unwrap();
            let mut own = World::new(&s, 2, Variant::Pigeon).unwrap();
            let n = full.n_uavs();
            let (mut v, mut c) = (View::boxed(), Box::new(Command::zeroed()));
            let mut views: Vec<Box<View>> = (0..n).map(|_| View::boxed()).collect();
            let mut cmds: Vec<Box<Command>> = (0..n).map(|_| Box::new(Command::zeroed())).collect();
            let mut informed_tail_used = false;
            for t in 0..400 {
                if full.outcome().is_some() {
                    break;
                }
                full.prepare_tick();
                own.prepare_tick();
                for i in 0..n {
                    full.fill_view(i, &mut v);
                    control(&v, &mut c);
                    full.apply_command(i, &c);
                    own.fill_own_view(i, &mut views[i]);
                    control_own(&views[i], &mut cmds[i]);
                    own.apply_command(i, &cmds[i]);
                    assert_eq!(*cmds[i], *c, "{scn}: tick {t}, UAV {i}");
                    if own.is_informed(i) {
                        informed_tail_used |= cmds[i].state.stall_hist.iter().any(|&d| d != 0.0);
                    } else {
                        assert_eq!(views[i].state, v.state, "{scn}: tick {t}, UAV {i}: the view's state");
                    }
                }
                full.step();
                own.step();
            }
            assert!(informed_tail_used, "{scn}: no informed UAV wrote its stall window");
            assert_eq!(own.trajectory_hash(), full.trajectory_hash(), "{scn}");
        }
    }
}

#[cfg(test)]
mod loss_policy_tests {
    use super::*;
    use columba_model::wire::View;

    fn fly(policy: LossPolicy, ticks: usize) -> (World, [f64; 3]) {
        let mut s = crate::scenario::load("paper").unwrap();
        s.faults.loss_policy = policy;
        let mut w = World::new(&s, 1, Variant::Pigeon).unwrap();
        let mut tk = crate::tick::Ticker::new(&w, 1);
        tk.tick(&mut w);
        w.set_lost(4, true);
        let start = w.uav_state(4).pos;
        for _ in 0..ticks {
            tk.tick(&mut w);
        }
        (w, start)
    }

    /// The k_max nearest within R_comm of every UAV by brute force over all pairs (ties by id),
    /// from the positions the world saw this tick; link loss applied as the world does.
    fn brute_neighbours(w: &World, i: usize) -> (Vec<u32>, Vec<u32>) {
        let r2 = w.scenario.params.r_comm * w.scenario.params.r_comm;
        let (xi, yi) = (w.own_xy[i][0], w.own_xy[i][1]);
        let mut all: Vec<Cand> = (0..w.n)
            .filter(|&j| j != i)
            .map(|j| {
                let (dx, dy) = (w.seen_xy[j][0] - xi, w.seen_xy[j][1] - yi);
                Cand::new(dx * dx + dy * dy, j as u32, 0)
            })
            .filter(|c| c.d2() < r2)
            .filter(|c| {
                w.scenario.comm.loss == 0.0 || !link_dropped(w.seed, w.tick, i as u32, c.j(), w.scenario.comm.loss)
            })
            .collect();
        all.sort_unstable();
        // Leaders: better ranked, not lost, among all within range; the max_leaders best kept.
        let my_rank = w.rank[i];
        let mut leaders: Vec<u32> =
            all.iter().map(|c| c.j()).filter(|&j| !w.lost[j as usize] && w.rank[j as usize] < my_rank).collect();
        leaders.sort_by_key(|&j| w.rank[j as usize]);
        leaders.truncate(w.scenario.rules.max_leaders as usize);
        all.truncate(w.scenario.params.k_max as usize);
        let nbr = all.iter().map(|c| c.j() | if leaders.contains(&c.j()) { 1 << 31 } else { 0 }).collect();
        // The kept leaders outside the neighbours, best ranked first (only with a full list).
        let extra = if all.len() == w.scenario.params.k_max as usize {
            leaders.iter().copied().filter(|j| !all.iter().any(|c| c.j() == *j)).collect()
        } else {
            vec![]
        };
        (nbr, extra)
    }

    /// The candidate lists change the cost, never the result: every tick, every UAV's
    /// neighbours are the brute-force k nearest, with the brute-force leader flags and extra
    /// leaders (few max_leaders, so the cut by rank is exercised), through rebuilds, a
    /// communication delay (own and seen positions differ) and link loss.
    #[test]
    fn neighbours_from_candidate_lists_equal_brute_force_every_tick() {
        let cases =
            [("swarm30", 0, 0.0, 64), ("swarm30", 3, 0.0, 3), ("swarm-200", 0, 0.1, 64), ("swarm-200", 0, 0.0, 7)];
        for (scn, delay, loss, max_leaders) in cases.into_iter().chain([("paper", 2, 0.2, 2)]) {
            let mut s = crate::scenario::load(scn).unwrap();
            s.comm.delay_ticks = delay;
            s.comm.loss = loss;
            s.rules.max_leaders = max_leaders;
            let mut w = World::new(&s, 3, Variant::Pigeon).unwrap();
            let mut v = View::boxed();
            let mut c = Box::new(Command::zeroed());
            for t in 0..300 {
                if t == 50 && delay == 0 {
                    // Lost UAVs among the candidates: in range, never leaders.
                    for i in (3..w.n).step_by(7) {
                        w.set_lost(i, true);
                    }
                }
                w.prepare_tick();
                for i in 0..w.n {
                    let got = w.nbr[i * MAX_NEIGHBOURS..][..w.n_nbr[i] as usize].to_vec();
                    let extra = w.extra[i * MAX_LEADERS..][..w.n_extra[i] as usize].to_vec();
                    let at = format!("{scn} delay {delay} loss {loss} max_leaders {max_leaders}: tick {t}, UAV {i}");
                    assert_eq!((got, extra), brute_neighbours(&w, i), "{at}");
                }
                for i in 0..w.n {
                    w.fill_view(i, &mut v);
                    columba_model::control(&v, &mut c);
                    w.apply_command(i, &c);
                }
                w.step();
            }
            assert!(w.candidates.rebuilds > 3, "{scn}: {} rebuilds in 300 ticks", w.candidates.rebuilds);
        }
    }

    #[test]
    fn a_lost_uav_lands_and_stays_down() {
        let (w, _) = fly(LossPolicy::Land, 400);
        assert_eq!(w.uav_state(4).pos[2], 0.0);
        assert!(w.is_landed(4));
        let p = w.uav_state(4).pos;
        let (w2, _) = fly(LossPolicy::Land, 450);
        assert_eq!(w2.uav_state(4).pos, p, "landed UAVs do not move");
    }

    #[test]
    fn a_loitering_uav_circles_near_where_it_was_lost() {
        let (w, start) = fly(LossPolicy::Loiter, 600);
        let p = w.uav_state(4).pos;
        let d = ((p[0] - start[0]).powi(2) + (p[1] - start[1]).powi(2)).sqrt();
        // Type B: V_min 12 m/s at 20°/s turns on a circle of about 34 m radius.
        assert!(d < 120.0, "drifted {d} m");
        assert!((p[2] - start[2]).abs() < 15.0);
        let (h, _) = fly(LossPolicy::Hold, 600);
        let q = h.uav_state(4).pos;
        assert!(((q[0] - start[0]).powi(2) + (q[1] - start[1]).powi(2)).sqrt() > 500.0, "hold flies on");
    }
}
