//! The in-process simulator (`columba sim`): the whole swarm in one process, deterministically,
//! running exactly the host's world code and the agents' controller code ([`crate::tick`]).
use crate::scenario::{Scenario, ScenarioError};
use crate::tick::Ticker;
use crate::world::{Summary, Variant, World};
use serde::Serialize;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// `--lose UAV@T`: UAV `uav` is lost at simulated time `t` (its agent gone: the UAV holds its last
/// command, its neighbours see it flagged lost), in process, for the robustness comparison.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Loss {
    pub uav: u32,
    pub t: f64,
}

impl std::str::FromStr for Loss {
    type Err = String;
    fn from_str(s: &str) -> Result<Loss, String> {
        let (u, t) = s.split_once('@').ok_or_else(|| format!("`{s}`: expected UAV@T, e.g. 0@30"))?;
        let uav = u.trim().parse().map_err(|_| format!("`{s}`: UAV must be an id"))?;
        let t: f64 = t.trim().parse().map_err(|_| format!("`{s}`: T must be a time in seconds"))?;
        if !(t.is_finite() && t >= 0.0) {
            return Err(format!("`{s}`: T must be a finite time >= 0"));
        }
        Ok(Loss { uav, t })
    }
}

/// Checks the losses against the scenario (UAV ids in range).
pub fn check_losses(scn: &Scenario, losses: &[Loss]) -> Result<(), ScenarioError> {
    let n = scn.n_uavs();
    match losses.iter().find(|l| l.uav as usize >= n) {
        Some(l) => Err(ScenarioError::invalid(
            &scn.name,
            "--lose",
            format!("UAV {} out of range (the swarm has {n} UAVs, ids 0..{n})", l.uav),
        )),
        None => Ok(()),
    }
}

/// Runs a scenario to arrival or t_max on `threads` threads (the same bits for any number), with
/// `losses` applied: at the first tick at or after each loss time the UAV is marked lost
/// ([`World::set_lost`]); from then on its controller no longer runs and it holds its last
/// command. `on_tick` sees the world after every control tick.
pub fn run(
    scn: &Scenario,
    seed: u64,
    variant: Variant,
    threads: usize,
    losses: &[Loss],
    on_tick: impl FnMut(&World),
) -> Result<Summary, ScenarioError> {
    run_until(scn, seed, variant, threads, losses, &AtomicBool::new(false), on_tick)
}

/// [`run`] that also ends after the first tick at which `stop` is set (a signal): the summary is
/// then that of the flight so far, with no outcome yet.
pub fn run_until(
    scn: &Scenario,
    seed: u64,
    variant: Variant,
    threads: usize,
    losses: &[Loss],
    stop: &AtomicBool,
    mut on_tick: impl FnMut(&World),
) -> Result<Summary, ScenarioError> {
    check_losses(scn, losses)?;
    let t0 = Instant::now();
    let mut world = World::new(scn, seed, variant)?;
    let mut ticker = Ticker::new(&world, threads);
    let eps = 1e-9 * scn.params.dt_ctrl;
    while world.outcome().is_none() && !stop.load(Ordering::Relaxed) {
        for l in losses {
            if world.time() + eps >= l.t {
                world.set_lost(l.uav as usize, true);
            }
        }
        ticker.tick(&mut world);
        on_tick(&world);
    }
    Ok(world.summary(t0.elapsed().as_secs_f64()))
}

/// Per-tick CSV of every UAV's state, mode and target (`--out DIR` writes `trajectory.csv`).
pub struct CsvTrace<W: Write> {
    out: W,
}

impl<W: Write> CsvTrace<W> {
    pub fn new(mut out: W) -> std::io::Result<Self> {
        writeln!(out, "tick,t,uav,x,y,z,speed,heading,zdot,mode,informed,rank,lost,temp_active,temp_x,temp_y,safety")?;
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
                "{},{:.2},{},{:.3},{:.3},{:.3},{:.3},{:.5},{:.3},{},{},{},{},{},{:.2},{:.2},{}",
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
                w.safety_active(i) as u8,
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
        let a = run(&s, 3, Variant::Pigeon, 1, &[], |_| {}).unwrap();
        let b = run(&s, 3, Variant::Pigeon, 2, &[], |_| {}).unwrap();
        let c = run(&s, 4, Variant::Pigeon, 1, &[], |_| {}).unwrap();
        assert_eq!(a.trajectory_hash, b.trajectory_hash);
        assert_ne!(a.trajectory_hash, c.trajectory_hash);
        assert_eq!(a.ticks, 200);
    }
}
