//! The in-process simulator (`columba sim`): the whole swarm in one process, deterministically,
//! running exactly the host's world code and the agents' controller code.
use crate::scenario::{Scenario, ScenarioError};
use crate::world::{Summary, Variant, World};
use columba_model::control;
use columba_model::controller::control_on_state;
use columba_model::wire::{Command, View};
use std::io::Write;
use std::time::Instant;

/// Runs a scenario to arrival or t_max; `on_tick` sees the world after every control tick.
pub fn run(
    scn: &Scenario,
    seed: u64,
    variant: Variant,
    mut on_tick: impl FnMut(&World),
) -> Result<Summary, ScenarioError> {
    let t0 = Instant::now();
    let mut world = World::new(scn, seed, variant)?;
    let mut view = View::boxed();
    let mut cmd = Box::new(Command::zeroed());
    while world.outcome().is_none() {
        tick(&mut world, &mut view, &mut cmd);
        on_tick(&world);
    }
    Ok(world.summary(t0.elapsed().as_secs_f64()))
}

/// One control tick in process: every view, every controller, every command, then dynamics.
///
/// The same arithmetic as [`World::fill_view`] → [`control`] → [`World::apply_command`] per UAV
/// ([`tick_reference`]), with the buffers reused: after the first UAV, only what differs from the
/// previous UAV's view is written. The long part of the controller state (`stall_hist`,
/// `sensed_prev`) is touched only by informed UAVs' controllers, so it stays as initialised
/// (zero) for the others and is copied only around informed UAVs.
pub fn tick(world: &mut World, view: &mut View, cmd: &mut Command) {
    world.prepare_tick();
    control_all(world, view, cmd);
    world.step();
}

/// [`tick`] with the wall time (s) of its three phases: prepare (neighbours, leaders and sensed
/// obstacles of every UAV), controllers (every view, controller and command), dynamics (the
/// substeps with their checks, the metrics and the hash).
pub fn tick_phases(world: &mut World, view: &mut View, cmd: &mut Command) -> [f64; 3] {
    let t0 = Instant::now();
    world.prepare_tick();
    let t1 = Instant::now();
    control_all(world, view, cmd);
    let t2 = Instant::now();
    world.step();
    let t3 = Instant::now();
    [(t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64(), (t3 - t2).as_secs_f64()]
}

/// The middle of [`tick`]: every UAV's view, controller and command, after `prepare_tick`.
fn control_all(world: &mut World, view: &mut View, cmd: &mut Command) {
    // Whether the view's and the command's states hold the untouched (initial) tail.
    let mut tails_initial = false;
    for i in 0..world.n_uavs() {
        let informed = world.is_informed(i);
        if i == 0 {
            world.fill_view(i, view);
            cmd.state = view.state;
        } else {
            let tail = informed || !tails_initial;
            world.refill_view(i, view, tail);
            cmd.state.copy_from(&view.state, tail);
        }
        control_on_state(view, cmd);
        world.apply_command_head(i, cmd, informed);
        tails_initial = !informed;
    }
}

/// [`tick`] the plain way: a full view, the controller and the command for every UAV.
pub fn tick_reference(world: &mut World, view: &mut View, cmd: &mut Command) {
    world.prepare_tick();
    for i in 0..world.n_uavs() {
        world.fill_view(i, view);
        control(view, cmd);
        world.apply_command(i, cmd);
    }
    world.step();
}

/// Per-tick CSV of every UAV's state, mode and target (`--out DIR` writes `trajectory.csv`).
pub struct CsvTrace<W: Write> {
    out: W,
}

impl<W: Write> CsvTrace<W> {
    pub fn new(mut out: W) -> std::io::Result<Self> {
        writeln!(out, "tick,t,uav,x,y,z,speed,heading,zdot,mode,informed,rank,lost,temp_active,temp_x,temp_y")?;
        Ok(CsvTrace { out })
    }

    /// Appends the world's state after a tick.
    pub fn write(&mut self, w: &World) -> std::io::Result<()> {
        let t = w.time();
        for i in 0..w.n_uavs() {
            let s = w.uav_state(i);
            let c = w.controller_state(i);
            writeln!(
                self.out,
                "{},{:.2},{},{:.3},{:.3},{:.3},{:.3},{:.5},{:.3},{},{},{},{},{},{:.2},{:.2}",
                w.tick(),
                t,
                i,
                s.pos[0],
                s.pos[1],
                s.pos[2],
                s.speed,
                s.heading,
                s.zdot,
                if w.mode_h(i) { "H" } else { "E" },
                w.is_informed(i) as u8,
                w.rank(i),
                w.is_lost(i) as u8,
                c.temp_active,
                c.temp_target[0],
                c.temp_target[1],
            )?;
        }
        Ok(())
    }

    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_hash_and_different_seed_differs() {
        let mut s = crate::scenario::load("paper").unwrap();
        s.mission.t_max = 20.0;
        let a = run(&s, 3, Variant::Pigeon, |_| {}).unwrap();
        let b = run(&s, 3, Variant::Pigeon, |_| {}).unwrap();
        let c = run(&s, 4, Variant::Pigeon, |_| {}).unwrap();
        assert_eq!(a.trajectory_hash, b.trajectory_hash);
        assert_ne!(a.trajectory_hash, c.trajectory_hash);
        assert_eq!(a.ticks, 200);
    }

    #[test]
    fn timed_phases_are_the_same_tick() {
        let s = crate::scenario::load("swarm30").unwrap();
        let mut a = World::new(&s, 5, Variant::Pigeon).unwrap();
        let mut b = World::new(&s, 5, Variant::Pigeon).unwrap();
        let (mut va, mut ca) = (View::boxed(), Box::new(Command::zeroed()));
        let (mut vb, mut cb) = (View::boxed(), Box::new(Command::zeroed()));
        for _ in 0..200 {
            tick(&mut a, &mut va, &mut ca);
            let ph = tick_phases(&mut b, &mut vb, &mut cb);
            assert!(ph.iter().all(|t| *t >= 0.0 && t.is_finite()));
        }
        assert_eq!(a.trajectory_hash(), b.trajectory_hash());
        assert_eq!(a.tick(), 200);
    }

    #[test]
    fn reused_buffers_give_the_plain_ticks_bits() {
        for (name, variant) in
            [("paper", Variant::Pigeon), ("forest", Variant::NoTempTargets), ("swarm30", Variant::Pigeon)]
        {
            let s = crate::scenario::load(name).unwrap();
            let mut a = World::new(&s, 2, variant).unwrap();
            let mut b = World::new(&s, 2, variant).unwrap();
            let (mut va, mut ca) = (View::boxed(), Box::new(Command::zeroed()));
            let (mut vb, mut cb) = (View::boxed(), Box::new(Command::zeroed()));
            for _ in 0..400 {
                tick(&mut a, &mut va, &mut ca);
                tick_reference(&mut b, &mut vb, &mut cb);
                for i in 0..a.n_uavs() {
                    assert_eq!(a.controller_state(i), b.controller_state(i), "{name}: UAV {i} at tick {}", a.tick());
                }
                assert_eq!(a.trajectory_hash(), b.trajectory_hash(), "{name}");
            }
        }
    }
}
