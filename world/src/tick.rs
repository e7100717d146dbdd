//! One control tick, written once. [`Ticker::tick`] is what `columba sim`, `columba compare`,
//! `columba replay`, the examples and the benchmarks run:
//!
//! 1. **prepare**: [`World::prepare_snapshot`] (bodies, communication delay, candidate lists);
//! 2. **control**: per range of UAVs, each UAV's neighbourhood ([`Lists::prepare_uav`]), its view
//!    ([`Lists::fill_with`]), its controller ([`control_on_state`]) and its command, then every
//!    command applied in UAV order ([`World::apply_command`]);
//! 3. **step**: [`World::step_split`] (substeps, checks, metrics, hash).
//!
//! With T threads the UAVs are cut into T ranges and each range runs on a thread of its own
//! (this thread takes the last); a UAV's lists, view and command do not depend on the cut, and
//! the commands are applied in UAV order, so every T flies the same bits (tested). A lost UAV's
//! controller does not run: it holds its last command.
use crate::pool::{Exec, Pool};
use crate::world::{Frozen, Lists, World};
use columba_model::controller::control_on_state;
use columba_model::wire::{Command, View};
use std::time::Instant;

/// Wall time of one tick's stages (s).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stages {
    /// The snapshot: bodies, delay, candidate lists.
    pub prepare: f64,
    /// Every UAV's neighbourhood, view, controller and command, and the commands applied.
    pub control: f64,
    /// The dynamics substeps with their checks, the metrics and the hash.
    pub step: f64,
}

impl Stages {
    pub fn total(&self) -> f64 {
        self.prepare + self.control + self.step
    }
}

/// One range of UAVs: its view buffer (reused UAV after UAV) and the wall time of its last run.
struct Lane {
    view: Box<View>,
    busy_s: f64,
}

/// Runs ticks of a world in process over a fixed number of threads.
pub struct Ticker {
    threads: usize,
    pool: Pool,
    /// The range starts after the first (as [`World::split`] takes them). With several threads
    /// they move after every tick so that each range costs about the same (the result does not
    /// depend on them).
    cuts: Vec<usize>,
    lanes: Vec<Lane>,
    /// Every UAV's command of the tick (only ever written by its own UAV's controller).
    cmds: Vec<Command>,
}

impl Ticker {
    /// A ticker for `world` on `threads` threads (at least 1, at most one per UAV).
    pub fn new(world: &World, threads: usize) -> Ticker {
        let n = world.n_uavs();
        let threads = threads.clamp(1, n.max(1));
        Ticker {
            threads,
            pool: Pool::new(threads),
            cuts: (1..threads).map(|k| k * n / threads).collect(),
            lanes: (0..threads).map(|_| Lane { view: View::boxed(), busy_s: 0.0 }).collect(),
            cmds: vec![Command::zeroed(); n],
        }
    }

    /// The threads a tick runs on.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// One control tick (see the module's documentation), with the wall time of its stages.
    pub fn tick(&mut self, world: &mut World) -> Stages {
        self.tick_observed(world, &|_, _, _| {})
    }

    /// [`Ticker::tick`], calling `observe(i, view, command)` after each UAV's controller (on the
    /// thread that ran it).
    pub fn tick_observed(&mut self, world: &mut World, observe: &(dyn Fn(usize, &View, &Command) + Sync)) -> Stages {
        let t0 = Instant::now();
        world.prepare_snapshot();
        let t1 = Instant::now();
        {
            let (frozen, lists) = world.split(&self.cuts);
            let f = &frozen;
            let mut cmds = &mut self.cmds[..];
            let mut jobs: Vec<_> = lists
                .into_iter()
                .zip(self.lanes.iter_mut())
                .map(|(lists, lane)| {
                    let (mine, rest) = std::mem::take(&mut cmds).split_at_mut(lists.range().len());
                    cmds = rest;
                    let mut work = Some((lists, mine));
                    move || {
                        if let Some((l, c)) = work.take() {
                            let t = Instant::now();
                            lane.control(f, l, c, observe);
                            lane.busy_s = t.elapsed().as_secs_f64();
                        }
                    }
                })
                .collect();
            let mut refs: Vec<&mut (dyn FnMut() + Send)> = jobs.iter_mut().map(|j| j as _).collect();
            self.pool.run(&mut refs);
        }
        for (i, c) in self.cmds.iter().enumerate() {
            if !world.is_lost(i) {
                world.apply_command(i, c);
            }
        }
        let t2 = Instant::now();
        world.step_split(&self.cuts, &mut self.pool);
        let t3 = Instant::now();
        self.balance(world.n_uavs());
        Stages { prepare: (t1 - t0).as_secs_f64(), control: (t2 - t1).as_secs_f64(), step: (t3 - t2).as_secs_f64() }
    }

    /// Moves the cuts halfway toward where the last tick's costs per UAV of each range would have
    /// made every range cost the same.
    fn balance(&mut self, n: usize) {
        if self.cuts.is_empty() {
            return;
        }
        let bounds: Vec<usize> = std::iter::once(0).chain(self.cuts.iter().copied()).chain([n]).collect();
        let total: f64 = self.lanes.iter().map(|l| l.busy_s).sum();
        if total.is_nan() || total <= 0.0 {
            return;
        }
        // The cost as a piecewise-linear function of the UAV index.
        let mut want = Vec::with_capacity(self.cuts.len());
        let (mut acc, mut k) = (0.0, 0);
        for q in 1..self.lanes.len() {
            let target = total * q as f64 / self.lanes.len() as f64;
            while k < self.lanes.len() - 1 && acc + self.lanes[k].busy_s < target {
                acc += self.lanes[k].busy_s;
                k += 1;
            }
            let (lo, hi) = (bounds[k], bounds[k + 1]);
            let frac =
                if self.lanes[k].busy_s > 0.0 { ((target - acc) / self.lanes[k].busy_s).clamp(0.0, 1.0) } else { 0.5 };
            want.push(lo as f64 + frac * (hi - lo) as f64);
        }
        let mut prev = 0;
        for (c, w) in self.cuts.iter_mut().zip(want) {
            let moved = ((*c as f64 + w) / 2.0).round() as usize;
            *c = moved.max(prev).min(n);
            prev = *c;
        }
    }
}

impl Lane {
    /// Every UAV of `lists`' range: its neighbourhood, view and controller, its command into
    /// `cmds` (the range's). After the range's first UAV only what differs between two views is
    /// written; the long part of the controller state (`stall_hist`, `sensed_prev`) is copied
    /// only around informed UAVs (the others never touch it, so it stays as initialised: zero).
    fn control(
        &mut self,
        f: &Frozen,
        mut lists: Lists,
        cmds: &mut [Command],
        observe: &(dyn Fn(usize, &View, &Command) + Sync),
    ) {
        let range = lists.range();
        // Whether the view holds a view of this tick, and whether its state's tail is the initial one.
        let (mut whole, mut tail_initial) = (true, false);
        for (cmd, i) in cmds.iter_mut().zip(range) {
            lists.prepare_uav(f, i);
            if f.is_lost(i) {
                continue;
            }
            let informed = f.is_informed(i);
            let view = &mut *self.view;
            lists.fill_with(f, i, view, informed || !tail_initial, whole);
            whole = false;
            tail_initial = !informed;
            cmd.state.copy_from(&view.state, informed);
            control_on_state(view, cmd);
            observe(i, view, cmd);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Variant;
    use columba_model::control;

    /// The plain tick: a full view, the controller and the command for every UAV, one by one.
    fn tick_reference(world: &mut World, view: &mut View, cmd: &mut Command) {
        world.prepare_tick();
        for i in 0..world.n_uavs() {
            if world.is_lost(i) {
                continue;
            }
            world.fill_view(i, view);
            control(view, cmd);
            world.apply_command(i, cmd);
        }
        world.step();
    }

    /// Reused buffers, per-UAV commands and every thread count give the plain tick's bits, with
    /// losses (skipped controllers) and a communication delay.
    #[test]
    fn every_thread_count_gives_the_plain_ticks_bits() {
        let cases =
            [("paper", Variant::Pigeon, 0), ("forest", Variant::NoTempTargets, 0), ("swarm30", Variant::Pigeon, 2)];
        for (name, variant, delay) in cases {
            let mut s = crate::scenario::load(name).unwrap();
            s.comm.delay_ticks = delay;
            let mut reference = World::new(&s, 2, variant).unwrap();
            let (mut v, mut c) = (View::boxed(), Box::new(Command::zeroed()));
            let mut worlds: Vec<(World, Ticker)> = [1, 2, 3, 7]
                .into_iter()
                .map(|t| {
                    let w = World::new(&s, 2, variant).unwrap();
                    let tk = Ticker::new(&w, t);
                    (w, tk)
                })
                .collect();
            for tick in 0..300 {
                if tick == 100 {
                    reference.set_lost(3, true);
                    for (w, _) in &mut worlds {
                        w.set_lost(3, true);
                    }
                }
                tick_reference(&mut reference, &mut v, &mut c);
                for (w, tk) in &mut worlds {
                    let st = tk.tick(w);
                    assert!(st.total() >= 0.0 && st.total().is_finite());
                    for i in 0..w.n_uavs() {
                        assert_eq!(
                            w.controller_state(i),
                            reference.controller_state(i),
                            "{name}, {} threads: UAV {i} at tick {tick}",
                            tk.threads()
                        );
                    }
                    assert_eq!(w.trajectory_hash(), reference.trajectory_hash(), "{name}, {} threads", tk.threads());
                }
            }
            let m = |w: &World| (w.metrics.effort_sum, w.metrics.activations, w.metrics.min_separation);
            for (w, _) in &worlds {
                assert_eq!(m(w), m(&reference), "{name}: metrics");
            }
        }
    }
}
