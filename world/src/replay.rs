//! A distributed run's control log, and its exact replay in process.
//!
//! The host's tick is the in-process tick ([`crate::tick`]) but for what its agents and its
//! supervision decide: when a UAV is flagged lost or live again, which commands it does not apply,
//! and which commands it applies that were not computed from the tick's own view (a late command
//! in real time; a restarted agent's UAV flying its predecessor's last one). [`ControlLog`] holds
//! exactly those facts, in tick order; a run without faults has an empty log. [`run_logged`]
//! re-runs the scenario with the in-process controllers and the log applied where the host applied
//! it, and so flies the host's run bit for bit.
//!
//! Against the in-process tick, the log's events are:
//! - [`LostFlag`]: the world's lost flag of a UAV changed at a tick, before its snapshot (its views
//!   show it) or after its commands were gathered (before they are applied);
//! - [`Skipped`]: a UAV's command was not applied at the ticks `from..=to` though the world did
//!   not flag it lost;
//! - [`Substituted`]: a UAV flew at the ticks `from..=to` a command that was not computed from
//!   that tick's view (or flew one while flagged lost): the tick it was computed from, and the
//!   command itself.
use crate::scenario::{Scenario, ScenarioError};
use crate::sim::Loss;
use crate::tick::{Hooks, Ticker};
use crate::world::{Summary, Variant, World};
use columba_model::wire::Command;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Where in a host tick a lost flag changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(into = "u8", try_from = "u8")]
#[repr(u8)]
pub enum Phase {
    /// Before the tick's snapshot: the tick's views show it.
    BeforeViews = 0,
    /// After the tick's commands were gathered, before they are applied.
    AfterGather = 1,
}

impl From<Phase> for u8 {
    fn from(p: Phase) -> u8 {
        p as u8
    }
}

impl TryFrom<u8> for Phase {
    type Error = String;
    fn try_from(v: u8) -> Result<Phase, String> {
        match v {
            0 => Ok(Phase::BeforeViews),
            1 => Ok(Phase::AfterGather),
            _ => Err(format!("phase {v}: expected 0 (before the views) or 1 (after the gather)")),
        }
    }
}

/// UAV `uav`'s lost flag set to `lost` at tick `tick`, in phase `phase`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LostFlag {
    pub tick: u64,
    pub uav: u32,
    pub phase: Phase,
    pub lost: bool,
}

/// UAV `uav`'s command not applied at the ticks `from..=to`, the world not flagging it lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Skipped {
    pub uav: u32,
    pub from: u64,
    pub to: u64,
}

/// UAV `uav` flew `command` at the ticks `from..=to`: computed from the view of tick
/// `computed_at`, not from that of the tick it was applied at (or applied while flagged lost).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Substituted {
    pub uav: u32,
    pub from: u64,
    pub to: u64,
    pub computed_at: u64,
    /// The whole command as the host held it (its setpoints, state echo and counters).
    #[serde(with = "command_serde")]
    pub command: Command,
}

impl Substituted {
    /// Commanded speed V_c (m/s).
    pub fn v_c(&self) -> f64 {
        self.command.v_c
    }
    /// Commanded heading ψ_c (rad).
    pub fn psi_c(&self) -> f64 {
        self.command.psi_c
    }
    /// Commanded altitude h_c (m).
    pub fn h_c(&self) -> f64 {
        self.command.h_c
    }
    /// Commanded point-mass force u (N).
    pub fn u(&self) -> [f64; 3] {
        self.command.u
    }
}

/// One event of a [`ControlLog`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlEvent {
    LostFlag(LostFlag),
    Skipped(Skipped),
    Substituted(Box<Substituted>),
}

impl ControlEvent {
    /// [`ControlEvent::kind`] of a [`LostFlag`].
    pub const KIND_LOST_FLAG: u8 = 0;
    /// [`ControlEvent::kind`] of a [`Skipped`].
    pub const KIND_SKIPPED: u8 = 1;
    /// [`ControlEvent::kind`] of a [`Substituted`].
    pub const KIND_SUBSTITUTED: u8 = 2;

    pub fn kind(&self) -> u8 {
        match self {
            ControlEvent::LostFlag(_) => Self::KIND_LOST_FLAG,
            ControlEvent::Skipped(_) => Self::KIND_SKIPPED,
            ControlEvent::Substituted(_) => Self::KIND_SUBSTITUTED,
        }
    }

    /// The tick it happens at, or its first.
    pub fn tick(&self) -> u64 {
        match self {
            ControlEvent::LostFlag(f) => f.tick,
            ControlEvent::Skipped(s) => s.from,
            ControlEvent::Substituted(s) => s.from,
        }
    }

    /// Its last tick.
    pub fn last_tick(&self) -> u64 {
        match self {
            ControlEvent::LostFlag(f) => f.tick,
            ControlEvent::Skipped(s) => s.to,
            ControlEvent::Substituted(s) => s.to,
        }
    }

    pub fn uav(&self) -> u32 {
        match self {
            ControlEvent::LostFlag(f) => f.uav,
            ControlEvent::Skipped(s) => s.uav,
            ControlEvent::Substituted(s) => s.uav,
        }
    }
}

impl std::fmt::Display for ControlEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ticks = |f: &mut std::fmt::Formatter<'_>, a: u64, b: u64| match a == b {
            true => write!(f, "at tick {a}"),
            false => write!(f, "at ticks {a}..={b}"),
        };
        match self {
            ControlEvent::LostFlag(e) => {
                let state = if e.lost { "lost" } else { "live again" };
                let phase = match e.phase {
                    Phase::BeforeViews => "before its views",
                    Phase::AfterGather => "after gathering its commands",
                };
                write!(f, "the host flagged UAV {} {state} at tick {}, {phase}", e.uav, e.tick)
            }
            ControlEvent::Skipped(e) => {
                write!(f, "the host did not apply UAV {}'s command ", e.uav)?;
                ticks(f, e.from, e.to)?;
                write!(f, " (no answer applied, the UAV not flagged lost)")
            }
            ControlEvent::Substituted(e) => {
                write!(f, "UAV {} flew the command computed from tick {}'s view ", e.uav, e.computed_at)?;
                ticks(f, e.from, e.to)
            }
        }
    }
}

/// What makes a host's run differ from the in-process run of its scenario, seed and controller:
/// its events in tick order (the tick of a run of ticks is its first; within a tick, flags before
/// the views, then flags after the gather, then runs).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ControlLog {
    pub events: Vec<ControlEvent>,
}

impl ControlLog {
    pub fn is_empty(&self) -> bool {
        self.events.is_empty()
    }

    pub fn len(&self) -> usize {
        self.events.len()
    }

    /// The log of `columba sim --lose`: each UAV flagged lost before the views of the first tick
    /// at or after its loss time, as [`crate::sim::run`] does (the earliest of a UAV's losses).
    pub fn from_losses(scn: &Scenario, losses: &[Loss]) -> ControlLog {
        let dt = scn.params.dt_ctrl;
        let eps = 1e-9 * dt;
        let mut first: Vec<(u64, u32)> = Vec::new();
        for l in losses {
            // The first tick k with k·dt + eps ≥ t, as the loop compares it.
            let mut k = ((l.t - eps) / dt).ceil().max(0.0) as u64;
            while (k as f64 * dt) + eps < l.t {
                k += 1;
            }
            while k > 0 && ((k - 1) as f64 * dt) + eps >= l.t {
                k -= 1;
            }
            match first.iter_mut().find(|(_, u)| *u == l.uav) {
                Some(e) => e.0 = e.0.min(k),
                None => first.push((k, l.uav)),
            }
        }
        first.sort_unstable();
        let events = first
            .into_iter()
            .map(|(tick, uav)| ControlEvent::LostFlag(LostFlag { tick, uav, phase: Phase::BeforeViews, lost: true }))
            .collect();
        ControlLog { events }
    }

    /// Checks the log against a world of `n` UAVs: UAVs in range, events in tick order, runs
    /// with `from <= to`.
    pub fn check(&self, n: usize) -> Result<(), String> {
        let mut prev = 0;
        for (k, e) in self.events.iter().enumerate() {
            if e.uav() as usize >= n {
                return Err(format!("event {k} ({e}): UAV {} out of range (the swarm has {n} UAVs)", e.uav()));
            }
            if e.tick() < prev {
                return Err(format!("event {k} ({e}): before tick {prev} of the event ahead of it"));
            }
            if e.last_tick() < e.tick() {
                return Err(format!("event {k} ({e}): ends before it starts"));
            }
            prev = e.tick();
        }
        Ok(())
    }

    /// A short sentence naming the event to blame for a difference at (`tick`, `uav`): the
    /// log's last event at or before `tick` touching `uav`, or else touching one of `related`
    /// (its neighbours, its agent's other UAVs).
    pub fn blame(&self, tick: u64, uav: u32, related: &[u32]) -> String {
        let before = || self.events.iter().rev().filter(|e| e.tick() <= tick);
        if let Some(e) = before().find(|e| e.uav() == uav) {
            return format!("last recorded event of UAV {uav} at or before tick {tick}: {e}");
        }
        if let Some(e) = before().find(|e| related.contains(&e.uav())) {
            return format!("no recorded event of UAV {uav} at or before tick {tick}; of a UAV related to it: {e}");
        }
        format!("no recorded event of UAV {uav} or a UAV related to it at or before tick {tick}")
    }
}

/// How the host applied a UAV's command at a tick, against the in-process tick.
#[derive(Debug, Clone, Copy)]
pub enum Applied<'a> {
    /// As in process: the command of the tick's own view if the world does not flag the UAV
    /// lost, none if it does.
    AsInProcess,
    /// None, the world not flagging the UAV lost.
    Skipped,
    /// This one (`Command::tick` says from which view), not computed from the tick's own view or
    /// applied while the world flags the UAV lost.
    Substituted(&'a Command),
}

/// Builds a [`ControlLog`] as a run goes: runs of ticks grow in place, and nothing is allocated
/// while every tick is as in process.
#[derive(Debug, Clone)]
pub struct ControlRecorder {
    log: ControlLog,
    /// Per UAV: the index of its open run in the log, or `usize::MAX`.
    open: Vec<usize>,
}

impl ControlRecorder {
    pub fn new(n_uavs: usize) -> ControlRecorder {
        ControlRecorder { log: ControlLog::default(), open: vec![usize::MAX; n_uavs] }
    }

    /// UAV `uav`'s lost flag changed to `lost` at tick `tick` in phase `phase`.
    pub fn lost_flag(&mut self, tick: u64, uav: usize, phase: Phase, lost: bool) {
        self.log.events.push(ControlEvent::LostFlag(LostFlag { tick, uav: uav as u32, phase, lost }));
    }

    /// How UAV `uav`'s command was applied at tick `tick` (every tick, every UAV, after the
    /// tick's lost flags).
    pub fn applied(&mut self, tick: u64, uav: usize, how: Applied) {
        let open = self.open[uav];
        let run = self.log.events.get_mut(open);
        match how {
            Applied::AsInProcess => {
                if open != usize::MAX {
                    self.open[uav] = usize::MAX;
                }
            }
            Applied::Skipped => match run {
                Some(ControlEvent::Skipped(s)) if s.to + 1 == tick => s.to = tick,
                _ => self.open_run(uav, ControlEvent::Skipped(Skipped { uav: uav as u32, from: tick, to: tick })),
            },
            Applied::Substituted(c) => match run {
                Some(ControlEvent::Substituted(s)) if s.to + 1 == tick && s.command == *c => s.to = tick,
                _ => {
                    let s = Substituted { uav: uav as u32, from: tick, to: tick, computed_at: c.tick, command: *c };
                    self.open_run(uav, ControlEvent::Substituted(Box::new(s)))
                }
            },
        }
    }

    fn open_run(&mut self, uav: usize, e: ControlEvent) {
        self.open[uav] = self.log.events.len();
        self.log.events.push(e);
    }

    pub fn log(&self) -> &ControlLog {
        &self.log
    }

    /// The log so far; the recorder starts again empty.
    pub fn take(&mut self) -> ControlLog {
        self.open.fill(usize::MAX);
        std::mem::take(&mut self.log)
    }
}

/// The in-process control stage with a log applied ([`Hooks`] of [`Ticker::tick_hooked`]).
struct Logged<'l> {
    log: &'l ControlLog,
    /// The first event not yet taken.
    next: usize,
    tick: u64,
    /// This tick's flags after the gather, in order.
    after: Vec<(usize, bool)>,
    /// Per UAV: the event of its latest run of ticks.
    run: Vec<Option<usize>>,
    informed: Vec<bool>,
    /// Per UAV: lost at the snapshot, and its command of this tick's view applies.
    force: Vec<bool>,
}

impl<'l> Logged<'l> {
    fn new(world: &World, log: &'l ControlLog) -> Logged<'l> {
        let n = world.n_uavs();
        Logged {
            log,
            next: 0,
            tick: 0,
            after: Vec::new(),
            run: vec![None; n],
            informed: (0..n).map(|i| world.is_informed(i)).collect(),
            force: vec![false; n],
        }
    }

    /// Takes the events of the world's tick (and any still behind it): the flags before the
    /// views applied, the others kept for the gather; then which lost UAVs' controllers run.
    fn before_tick(&mut self, world: &mut World) {
        let tick = world.tick();
        self.tick = tick;
        self.after.clear();
        while let Some(e) = self.log.events.get(self.next)
            && e.tick() <= tick
        {
            match e {
                ControlEvent::LostFlag(f) if f.phase == Phase::BeforeViews => world.set_lost(f.uav as usize, f.lost),
                ControlEvent::LostFlag(f) if f.tick == tick => self.after.push((f.uav as usize, f.lost)),
                // (A flag after a gather already flown: at once.)
                ControlEvent::LostFlag(f) => world.set_lost(f.uav as usize, f.lost),
                ControlEvent::Skipped(_) | ControlEvent::Substituted(_) => self.run[e.uav() as usize] = Some(self.next),
            }
            self.next += 1;
        }
        for i in 0..self.force.len() {
            self.force[i] = world.is_lost(i) && self.active(i).is_none() && !self.lost_after_gather(i, true);
        }
    }

    /// UAV `i`'s run covering this tick.
    fn active(&self, i: usize) -> Option<&'l ControlEvent> {
        let e = &self.log.events[self.run[i]?];
        (e.last_tick() >= self.tick).then_some(e)
    }

    /// UAV `i`'s lost flag after this tick's gather, `now` the flag before it.
    fn lost_after_gather(&self, i: usize, now: bool) -> bool {
        self.after.iter().filter(|(u, _)| *u == i).fold(now, |_, &(_, lost)| lost)
    }
}

impl Hooks for Logged<'_> {
    fn gather(&mut self, world: &mut World, cmds: &mut [Command]) {
        for &(i, lost) in &self.after {
            world.set_lost(i, lost);
        }
        for (i, cmd) in cmds.iter_mut().enumerate() {
            if let Some(ControlEvent::Substituted(s)) = self.active(i) {
                cmd.copy_from(&s.command, self.informed[i]);
            }
        }
    }

    fn applies(&self, world: &World, i: usize) -> bool {
        match self.active(i) {
            Some(ControlEvent::Skipped(_)) => false,
            Some(_) => true,
            None => !world.is_lost(i),
        }
    }
}

/// Runs a scenario in process to arrival or t_max, or until after the first tick at which `stop`
/// is set, with the control log of a host's run applied: the host's run bit for bit (an empty
/// log: [`crate::sim::run_until`]'s without losses). `on_tick` sees the world after every tick.
pub fn run_logged(
    scn: &Scenario,
    seed: u64,
    variant: Variant,
    log: &ControlLog,
    stop: &AtomicBool,
    mut on_tick: impl FnMut(&World),
) -> Result<Summary, ScenarioError> {
    log.check(scn.n_uavs()).map_err(|m| ScenarioError::invalid(&scn.name, "control log", m))?;
    let t0 = Instant::now();
    let mut world = World::new(scn, seed, variant)?;
    let mut ticker = Ticker::new(&world, 1);
    let mut ctl = Logged::new(&world, log);
    while world.outcome().is_none() && !stop.load(Ordering::Relaxed) {
        ctl.before_tick(&mut world);
        let force = std::mem::take(&mut ctl.force);
        ticker.tick_hooked(&mut world, &force, &mut ctl);
        ctl.force = force;
        on_tick(&world);
    }
    Ok(world.summary(t0.elapsed().as_secs_f64()))
}

/// A [`Command`] as plain serde fields (its long arrays as sequences).
mod command_serde {
    use columba_model::wire::{Command, ControllerState, MAX_OBSTACLES, STALL_SLOTS};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    struct Fields {
        version: u32,
        uav: u32,
        tick: u64,
        incarnation: u32,
        kind: u32,
        v_c: f64,
        psi_c: f64,
        h_c: f64,
        u: [f64; 3],
        recv_stamp_ns: u64,
        send_stamp_ns: u64,
        activated: u32,
        overridden: u32,
        state: State,
        force: [f64; 3],
    }

    #[derive(Serialize, Deserialize)]
    struct State {
        mode_h: u32,
        temp_active: u32,
        temp_blocked: u32,
        n_sensed_prev: u32,
        t_last_trigger: f64,
        stall_window_start: f64,
        temp_target: [f64; 2],
        lead_mem_t: f64,
        lead_mem_pos: [f64; 2],
        lead_mem_vel: [f64; 2],
        escape_side: i32,
        stall_hist: Vec<f64>,
        sensed_prev: Vec<u32>,
    }

    pub fn serialize<S: Serializer>(c: &Command, s: S) -> Result<S::Ok, S::Error> {
        let st = &c.state;
        Fields {
            version: c.version,
            uav: c.uav,
            tick: c.tick,
            incarnation: c.incarnation,
            kind: c.kind,
            v_c: c.v_c,
            psi_c: c.psi_c,
            h_c: c.h_c,
            u: c.u,
            recv_stamp_ns: c.recv_stamp_ns,
            send_stamp_ns: c.send_stamp_ns,
            activated: c.activated,
            overridden: c.overridden,
            state: State {
                mode_h: st.mode_h,
                temp_active: st.temp_active,
                temp_blocked: st.temp_blocked,
                n_sensed_prev: st.n_sensed_prev,
                t_last_trigger: st.t_last_trigger,
                stall_window_start: st.stall_window_start,
                temp_target: st.temp_target,
                lead_mem_t: st.lead_mem_t,
                lead_mem_pos: st.lead_mem_pos,
                lead_mem_vel: st.lead_mem_vel,
                escape_side: st.escape_side,
                stall_hist: st.stall_hist.to_vec(),
                sensed_prev: st.sensed_prev.to_vec(),
            },
            force: c.force,
        }
        .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Command, D::Error> {
        use serde::de::Error;
        let f = Fields::deserialize(d)?;
        let s = f.state;
        let stall_hist: [f64; STALL_SLOTS] = s.stall_hist.try_into().map_err(|v: Vec<f64>| {
            D::Error::custom(format!("stall_hist: {} values, expected {STALL_SLOTS}", v.len()))
        })?;
        let sensed_prev: [u32; MAX_OBSTACLES] = s.sensed_prev.try_into().map_err(|v: Vec<u32>| {
            D::Error::custom(format!("sensed_prev: {} values, expected {MAX_OBSTACLES}", v.len()))
        })?;
        let mut state = ControllerState::zeroed();
        state.mode_h = s.mode_h;
        state.temp_active = s.temp_active;
        state.temp_blocked = s.temp_blocked;
        state.n_sensed_prev = s.n_sensed_prev;
        state.t_last_trigger = s.t_last_trigger;
        state.stall_window_start = s.stall_window_start;
        state.temp_target = s.temp_target;
        state.lead_mem_t = s.lead_mem_t;
        state.lead_mem_pos = s.lead_mem_pos;
        state.lead_mem_vel = s.lead_mem_vel;
        state.escape_side = s.escape_side;
        state.stall_hist = stall_hist;
        state.sensed_prev = sensed_prev;
        let mut c = Command::zeroed();
        c.version = f.version;
        c.uav = f.uav;
        c.tick = f.tick;
        c.incarnation = f.incarnation;
        c.kind = f.kind;
        c.v_c = f.v_c;
        c.psi_c = f.psi_c;
        c.h_c = f.h_c;
        c.u = f.u;
        c.recv_stamp_ns = f.recv_stamp_ns;
        c.send_stamp_ns = f.send_stamp_ns;
        c.activated = f.activated;
        c.overridden = f.overridden;
        c.state = state;
        c.force = f.force;
        Ok(c)
    }
}

/// A fingerprint of UAV `i` after a tick: the bits of its kinematic state and its controller
/// state, its mode, safety and lost flags (equal fingerprints: equal bits, but for a 64-bit
/// hash's collisions).
pub fn uav_fingerprint(w: &World, i: usize) -> u64 {
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    let s = w.uav_state(i);
    let c = w.controller_state(i);
    let floats = [s.pos[0], s.pos[1], s.pos[2], s.speed, s.heading, s.zdot, s.vel_pm[0], s.vel_pm[1], s.vel_pm[2]];
    let more = [c.t_last_trigger, c.stall_window_start, c.temp_target[0], c.temp_target[1], c.lead_mem_t];
    let mem = [c.lead_mem_pos[0], c.lead_mem_pos[1], c.lead_mem_vel[0], c.lead_mem_vel[1]];
    for v in floats.iter().chain(&more).chain(&mem).chain(&c.stall_hist) {
        h.update(&v.to_bits().to_le_bytes());
    }
    let ints = [c.mode_h, c.temp_active, c.temp_blocked, c.n_sensed_prev, c.escape_side as u32];
    for v in ints.iter().chain(&c.sensed_prev) {
        h.update(&v.to_le_bytes());
    }
    h.update(&[w.mode_h(i) as u8, w.safety_active(i) as u8, w.is_lost(i) as u8]);
    h.digest()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::run_until;
    use columba_model::control;
    use columba_model::wire::View;
    use std::collections::HashMap;

    fn paper(t_max: f64) -> Scenario {
        let mut s = crate::scenario::load("paper").unwrap();
        s.mission.t_max = t_max;
        s
    }

    /// Every UAV's fingerprint after every tick.
    fn fingerprints(w: &World) -> Vec<u64> {
        (0..w.n_uavs()).map(|i| uav_fingerprint(w, i)).collect()
    }

    fn logged(s: &Scenario, log: &ControlLog) -> (Summary, Vec<Vec<u64>>) {
        let mut seen = Vec::new();
        let sum =
            run_logged(s, 2, Variant::Pigeon, log, &AtomicBool::new(false), |w| seen.push(fingerprints(w))).unwrap();
        (sum, seen)
    }

    /// The first (tick, UAV) at which two runs' fingerprints differ.
    fn first_difference(a: &[Vec<u64>], b: &[Vec<u64>]) -> Option<(usize, usize)> {
        if a.len() != b.len() {
            return Some((a.len().min(b.len()), usize::MAX));
        }
        a.iter().zip(b).enumerate().find_map(|(t, (x, y))| x.iter().zip(y).position(|(p, q)| p != q).map(|i| (t, i)))
    }

    #[test]
    fn an_empty_log_flies_the_in_process_bits() {
        let s = paper(30.0);
        let mut want = Vec::new();
        let sim = run_until(&s, 2, Variant::Pigeon, 1, &[], &AtomicBool::new(false), |w| want.push(fingerprints(w)));
        let sim = sim.unwrap();
        let (got, seen) = logged(&s, &ControlLog::default());
        assert_eq!(got.trajectory_hash, sim.trajectory_hash);
        assert_eq!(first_difference(&seen, &want), None);
        assert_eq!(got.ticks, 300);
    }

    #[test]
    fn the_log_of_losses_flies_the_in_process_losses() {
        let s = paper(30.0);
        let losses = [Loss { uav: 3, t: 20.0 }, Loss { uav: 7, t: 4.05 }, Loss { uav: 3, t: 25.0 }];
        let log = ControlLog::from_losses(&s, &losses);
        assert_eq!(log.len(), 2, "{log:?}");
        let mut want = Vec::new();
        let stop = AtomicBool::new(false);
        let sim = run_until(&s, 2, Variant::Pigeon, 1, &losses, &stop, |w| want.push(fingerprints(w))).unwrap();
        let (got, seen) = logged(&s, &log);
        assert_eq!(got.trajectory_hash, sim.trajectory_hash);
        assert_eq!(first_difference(&seen, &want), None);
    }

    /// What a host does differently at a tick, as a plain tick does it.
    #[derive(Default)]
    struct Script {
        before: Vec<(usize, bool)>,
        after: Vec<(usize, bool)>,
        /// UAVs flagged lost at the snapshot whose commands are computed anyway.
        answer_lost: Vec<usize>,
        skip: Vec<usize>,
        /// (UAV, the tick whose command it flies).
        stale: Vec<(usize, u64)>,
    }

    /// A host's run as a plain tick (full views, one by one) with `script`'s deviations, and its
    /// control log recorded as the host records it.
    fn scripted(s: &Scenario, script: impl Fn(u64) -> Script) -> (Summary, Vec<Vec<u64>>, ControlLog) {
        let mut w = World::new(s, 2, Variant::Pigeon).unwrap();
        let n = w.n_uavs();
        let mut rec = ControlRecorder::new(n);
        let (mut v, mut cmds) = (View::boxed(), vec![Command::zeroed(); n]);
        let mut computed: HashMap<(u64, usize), Command> = HashMap::new();
        let mut seen = Vec::new();
        while w.outcome().is_none() {
            let k = w.tick();
            let sc = script(k);
            for &(i, lost) in &sc.before {
                if w.is_lost(i) != lost {
                    rec.lost_flag(k, i, Phase::BeforeViews, lost);
                    w.set_lost(i, lost);
                }
            }
            w.prepare_tick();
            for (i, cmd) in cmds.iter_mut().enumerate() {
                if !w.is_lost(i) || sc.answer_lost.contains(&i) {
                    w.fill_view(i, &mut v);
                    control(&v, cmd);
                    computed.insert((k, i), *cmd);
                }
            }
            for &(i, lost) in &sc.after {
                if w.is_lost(i) != lost {
                    rec.lost_flag(k, i, Phase::AfterGather, lost);
                    w.set_lost(i, lost);
                }
            }
            for (i, cmd) in cmds.iter_mut().enumerate() {
                if let Some(&(_, j)) = sc.stale.iter().find(|(u, _)| *u == i) {
                    *cmd = computed[&(j, i)];
                }
                let applies = !sc.skip.contains(&i) && (!w.is_lost(i) || sc.stale.iter().any(|(u, _)| *u == i));
                let how = match (applies, w.is_lost(i)) {
                    (false, false) => Applied::Skipped,
                    (false, true) => Applied::AsInProcess,
                    (true, false) if cmd.tick == k => Applied::AsInProcess,
                    (true, _) => Applied::Substituted(cmd),
                };
                rec.applied(k, i, how);
                if applies {
                    w.apply_command(i, cmd);
                }
            }
            w.step();
            seen.push(fingerprints(&w));
        }
        (w.summary(0.0), seen, rec.take())
    }

    /// The scripted run and `run_logged` with its log fly the same bits, tick by tick; the
    /// log's events are of `kinds` and there are `len` of them.
    fn check(script: impl Fn(u64) -> Script, kinds: &[u8], len: usize) -> ControlLog {
        let s = paper(30.0);
        let (want, want_seen, log) = scripted(&s, script);
        assert_eq!(log.len(), len, "{log:#?}");
        assert!(log.events.iter().all(|e| kinds.contains(&e.kind())), "{log:#?}");
        let (got, seen) = logged(&s, &log);
        if let Some((t, i)) = first_difference(&seen, &want_seen) {
            panic!("differs at tick {t}, UAV {i}: {}", log.blame(t as u64, i as u32, &[]));
        }
        assert_eq!(got.trajectory_hash, want.trajectory_hash);
        // Against the run without the events: they changed the flight.
        let (plain, _) = logged(&s, &ControlLog::default());
        assert_ne!(plain.trajectory_hash, want.trajectory_hash, "the events changed nothing");
        // Through serde and back, the same log.
        let back: ControlLog = serde_json::from_str(&serde_json::to_string(&log).unwrap()).unwrap();
        assert_eq!(back, log);
        log
    }

    #[test]
    fn flags_before_the_views_replay() {
        // UAV 3 lost from tick 100, back at tick 180; UAV 5 lost from tick 150 to the end.
        let log = check(
            |k| Script {
                before: match k {
                    100 => vec![(3, true)],
                    150 => vec![(5, true)],
                    180 => vec![(3, false)],
                    _ => vec![],
                },
                ..Default::default()
            },
            &[ControlEvent::KIND_LOST_FLAG],
            3,
        );
        assert_eq!(
            log.events[0],
            ControlEvent::LostFlag(LostFlag { tick: 100, uav: 3, phase: Phase::BeforeViews, lost: true })
        );
    }

    #[test]
    fn flags_after_the_gather_replay() {
        // Lost after its command of tick 100 was computed (not applied); back after the gather of
        // tick 180, its command computed from a view that flags it lost (an agent ready while
        // the views went out).
        check(
            |k| Script {
                after: match k {
                    100 => vec![(3, true)],
                    180 => vec![(3, false)],
                    _ => vec![],
                },
                answer_lost: if k == 180 { vec![3] } else { vec![] },
                ..Default::default()
            },
            &[ControlEvent::KIND_LOST_FLAG],
            2,
        );
    }

    #[test]
    fn skipped_commands_replay_as_one_run() {
        let log = check(
            |k| Script { skip: if (60..=140).contains(&k) { vec![4] } else { vec![] }, ..Default::default() },
            &[ControlEvent::KIND_SKIPPED],
            1,
        );
        assert_eq!(log.events[0], ControlEvent::Skipped(Skipped { uav: 4, from: 60, to: 140 }));
    }

    #[test]
    fn substituted_commands_replay() {
        // UAV 6 flies at ticks 80..=90 its command of tick 79 (one run), and at tick 120 that
        // of tick 118 (late by two), then at 121 that of 120: two more runs.
        let log = check(
            |k| Script {
                stale: match k {
                    80..=90 => vec![(6, 79)],
                    120 => vec![(6, 118)],
                    121 => vec![(6, 120)],
                    _ => vec![],
                },
                ..Default::default()
            },
            &[ControlEvent::KIND_SUBSTITUTED],
            3,
        );
        let ControlEvent::Substituted(s) = &log.events[0] else { panic!("{log:?}") };
        assert_eq!((s.uav, s.from, s.to, s.computed_at, s.command.tick), (6, 80, 90, 79, 79));
        assert_eq!((s.v_c(), s.psi_c(), s.h_c(), s.u()), (s.command.v_c, s.command.psi_c, s.command.h_c, s.command.u));
    }

    #[test]
    fn a_restart_replays() {
        // Lost after the gather of tick 100; live again after the gather of tick 150, flying its
        // old command (of tick 99) there, skipped at 151 (no answer yet), then its own again.
        check(
            |k| Script {
                after: match k {
                    100 => vec![(2, true)],
                    150 => vec![(2, false)],
                    _ => vec![],
                },
                stale: if k == 150 { vec![(2, 99)] } else { vec![] },
                skip: if k == 151 { vec![2] } else { vec![] },
                ..Default::default()
            },
            &[ControlEvent::KIND_LOST_FLAG, ControlEvent::KIND_SKIPPED, ControlEvent::KIND_SUBSTITUTED],
            4,
        );
    }

    #[test]
    fn blame_names_the_last_event_of_the_uav_or_a_related_one() {
        let mut rec = ControlRecorder::new(10);
        rec.lost_flag(200, 3, Phase::AfterGather, true);
        for k in 210..=220 {
            rec.applied(k, 5, Applied::Skipped);
        }
        rec.applied(221, 5, Applied::AsInProcess);
        let log = rec.take();
        assert_eq!(log.len(), 2);
        let b = log.blame(201, 3, &[]);
        assert!(b.contains("UAV 3 lost at tick 200, after gathering its commands"), "{b}");
        let b = log.blame(230, 4, &[5]);
        assert!(b.contains("not apply UAV 5's command at ticks 210..=220"), "{b}");
        assert_eq!(log.blame(100, 3, &[5]), "no recorded event of UAV 3 or a UAV related to it at or before tick 100");
        assert!(log.check(10).is_ok());
        assert!(log.check(4).unwrap_err().contains("UAV 5 out of range"));
    }
}
