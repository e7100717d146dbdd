//! Recording overhead: lockstep ticks/s of host + agent processes with and without an MCAP
//! recorder on the host's `on_tick` hook, alternated in the same run (median of the repeats).
//! The recorded rate counts the time the writer needs after the last tick to drain its queue
//! and close the file, so a writer that falls behind cannot hide in its buffer.
use columba_host::Transport;
use columba_record::{Finish, Recorder, ScenarioRecord};
use columba_transport::Wait;
use serde::Serialize;
use std::time::Instant;

#[derive(Debug, Clone, Serialize)]
pub struct RecordBench {
    pub n: usize,
    pub ticks: u64,
    pub repeats: usize,
    /// Median lockstep ticks/s without recording.
    pub ticks_per_s_plain: f64,
    /// Median ticks/s with recording, including the writer's drain after the last tick.
    pub ticks_per_s_recorded: f64,
    /// Median over the pairs of (plain − recorded) / plain, in percent.
    pub overhead_pct: f64,
    /// The writer thread's CPU time per tick (µs): what recording costs, whatever the load.
    pub writer_cpu_us_per_tick: f64,
    /// Median time from the last tick to the closed file (ms).
    pub drain_ms: f64,
    /// Size of one recording (bytes) and bytes per UAV-tick.
    pub file_bytes: u64,
    pub bytes_per_uav_tick: f64,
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
    let mut scn = crate::scaled::scaled_swarm(n, warmup + ticks)?;
    scn.mission.t_max = (warmup + ticks) as f64 * scn.params.dt_ctrl;
    let dir = std::env::temp_dir().join(format!("columba-bench-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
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
    Ok(RecordBench {
        n,
        ticks,
        repeats,
        ticks_per_s_plain: p,
        ticks_per_s_recorded: r,
        overhead_pct: median(pairs),
        writer_cpu_us_per_tick: median(cpu),
        drain_ms: median(drains),
        file_bytes,
        bytes_per_uav_tick: file_bytes as f64 / ((warmup + ticks) as f64 * n as f64),
    })
}
