//! Recording overhead, both ways a recording is made, each alternated with the same run
//! unrecorded (median of the pairs):
//! - `sim`: the wall time of an in-process `columba sim` of a scenario (`swarm-200`) with and
//!   without `--record`, the recorded one until its file is closed;
//! - `run`: lockstep ticks/s of host + agent processes with and without an MCAP recorder on the
//!   host's `on_tick` hook. The recorded rate counts the time the writer needs after the last
//!   tick to drain its queue and close the file, so a writer that falls behind cannot hide in
//!   its buffer.
use columba_host::Transport;
use columba_record::{Finish, Recorder, ScenarioRecord};
use columba_transport::Wait;
use serde::Serialize;
use std::time::Instant;

#[derive(Debug, Clone, Serialize)]
pub struct RecordBench {
    /// What recording adds to the wall time of the in-process sim, as a fraction (0.05 = 5%).
    pub overhead_sim: f64,
    /// What recording costs of the lockstep run's ticks/s, as a fraction.
    pub overhead_run: f64,
    pub sim: SimRecordBench,
    pub n: usize,
    pub ticks: u64,
    pub repeats: usize,
    /// Median lockstep ticks/s without recording.
    pub ticks_per_s_plain: f64,
    /// Median ticks/s with recording, including the writer's drain after the last tick.
    pub ticks_per_s_recorded: f64,
    /// Median over the pairs of (plain − recorded) / plain, in percent.
    pub overhead_pct: f64,
    /// Writer CPU per UAV per tick (µs).
    pub writer_cpu_us_per_uav_tick: f64,
    /// The writer thread's CPU time per tick (µs): what recording costs, whatever the load.
    pub writer_cpu_us_per_tick: f64,
    /// Median time from the last tick to the closed file (ms).
    pub drain_ms: f64,
    /// Size of one recording (bytes) and bytes per UAV-tick.
    pub file_bytes: u64,
    pub bytes_per_uav_tick: f64,
}

/// The in-process half: `sim --scenario SCENARIO` with and without a recording.
#[derive(Debug, Clone, Serialize)]
pub struct SimRecordBench {
    pub scenario: String,
    pub n_uavs: usize,
    pub ticks: u64,
    /// Median wall time without and with recording (s), the latter until the file is closed.
    pub wall_s_plain: f64,
    pub wall_s_recorded: f64,
    /// Median over the pairs of (recorded − plain) / plain.
    pub overhead: f64,
    /// Writer CPU per UAV per tick (µs).
    pub writer_cpu_us_per_uav_tick: f64,
    pub file_bytes: u64,
    pub bytes_per_uav_tick: f64,
}

/// `repeats` pairs of in-process runs of `scenario` (to arrival or t_max), plain and recorded,
/// alternated; `step` is called after each run.
pub fn measure_sim(scenario: &str, repeats: usize, mut step: impl FnMut()) -> anyhow::Result<SimRecordBench> {
    let scn = columba_world::scenario::load(scenario)?;
    let variant = columba_world::Variant::Pigeon;
    let dir = crate::private_dir("columba-bench-record-sim")?;
    let path = dir.join("sim.mcap");
    let (mut plain, mut recorded, mut pairs, mut cpu) = (vec![], vec![], vec![], vec![]);
    let (mut ticks, mut file_bytes) = (0, 0);
    for k in 0..repeats {
        let order = if k % 2 == 0 { [false, true] } else { [true, false] };
        let (mut p, mut r) = (0.0, 0.0);
        for record in order {
            let t0 = Instant::now();
            if record {
                let (s, stats) = columba_record::record_sim(&path, &scn, scn.seed, variant, "scale", &[], |_| {})?;
                r = t0.elapsed().as_secs_f64();
                ticks = s.ticks;
                file_bytes = stats.bytes;
                cpu.push(stats.writer_cpu_s * 1e6 / (s.ticks as f64 * scn.n_uavs() as f64));
                recorded.push(r);
            } else {
                columba_world::sim::run(&scn, scn.seed, variant, 1, &[], |_| {})?;
                p = t0.elapsed().as_secs_f64();
                plain.push(p);
            }
            step();
        }
        pairs.push((r - p) / p);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let n = scn.n_uavs();
    Ok(SimRecordBench {
        scenario: scenario.to_string(),
        n_uavs: n,
        ticks,
        wall_s_plain: median(plain),
        wall_s_recorded: median(recorded),
        overhead: median(pairs),
        writer_cpu_us_per_uav_tick: median(cpu),
        file_bytes,
        bytes_per_uav_tick: file_bytes as f64 / (ticks.max(1) as f64 * n as f64),
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs `repeats` pairs (plain, recorded) of `ticks` lockstep ticks after `warmup` of the
/// scaled swarm of `n` UAVs, one UAV per agent; `step` is called after each run.
pub fn measure(
    exe: &std::path::Path,
    n: usize,
    warmup: u64,
    ticks: u64,
    repeats: usize,
    mut step: impl FnMut(),
) -> anyhow::Result<RecordBench> {
    let sim = measure_sim("swarm-200", repeats, &mut step)?;
    let mut scn = crate::scaled::scaled_swarm(n, warmup + ticks)?;
    scn.mission.t_max = (warmup + ticks) as f64 * scn.params.dt_ctrl;
    let dir = crate::private_dir("columba-bench-record-run")?;
    let path = dir.join("bench.mcap");
    let (mut plain, mut recorded, mut drains, mut pairs, mut cpu) = (vec![], vec![], vec![], vec![], vec![]);
    let mut file_bytes = 0;
    for k in 0..repeats {
        // Alternate which goes first so a trend in the machine's load cancels out.
        let order = if k % 2 == 0 { [false, true] } else { [true, false] };
        let (mut p, mut r) = (0.0, 0.0);
        for record in order {
            let cfg = crate::lockstep_config(
                scn.clone(),
                exe,
                Transport::Iceoryx2,
                columba_host::Wake::Gate,
                Wait::Block,
                1,
                warmup,
            );
            if record {
                let meta = ScenarioRecord::new(&cfg.scenario, cfg.seed, cfg.variant, "scale", "lockstep");
                let mut rec = Recorder::create(&path, &cfg.scenario, meta)?;
                let rep = crate::run_host(&cfg, |w| rec.on_tick(w))?;
                let t0 = Instant::now();
                let stats = rec.finish(Finish::from_report(serde_json::to_value(&rep)?))?;
                let drain = t0.elapsed().as_secs_f64();
                file_bytes = stats.bytes;
                cpu.push(stats.writer_cpu_s / (warmup + ticks) as f64 * 1e6);
                r = ticks as f64 / (ticks as f64 / rep.ticks_per_s + drain);
                recorded.push(r);
                drains.push(drain * 1e3);
            } else {
                p = crate::run_host(&cfg, |_| {})?.ticks_per_s;
                plain.push(p);
            }
            step();
        }
        pairs.push((p - r) / p * 100.0);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let (p, r) = (median(plain), median(recorded));
    let overhead = median(pairs);
    let cpu = median(cpu);
    Ok(RecordBench {
        overhead_sim: sim.overhead,
        overhead_run: overhead / 100.0,
        sim,
        n,
        ticks,
        repeats,
        ticks_per_s_plain: p,
        ticks_per_s_recorded: r,
        overhead_pct: overhead,
        writer_cpu_us_per_tick: cpu,
        writer_cpu_us_per_uav_tick: cpu / n as f64,
        drain_ms: median(drains),
        file_bytes,
        bytes_per_uav_tick: file_bytes as f64 / ((warmup + ticks) as f64 * n as f64),
    })
}
