//! In-process simulation speed: UAV control steps per second (one control tick of dt_ctrl with
//! its dynamics substeps, per UAV) against N and the tick's threads, and the growth exponent of
//! the cost.
use columba_world::tick::Ticker;
use columba_world::{Variant, World};
use serde::Serialize;
use std::time::Instant;

#[derive(Debug, Clone, Serialize)]
pub struct SpeedRow {
    pub n: usize,
    /// Threads the tick ran on (`columba sim --threads`).
    pub threads: usize,
    pub ticks: u64,
    /// Median over repeats of the wall time per control tick (µs).
    pub tick_us: f64,
    /// N / tick time.
    pub uav_steps_per_s: f64,
    /// Of the tick time, per UAV step (ns): prepare (neighbours, leaders, sensed obstacles),
    /// controllers (views, controller, commands) and dynamics (substeps, checks, metrics, hash),
    /// from the same repeat as `tick_us`.
    pub prepare_ns: f64,
    pub controllers_ns: f64,
    pub dynamics_ns: f64,
}

/// The warm-up ticks of `columba bench sim` (and of `bench runtime`'s machine-speed reading,
/// which must read the same as `bench sim`).
pub const WARMUP_TICKS: u64 = 20;

/// Measures `ticks` control ticks after `warmup` ticks on `threads` threads, median of
/// `repeats`, for each N.
pub fn measure(ns: &[usize], threads: usize, warmup: u64, ticks: u64, repeats: usize) -> anyhow::Result<Vec<SpeedRow>> {
    let mut rows = Vec::new();
    for &n in ns {
        let scn = crate::scaled::scaled_swarm(n, warmup + ticks)?;
        let mut samples = Vec::new();
        for r in 0..repeats {
            let mut w = World::new(&scn, 1 + r as u64, Variant::Pigeon)?;
            let mut ticker = Ticker::new(&w, threads);
            for _ in 0..warmup {
                ticker.tick(&mut w);
            }
            let mut phases = [0.0; 3];
            let t0 = Instant::now();
            for _ in 0..ticks {
                let st = ticker.tick(&mut w);
                for (sum, t) in phases.iter_mut().zip([st.prepare, st.control(), st.step]) {
                    *sum += t;
                }
            }
            samples.push((t0.elapsed().as_secs_f64() / ticks as f64, phases));
        }
        samples.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (med, phases) = samples[samples.len() / 2];
        let per_step_ns = |t: f64| t / (ticks as f64 * n as f64) * 1e9;
        rows.push(SpeedRow {
            n,
            threads,
            ticks,
            tick_us: med * 1e6,
            uav_steps_per_s: n as f64 / med,
            prepare_ns: per_step_ns(phases[0]),
            controllers_ns: per_step_ns(phases[1]),
            dynamics_ns: per_step_ns(phases[2]),
        });
    }
    Ok(rows)
}

/// Least-squares slope of log(tick time) against log(N): 1 is linear growth.
pub fn growth_exponent(rows: &[SpeedRow]) -> f64 {
    let pts: Vec<(f64, f64)> = rows.iter().map(|r| ((r.n as f64).ln(), r.tick_us.ln())).collect();
    let k = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / k;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / k;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    sxy / sxx
}
