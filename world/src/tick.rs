//! One control tick, written once. [`Ticker::tick_with`] is what `columba sim`, `columba compare`,
//! `columba replay`, the examples, the benchmarks and the host run:
//!
//! 1. **prepare**: [`World::prepare_snapshot`] (bodies, communication delay, candidate lists);
//! 2. **control**: per range of UAVs, on a thread of its own, a [`Control`]'s job over the range
//!    (in process, [`Ticker::tick`]: each UAV's neighbourhood ([`Lists::prepare_uav`]), its view
//!    ([`Lists::fill_with`]), its controller ([`control_on_state`]) and its command; the host:
//!    the neighbourhoods and views, published to the agents), then the control's serial part
//!    ([`Control::gather`]: the host collects its agents' commands), then every command that
//!    applies ([`Control::applies`]) applied in UAV order ([`World::apply_command`]);
//! 3. **step**: [`World::step_split`] (substeps, checks, metrics, hash), over the same threads.
//!
//! With T threads the UAVs are cut into T ranges and each range runs on a thread of its own
//! (this thread takes the last); a UAV's lists, view and command do not depend on the cut, and
//! the commands are applied in UAV order, so every T flies the same bits (tested). In process a
//! lost UAV's controller does not run: it holds its last command.
use crate::pool::{Job, Pool};
use crate::world::{Frozen, Lists, World};
use columba_model::controller::control_on_state;
use columba_model::wire::{Command, View};
use std::time::Instant;

/// Wall time of one tick's stages (s).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stages {
    /// The snapshot: bodies, delay, candidate lists.
    pub prepare: f64,
    /// The ranges' jobs (in process: every UAV's neighbourhood, view, controller and command).
    pub lanes: f64,
    /// The control's serial part ([`Control::gather`]).
    pub gather: f64,
    /// The commands applied.
    pub apply: f64,
    /// The dynamics substeps with their checks, the metrics and the hash.
    pub step: f64,
}

impl Stages {
    /// The control stage: the ranges' jobs, the serial part and the commands applied.
    pub fn control(&self) -> f64 {
        self.lanes + self.gather + self.apply
    }

    pub fn total(&self) -> f64 {
        self.prepare + self.control() + self.step
    }
}

/// The jobs of one tick's control stage: `pool[k]` runs on the pool's worker `k + 1` with its
/// state, `here` (the last range's) on the calling thread.
pub struct Lanes<'a, T> {
    pub pool: Vec<Box<Job<'a, T>>>,
    pub here: Box<dyn FnMut() + 'a>,
}

/// What the control stage of a tick does (see the module's documentation).
pub trait Control<T = ()> {
    type Error;
    /// The jobs for the ranges `lists` (in order), `cmds[k]` the commands of range `k`.
    fn lanes<'a>(&'a mut self, f: &'a Frozen<'a>, lists: Vec<Lists<'a>>, cmds: Vec<&'a mut [Command]>) -> Lanes<'a, T>;
    /// After every range's job, on the calling thread, with every command; `pool` may run more
    /// jobs on the range threads.
    fn gather(&mut self, _world: &mut World, _cmds: &mut [Command], _pool: &mut Pool<T>) -> Result<(), Self::Error> {
        Ok(())
    }
    /// Whether UAV `i`'s command is applied (after [`Control::gather`]).
    fn applies(&self, world: &World, i: usize) -> bool {
        !world.is_lost(i)
    }
}

/// One range of UAVs in process: its view buffer (reused UAV after UAV).
struct Lane {
    view: Box<View>,
}

/// Runs ticks of a world over a fixed number of threads, each with a state `T` (see [`Pool`]).
pub struct Ticker<T = ()> {
    pool: Pool<T>,
    /// The range starts after the first (as [`World::split`] takes them).
    cuts: Vec<usize>,
    /// Whether the cuts move after every tick so that each range costs about the same (the
    /// result does not depend on them).
    balanced: bool,
    /// Each range's wall time in the last control stage.
    busy: Vec<f64>,
    /// The in-process controllers' buffers ([`Ticker::tick`]).
    lanes: Vec<Lane>,
    /// Every UAV's command of the tick (only ever written by its own UAV's control).
    cmds: Vec<Command>,
}

impl Ticker {
    /// A ticker for `world` on `threads` threads (at least 1, at most one per UAV), with ranges
    /// that follow the measured load.
    pub fn new(world: &World, threads: usize) -> Ticker {
        let n = world.n_uavs();
        let threads = threads.clamp(1, n.max(1));
        let cuts = (1..threads).map(|k| k * n / threads).collect();
        Ticker::with_pool(world, Pool::new(threads), cuts, true)
    }
}

impl<T: 'static> Ticker<T> {
    /// A ticker for `world` on the threads of `pool`, the ranges starting at `cuts` (one per
    /// worker of the pool), moved after every tick if `balanced`.
    pub fn with_pool(world: &World, pool: Pool<T>, cuts: Vec<usize>, balanced: bool) -> Ticker<T> {
        let n = world.n_uavs();
        assert_eq!(cuts.len() + 1, pool.threads(), "one range per thread");
        assert!(cuts.windows(2).all(|w| w[0] <= w[1]) && cuts.iter().all(|&c| c <= n), "bad cuts {cuts:?}");
        let threads = pool.threads();
        Ticker {
            pool,
            cuts,
            balanced,
            busy: vec![0.0; threads],
            lanes: (0..threads).map(|_| Lane { view: View::boxed() }).collect(),
            cmds: vec![Command::zeroed(); n],
        }
    }

    /// The threads a tick runs on.
    pub fn threads(&self) -> usize {
        self.pool.threads()
    }

    /// The pool and every UAV's last command, between ticks.
    pub fn parts_mut(&mut self) -> (&mut Pool<T>, &mut [Command]) {
        (&mut self.pool, &mut self.cmds)
    }

    /// One control tick with the in-process controllers (see the module's documentation), with
    /// the wall time of its stages.
    pub fn tick(&mut self, world: &mut World) -> Stages {
        self.tick_observed(world, &|_, _, _| {})
    }

    /// [`Ticker::tick`], calling `observe(i, view, command)` after each UAV's controller (on the
    /// thread that ran it).
    pub fn tick_observed(&mut self, world: &mut World, observe: &(dyn Fn(usize, &View, &Command) + Sync)) -> Stages {
        let mut lanes = std::mem::take(&mut self.lanes);
        let r = self.tick_with(world, &mut InProcess { lanes: &mut lanes, observe, force: &[] });
        self.lanes = lanes;
        match r {
            Ok(st) => st,
            Err(e) => match e {},
        }
    }

    /// [`Ticker::tick`] whose serial part and choice of applied commands are `hooks`', and whose
    /// controllers also run for the UAVs lost at the snapshot that `force` flags (`force[i]`;
    /// an empty `force` flags none).
    pub(crate) fn tick_hooked<H: Hooks>(&mut self, world: &mut World, force: &[bool], hooks: &mut H) -> Stages {
        let mut lanes = std::mem::take(&mut self.lanes);
        let inner = InProcess { lanes: &mut lanes, observe: &|_, _, _| {}, force };
        let r = self.tick_with(world, &mut Hooked { inner, hooks });
        self.lanes = lanes;
        match r {
            Ok(st) => st,
            Err(e) => match e {},
        }
    }

    /// One control tick with the control stage of `ctl` (see the module's documentation).
    pub fn tick_with<C: Control<T>>(&mut self, world: &mut World, ctl: &mut C) -> Result<Stages, C::Error> {
        let t0 = Instant::now();
        world.prepare_snapshot_split(&self.cuts, &mut self.pool);
        let t1 = Instant::now();
        {
            let (frozen, lists) = world.split(&self.cuts);
            let mut cmds = &mut self.cmds[..];
            let slices: Vec<&mut [Command]> = lists
                .iter()
                .map(|l| {
                    let (mine, rest) = std::mem::take(&mut cmds).split_at_mut(l.range().len());
                    cmds = rest;
                    mine
                })
                .collect();
            let Lanes { pool, mut here } = ctl.lanes(&frozen, lists, slices);
            let last = self.busy.len() - 1;
            let (busy_pool, busy_here) = self.busy.split_at_mut(last);
            let mut timed: Vec<_> = pool
                .into_iter()
                .zip(busy_pool.iter_mut())
                .map(|(mut job, busy)| {
                    move |state: &mut T| {
                        let t = Instant::now();
                        job(state);
                        *busy = t.elapsed().as_secs_f64();
                    }
                })
                .collect();
            let mut refs: Vec<&mut Job<'_, T>> = timed.iter_mut().map(|j| j as _).collect();
            self.pool.run_with(&mut refs, &mut || {
                let t = Instant::now();
                here();
                busy_here[0] = t.elapsed().as_secs_f64();
            });
        }
        let t2 = Instant::now();
        ctl.gather(world, &mut self.cmds, &mut self.pool)?;
        let t3 = Instant::now();
        for (i, c) in self.cmds.iter().enumerate() {
            if ctl.applies(world, i) {
                world.apply_command(i, c);
            }
        }
        let t4 = Instant::now();
        world.step_split(&self.cuts, &mut self.pool);
        let t5 = Instant::now();
        if self.balanced {
            balance(&mut self.cuts, &self.busy, world.n_uavs());
        }
        let s = |a: Instant, b: Instant| (b - a).as_secs_f64();
        Ok(Stages { prepare: s(t0, t1), lanes: s(t1, t2), gather: s(t2, t3), apply: s(t3, t4), step: s(t4, t5) })
    }
}

/// Moves the cuts halfway toward where the last tick's costs per UAV of each range (`busy`)
/// would have made every range cost the same.
fn balance(cuts: &mut [usize], busy: &[f64], n: usize) {
    if cuts.is_empty() {
        return;
    }
    let bounds: Vec<usize> = std::iter::once(0).chain(cuts.iter().copied()).chain([n]).collect();
    let total: f64 = busy.iter().sum();
    if total.is_nan() || total <= 0.0 {
        return;
    }
    // The cost as a piecewise-linear function of the UAV index.
    let mut want = Vec::with_capacity(cuts.len());
    let (mut acc, mut k) = (0.0, 0);
    for q in 1..busy.len() {
        let target = total * q as f64 / busy.len() as f64;
        while k < busy.len() - 1 && acc + busy[k] < target {
            acc += busy[k];
            k += 1;
        }
        let (lo, hi) = (bounds[k], bounds[k + 1]);
        let frac = if busy[k] > 0.0 { ((target - acc) / busy[k]).clamp(0.0, 1.0) } else { 0.5 };
        want.push(lo as f64 + frac * (hi - lo) as f64);
    }
    let mut prev = 0;
    for (c, w) in cuts.iter_mut().zip(want) {
        let moved = ((*c as f64 + w) / 2.0).round() as usize;
        *c = moved.max(prev).min(n);
        prev = *c;
    }
}

/// The in-process control stage: every UAV's controller on its range's thread (a lost UAV's
/// only where `force` flags it).
struct InProcess<'l, 'o> {
    lanes: &'l mut [Lane],
    observe: &'o (dyn Fn(usize, &View, &Command) + Sync),
    force: &'o [bool],
}

/// What [`Ticker::tick_hooked`] adds to the in-process control stage.
pub(crate) trait Hooks {
    /// After every controller, before the commands are applied ([`Control::gather`]).
    fn gather(&mut self, world: &mut World, cmds: &mut [Command]);
    /// Whether UAV `i`'s command is applied ([`Control::applies`]).
    fn applies(&self, world: &World, i: usize) -> bool;
}

/// The in-process control stage with [`Hooks`].
struct Hooked<'l, 'o, 'h, H> {
    inner: InProcess<'l, 'o>,
    hooks: &'h mut H,
}

impl<T, H: Hooks> Control<T> for Hooked<'_, '_, '_, H> {
    type Error = std::convert::Infallible;

    fn lanes<'a>(&'a mut self, f: &'a Frozen<'a>, lists: Vec<Lists<'a>>, cmds: Vec<&'a mut [Command]>) -> Lanes<'a, T> {
        Control::<T>::lanes(&mut self.inner, f, lists, cmds)
    }

    fn gather(&mut self, world: &mut World, cmds: &mut [Command], _pool: &mut Pool<T>) -> Result<(), Self::Error> {
        self.hooks.gather(world, cmds);
        Ok(())
    }

    fn applies(&self, world: &World, i: usize) -> bool {
        self.hooks.applies(world, i)
    }
}

impl<T> Control<T> for InProcess<'_, '_> {
    type Error = std::convert::Infallible;

    fn lanes<'a>(&'a mut self, f: &'a Frozen<'a>, lists: Vec<Lists<'a>>, cmds: Vec<&'a mut [Command]>) -> Lanes<'a, T> {
        let (observe, force) = (self.observe, self.force);
        let mut jobs: Vec<Box<dyn FnMut() + Send + 'a>> = lists
            .into_iter()
            .zip(cmds)
            .zip(self.lanes.iter_mut())
            .map(|((lists, cmds), lane)| {
                let mut work = Some((lists, cmds));
                Box::new(move || {
                    if let Some((l, c)) = work.take() {
                        lane.control(f, l, c, observe, force);
                    }
                }) as Box<dyn FnMut() + Send + 'a>
            })
            .collect();
        let here = jobs.pop().expect("at least one range");
        Lanes { pool: jobs.into_iter().map(|mut j| Box::new(move |_: &mut T| j()) as Box<Job<'a, T>>).collect(), here }
    }
}

impl Lane {
    /// Every UAV of `lists`' range: its neighbourhood, and unless it is lost and not flagged in
    /// `force`, its view and controller, its command into `cmds` (the range's). After the range's
    /// first UAV only what differs between two views is written; the long part of the controller state (`stall_hist`, `sensed_prev`) is copied
    /// only around informed UAVs (the others never touch it, so it stays as initialised: zero).
    fn control(
        &mut self,
        f: &Frozen,
        mut lists: Lists,
        cmds: &mut [Command],
        observe: &(dyn Fn(usize, &View, &Command) + Sync),
        force: &[bool],
    ) {
        let range = lists.range();
        // Whether the view holds a view of this tick, and whether its state's tail is the initial one.
        let (mut whole, mut tail_initial) = (true, false);
        for (cmd, i) in cmds.iter_mut().zip(range) {
            lists.prepare_uav(f, i);
            if f.is_lost(i) && !force.get(i).copied().unwrap_or(false) {
                continue;
            }
            let informed = f.is_informed(i);
            let view = &mut *self.view;
            lists.fill_with(f, i, view, informed || !tail_initial, whole);
            whole = false;
            tail_initial = !informed;
            cmd.state.copy_from(&view.state, informed);
            control_on_state(&view.parts(), cmd);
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
            let m = |w: &World| {
                let m = &w.metrics;
                (
                    m.effort_sum,
                    m.activations,
                    m.min_separation,
                    m.min_clearance,
                    m.penetrations,
                    m.collision_pairs.len(),
                )
            };
            for (w, _) in &worlds {
                assert_eq!(m(w), m(&reference), "{name}: metrics");
            }
        }
    }
}
