//! `columba bench`: benchmarks that print figures.
use super::{EXIT_OK, Failure};
use columba_bench::sim_speed;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(clap::Subcommand)]
pub enum What {
    /// In-process simulation speed on one core: UAV-steps/s per N and the growth exponent.
    Sim {
        /// Swarm sizes.
        #[arg(long, value_delimiter = ',', default_value = "100,200,500,1000,2000")]
        n: Vec<usize>,
        /// Control ticks timed per repeat (after 20 warm-up ticks).
        #[arg(long, default_value_t = 100)]
        ticks: u64,
        /// Repeats per N (the median is reported).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Distributed lockstep throughput (host + agent processes, blocking waits) for
    /// N = 10 and 100 (one UAV per agent) and 1000 (50 per agent), beside a raw iceoryx2
    /// ping-pong measured in the same run.
    Runtime {
        /// Configurations N:K (K UAVs per agent).
        #[arg(long, value_delimiter = ',', default_value = "10:1,100:1,1000:50")]
        configs: Vec<String>,
        /// Timed ticks per configuration (after 50 warm-up ticks).
        #[arg(long, default_value_t = 500)]
        ticks: u64,
        /// block, spin or hybrid.
        #[arg(long, default_value = "block")]
        wait: String,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Fault soak: seeded chaos runs (random kills, restarts on) as real `columba run`
    /// processes; counts hangs, orphans, leaked shared-memory files and undetected kills.
    Soak {
        /// Number of runs (seeds 1..=runs).
        #[arg(long, default_value_t = 100)]
        runs: usize,
        /// Scenario of each run.
        #[arg(long, default_value = "paper")]
        scenario: String,
        /// Simulated seconds of each run.
        #[arg(long, default_value_t = 20.0)]
        t_max: f64,
        /// A run that takes longer than this (s) counts as a hang.
        #[arg(long, default_value_t = 120.0)]
        timeout_s: f64,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// The ping-pong peer process (internal).
    #[command(hide = true)]
    Peer {
        #[arg(long)]
        run: String,
        #[arg(long)]
        spin: bool,
    },
}

pub fn run(a: Args) -> Result<u8, Failure> {
    match a.what {
        What::Peer { run, spin } => {
            columba_bench::pingpong::peer(&run, spin).map_err(Failure::runtime)?;
            Ok(EXIT_OK)
        }
        What::Runtime { configs, ticks, wait, json } => runtime(configs, ticks, &wait, json),
        What::Soak { runs, scenario, t_max, timeout_s, json } => {
            let positive = |v: f64| v.is_finite() && v > 0.0;
            if runs == 0 || !positive(timeout_s) || !positive(t_max) {
                return Err(Failure::bad_input(anyhow::anyhow!("--runs, --t-max and --timeout-s must be positive")));
            }
            let mut scn = columba_core::scenario::load(&scenario).map_err(Failure::bad_input)?;
            scn.mission.t_max = t_max;
            let exe = std::env::current_exe().map_err(Failure::runtime)?;
            let r = columba_bench::soak::soak(&exe, &scn, runs, std::time::Duration::from_secs_f64(timeout_s))
                .map_err(Failure::runtime)?;
            if json {
                println!("{}", serde_json::to_string(&r).map_err(Failure::runtime)?);
            } else {
                println!(
                    "fault soak: {} chaos runs of {scenario} ({t_max} s; rate 0.15/s, max 3 kills, restart on-failure, realtime x10)",
                    r.runs
                );
                println!(
                    "  completed {}  hangs {}  orphan processes {}  leaked shm files {}",
                    r.completed, r.hangs, r.orphan_processes, r.leaked_files
                );
                println!(
                    "  injected kills {}  detected {}  restarts {}",
                    r.injected_kills, r.detected_kills, r.restarts
                );
                println!("  losses by detection path: {:?}", r.losses_by_path);
                println!(
                    "  detection mean {:.1} ms  max {:.1} ms  ({:.0} s wall)",
                    r.detection_ms_mean, r.detection_ms_max, r.wall_s
                );
            }
            Ok(EXIT_OK)
        }
        What::Sim { n, ticks, repeats, json } => {
            if n.is_empty() || n.contains(&0) || ticks == 0 || repeats == 0 {
                return Err(Failure::bad_input(anyhow::anyhow!("--n, --ticks and --repeats must be positive")));
            }
            let rows = sim_speed::measure(&n, 20, ticks, repeats).map_err(Failure::runtime)?;
            let k = (rows.len() > 1).then(|| sim_speed::growth_exponent(&rows));
            if json {
                let v = serde_json::json!({ "rows": rows, "growth_exponent": k });
                println!("{v}");
            } else {
                println!("in-process simulation, one core, {ticks} ticks x {repeats} repeats (median)");
                println!("{:>6} {:>12} {:>16}", "N", "tick µs", "UAV-steps/s");
                for r in &rows {
                    println!("{:>6} {:>12.1} {:>16.0}", r.n, r.tick_us, r.uav_steps_per_s);
                }
                if let Some(k) = k {
                    println!("growth exponent of tick time in N: {k:.3} (1 = linear)");
                }
            }
            Ok(EXIT_OK)
        }
    }
}

fn parse_wait(w: &str) -> Result<columba_core::ipc::Wait, Failure> {
    use columba_core::ipc::Wait;
    match w {
        "block" => Ok(Wait::Block),
        "spin" => Ok(Wait::Spin),
        "hybrid" => Ok(Wait::Hybrid { spin_us: 50 }),
        _ => Err(Failure::bad_input(anyhow::anyhow!("--wait {w}: expected block, spin or hybrid"))),
    }
}

fn runtime(configs: Vec<String>, ticks: u64, wait: &str, json: bool) -> Result<u8, Failure> {
    use columba_bench::{pingpong, runtime};
    let wait = parse_wait(wait)?;
    let mut parsed = Vec::new();
    for c in &configs {
        let (n, k) = c.split_once(':').unwrap_or((c, "1"));
        match (n.parse::<usize>(), k.parse::<usize>()) {
            (Ok(n), Ok(k)) if n > 0 && k > 0 => parsed.push((n, k)),
            _ => return Err(Failure::bad_input(anyhow::anyhow!("--configs {c}: expected N:K with N, K > 0"))),
        }
    }
    if ticks == 0 {
        return Err(Failure::bad_input(anyhow::anyhow!("--ticks must be positive")));
    }
    let exe = std::env::current_exe().map_err(Failure::runtime)?;
    let floor_block = pingpong::iceoryx2_pingpong(&exe, false, 5000, None).map_err(Failure::runtime)?;
    let floor_spin = pingpong::iceoryx2_pingpong(&exe, true, 5000, Some((0, 1))).map_err(Failure::runtime)?;
    let mut rows = Vec::new();
    for (n, k) in parsed {
        let (row, _) = runtime::measure(&exe, n, k, wait, 50, ticks).map_err(Failure::runtime)?;
        rows.push(row);
    }
    if json {
        let v = serde_json::json!({
            "floor": { "iceoryx2_block_one_way": floor_block, "iceoryx2_spin_one_way": floor_spin },
            "results": rows,
        });
        println!("{v}");
        return Ok(EXIT_OK);
    }
    println!(
        "raw iceoryx2 ping-pong, one way: blocking p50 {:.1} µs p99 {:.1} µs; spinning (cores 0/1) p50 {:.1} µs p99 {:.1} µs",
        floor_block.p50_us, floor_block.p99_us, floor_spin.p50_us, floor_spin.p99_us
    );
    println!(
        "{:>6} {:>4} {:>7} {:>10} {:>14} {:>11} {:>11} {:>11} {:>11} {:>15}",
        "N", "K", "agents", "ticks/s", "UAV-upd/s", "tick p50", "tick p99", "rtt p50", "rtt p99", "tick/pingpong"
    );
    for r in &rows {
        println!(
            "{:>6} {:>4} {:>7} {:>10.0} {:>14.0} {:>9.1}µs {:>9.1}µs {:>9.1}µs {:>9.1}µs {:>14.1}x",
            r.n,
            r.uavs_per_agent,
            r.agents,
            r.ticks_per_s,
            r.uav_updates_per_s,
            r.tick_p50_us,
            r.tick_p99_us,
            r.round_trip_p50_us,
            r.round_trip_p99_us,
            r.tick_p50_us / (2.0 * floor_block.p50_us)
        );
    }
    println!("(tick/pingpong: median tick latency over one raw blocking round trip)");
    Ok(EXIT_OK)
}
