//! `columba bench`: benchmarks that print figures.
use super::{EXIT_OK, Failure};
use columba_bench::sim_speed;

/// The swarm size of `bench runtime`'s machine-speed reading.
const MACHINE_SPEED_N: usize = 1000;
/// Warm-up ticks of each `bench runtime` row (and of its in-process reading).
const RUNTIME_WARMUP: u64 = 50;

/// Without a subcommand: the transport sweep (transport × wait × N × packing) against the
/// machine floor, with the target ratios.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    pub what: Option<What>,
    /// A subset that finishes in a few minutes (iceoryx2, uds, inproc at N = 50 blocking; N = 1 spinning).
    #[arg(long)]
    pub quick: bool,
    /// Print `{machine, floor, results, ratios}` as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also write the rows as CSV.
    #[arg(long)]
    pub csv: Option<std::path::PathBuf>,
    /// Per-N plot of ticks/s per transport (SVG); default bench-ticks.svg when not --json.
    #[arg(long)]
    pub plot: Option<std::path::PathBuf>,
    /// Timed ticks per configuration (after 30 warm-up ticks); large swarms get fewer (at most
    /// 20,000 UAV updates per repeat, never under 50).
    #[arg(long, default_value_t = 200)]
    pub ticks: u64,
    /// Repeats per configuration (the row of the median ticks/s is reported).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Wall-time budget of one repeat (s): a repeat still running is stopped and reported with
    /// the ticks it made (and a note).
    #[arg(long, default_value_t = 30.0)]
    pub row_budget_s: f64,
    /// Only the rows of these transports (iceoryx2, uds, inproc, zenoh; the floor is measured whole).
    #[arg(long, value_delimiter = ',')]
    pub transports: Vec<String>,
    /// The Zenoh rows' host listens on this address of the machine (default loopback).
    #[arg(long, value_name = "IP")]
    pub zenoh_listen: Option<String>,
    /// A command the Zenoh agents and the raw Zenoh ping-pong peer run under, which execs them
    /// (`"ip netns exec NS"`: tools/bench_netns.sh runs the Zenoh rows across two namespaces).
    #[arg(long, value_name = "CMD")]
    pub zenoh_launcher: Option<String>,
}

#[derive(clap::Subcommand)]
pub enum What {
    /// In-process simulation speed: UAV-steps/s per N on one thread and on one per core, and the
    /// growth exponent.
    Sim {
        /// Swarm sizes.
        #[arg(long, value_delimiter = ',', default_value = "100,200,500,1000,2000")]
        n: Vec<usize>,
        /// Threads of the tick to measure each N with (default: 1 and one per available core).
        #[arg(long, value_delimiter = ',')]
        threads: Vec<usize>,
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
    /// N = 10 and 100 (one UAV per agent), 1000 (50 per agent) and 10,000 (`swarm-10k`, 100 per
    /// agent), beside a raw iceoryx2 ping-pong and the in-process simulator measured in the same run.
    Runtime {
        /// Configurations N:K (K UAVs per agent; N = 10000 flies `swarm-10k`).
        #[arg(long, value_delimiter = ',', default_value = "10:1,100:1,1000:50,10000:100")]
        configs: Vec<String>,
        /// Timed ticks per configuration (after 50 warm-up ticks).
        #[arg(long, default_value_t = 500)]
        ticks: u64,
        /// block, spin or hybrid.
        #[arg(long, default_value = "block")]
        wait: String,
        /// How agents and host are woken: gate (futex tick gate), events (iceoryx2 event
        /// services), or both (every configuration twice, side by side).
        #[arg(long, default_value = "gate")]
        wake: String,
        /// CPU placement: auto (as `columba run` by default: spread for at least 20 agents of
        /// at most 4 UAVs, else none), none (the kernel decides), spread (host and agents
        /// pinned, `columba run --placement spread`), or both (none and spread side by side).
        #[arg(long, default_value = "auto")]
        placement: String,
        /// Host threads at most, as `columba run --host-threads` (0: one per core when spread).
        #[arg(long, default_value_t = 0)]
        host_threads: usize,
        /// Threads of each agent's controllers, as `columba run --agent-threads`.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=columba_host::MAX_AGENT_THREADS as u64))]
        agent_threads: u64,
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
        /// Beside every run, an intruder of the same user without the run's secret takes what
        /// ports it can, notifies every event service and wakes every agent through the tick
        /// gate; every other run is then a lockstep flight without faults whose trajectory must
        /// be `sim`'s.
        #[arg(long)]
        intruder: bool,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Recording overhead: lockstep ticks/s at N UAVs (one per agent) with and without
    /// `--record`, alternated in the same run, and the overhead in percent.
    Record {
        /// Swarm size.
        #[arg(short = 'n', long, default_value_t = 100)]
        n: usize,
        /// Timed ticks per run (after 50 warm-up ticks).
        #[arg(long, default_value_t = 1000)]
        ticks: u64,
        /// Pairs of runs (the median is reported).
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Print JSON instead of text.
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
        /// The Zenoh ping-pong's endpoint (else iceoryx2's).
        #[arg(long)]
        zenoh: Option<String>,
    },
}

pub fn run(a: Args) -> Result<u8, Failure> {
    let Some(what) = a.what else {
        return sweep(&a);
    };
    match what {
        What::Peer { run, spin, zenoh } => {
            match zenoh {
                Some(ep) => columba_bench::pingpong::zenoh_peer(&run, &ep),
                None => columba_bench::pingpong::peer(&run, spin),
            }
            .map_err(Failure::runtime)?;
            Ok(EXIT_OK)
        }
        What::Runtime { configs, ticks, wait, wake, placement, host_threads, agent_threads, json } => {
            runtime(configs, ticks, &wait, &wake, &placement, (host_threads, agent_threads as usize), json)
        }
        What::Record { n, ticks, repeats, json } => record(n, ticks, repeats, json),
        What::Soak { runs, scenario, t_max, timeout_s, intruder, json } => {
            let positive = |v: f64| v.is_finite() && v > 0.0;
            if runs == 0 || !positive(timeout_s) || !positive(t_max) {
                return Err(Failure::bad_input(anyhow::anyhow!("--runs, --t-max and --timeout-s must be positive")));
            }
            let mut scn = columba_world::scenario::load(&scenario).map_err(Failure::bad_input)?;
            scn.mission.t_max = t_max;
            let exe = std::env::current_exe().map_err(Failure::runtime)?;
            let bar = super::progress(runs as u64, json, "bench soak");
            if let Some(b) = &bar {
                b.set_message(format!("bench soak: {runs} chaos runs"));
                b.enable_steady_tick(std::time::Duration::from_millis(200));
            }
            let r = columba_bench::soak::soak(&exe, &scn, runs, super::wait_s("--timeout-s", timeout_s)?, intruder)
                .map_err(Failure::runtime)?;
            if let Some(b) = bar {
                b.finish_and_clear();
            }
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
                if let Some(i) = &r.intruder {
                    println!(
                        "  intruder: {} passes, {} ports refused, {} taken and let go, {} notifies, {} gate wake-ups",
                        i.passes, i.ports_refused, i.ports_taken, i.notifies, i.gate_wakes
                    );
                    println!(
                        "  lockstep runs beside it: {} compared with sim, {} trajectories changed",
                        r.trajectories_compared, r.trajectories_changed
                    );
                }
            }
            Ok(EXIT_OK)
        }
        What::Sim { n, threads, ticks, repeats, json } => {
            if n.is_empty() || n.contains(&0) || ticks == 0 || repeats == 0 || threads.contains(&0) {
                return Err(Failure::bad_input(anyhow::anyhow!(
                    "--n, --threads, --ticks and --repeats must be positive"
                )));
            }
            let mut threads = threads;
            if threads.is_empty() {
                let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
                threads = vec![1, cores];
            }
            threads.dedup();
            let bar = super::progress((n.len() * threads.len()) as u64, json, "bench sim");
            let mut rows = Vec::new();
            for &k in &n {
                for &t in &threads {
                    rows.extend(
                        sim_speed::measure(&[k], t, sim_speed::WARMUP_TICKS, ticks, repeats)
                            .map_err(Failure::runtime)?,
                    );
                    if let Some(b) = &bar {
                        b.inc(1);
                    }
                }
            }
            if let Some(b) = bar {
                b.finish_and_clear();
            }
            let single: Vec<_> = rows.iter().filter(|r| r.threads == threads[0]).cloned().collect();
            let k = (single.len() > 1).then(|| sim_speed::growth_exponent(&single));
            if json {
                let v = serde_json::json!({ "rows": rows, "growth_exponent": k });
                println!("{v}");
            } else {
                println!("in-process simulation, {ticks} ticks x {repeats} repeats (median)");
                println!(
                    "{:>6} {:>7} {:>12} {:>16} {:>8}   per UAV step (ns): {:>8} {:>11} {:>8}",
                    "N", "threads", "tick µs", "UAV-steps/s", "speedup", "prepare", "controllers", "dynamics"
                );
                for r in &rows {
                    let base =
                        rows.iter().find(|b| b.n == r.n && b.threads == threads[0]).map_or(r.tick_us, |b| b.tick_us);
                    println!(
                        "{:>6} {:>7} {:>12.1} {:>16.0} {:>7.2}x                      {:>8.0} {:>11.0} {:>8.0}",
                        r.n,
                        r.threads,
                        r.tick_us,
                        r.uav_steps_per_s,
                        base / r.tick_us,
                        r.prepare_ns,
                        r.controllers_ns,
                        r.dynamics_ns
                    );
                }
                if let Some(k) = k {
                    println!("growth exponent of tick time in N ({} thread): {k:.3} (1 = linear)", threads[0]);
                }
            }
            Ok(EXIT_OK)
        }
    }
}

fn parse_wait(w: &str) -> Result<columba_transport::Wait, Failure> {
    use columba_transport::Wait;
    match w {
        "block" => Ok(Wait::Block),
        "spin" => Ok(Wait::Spin),
        "hybrid" => Ok(Wait::Hybrid { spin_us: 50 }),
        _ => Err(Failure::bad_input(anyhow::anyhow!("--wait {w}: expected block, spin or hybrid"))),
    }
}

fn runtime(
    configs: Vec<String>,
    ticks: u64,
    wait: &str,
    wake: &str,
    placement: &str,
    (host_threads, agent_threads): (usize, usize),
    json: bool,
) -> Result<u8, Failure> {
    use columba_bench::{pingpong, runtime};
    use columba_host::Wake;
    use columba_host::placement::PlacementPolicy;
    use std::sync::atomic::Ordering;
    let wait = parse_wait(wait)?;
    let placements = match placement {
        "spread" => vec![PlacementPolicy::Spread],
        "none" => vec![PlacementPolicy::None],
        "auto" => vec![PlacementPolicy::Auto],
        "both" => vec![PlacementPolicy::None, PlacementPolicy::Spread],
        _ => {
            return Err(Failure::bad_input(anyhow::anyhow!(
                "--placement {placement}: expected auto, spread, none or both"
            )));
        }
    };
    let wakes = match wake {
        "gate" => vec![Wake::Gate],
        "events" => vec![Wake::Events],
        "both" => vec![Wake::Events, Wake::Gate],
        _ => return Err(Failure::bad_input(anyhow::anyhow!("--wake {wake}: expected gate, events or both"))),
    };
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
    // SIGINT/SIGTERM from here on: the step running cleans up and we exit 130.
    let stop = columba_bench::interrupt_flag();
    let check =
        || if stop.load(Ordering::Relaxed) { Err(Failure::runtime(columba_bench::Interrupted)) } else { Ok(()) };
    // A step that failed because it was interrupted (its own error says so in its words) is an
    // interruption: exit 130, not a runtime error.
    let failed = |e: anyhow::Error| {
        if stop.load(Ordering::Relaxed) { Failure::runtime(columba_bench::Interrupted) } else { Failure::runtime(e) }
    };
    let floor_block = pingpong::iceoryx2_pingpong_until(&exe, false, 5000, None, &stop, None).map_err(failed)?;
    check()?;
    let spin_cores = pingpong::floor_cores();
    let floor_spin =
        pingpong::iceoryx2_pingpong_until(&exe, true, 5000, Some(spin_cores), &stop, None).map_err(failed)?;
    check()?;
    // The machine's speed when these figures were taken (on a shared VM it drifts about 2x
    // within minutes): the in-process simulation of N = 1000 on one core, as `columba bench sim
    // --n 1000 --ticks 100 --repeats 1` measures it.
    let machine_speed =
        sim_speed::measure(&[MACHINE_SPEED_N], 1, sim_speed::WARMUP_TICKS, 100, 1).map_err(failed)?[0].uav_steps_per_s;
    check()?;
    let mut fanouts = Vec::new();
    for &(n, k) in &parsed {
        let agents = n.div_ceil(k);
        if !fanouts.iter().any(|f: &columba_bench::fanout::FanOut| f.processes == agents) {
            fanouts.push(columba_bench::fanout::pipe_fanout(agents, 2000).map_err(failed)?);
            check()?;
        }
    }
    let fanout_of = |agents: usize| fanouts.iter().find(|f| f.processes == agents).expect("measured above");
    let mut rows = Vec::new();
    let bar = super::progress((parsed.len() * wakes.len() * placements.len()) as u64, json, "bench runtime");
    for (n, k) in parsed {
        for &wake in &wakes {
            for &place in &placements {
                if let Some(b) = &bar {
                    b.inc(1);
                }
                let t = columba_host::Transport::Iceoryx2;
                let (row, _) = runtime::measure(
                    &exe,
                    t,
                    wake,
                    place,
                    (host_threads, agent_threads),
                    n,
                    k,
                    wait,
                    RUNTIME_WARMUP,
                    ticks,
                )
                .map_err(failed)?;
                check()?;
                // The in-process simulator on one core over the row's flight (the same
                // scenario, seed, warm-up and ticks: the swarm closes up as it flies, so a tick
                // later in a flight costs more than one at its start), right after the row, so
                // that both see the machine of the same minute.
                let s = sim_speed::measure(&[n], 1, RUNTIME_WARMUP, ticks, 1).map_err(failed)?;
                check()?;
                rows.push(runtime::RuntimeRow { inproc_ticks_per_s: 1e6 / s[0].tick_us, ..row });
            }
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if json {
        let v = serde_json::json!({
            "floor": {
                "iceoryx2_block_one_way": floor_block,
                "iceoryx2_spin_one_way": floor_spin,
                "pipe_fanout": fanouts,
                "sim_uav_steps_per_s": machine_speed,
            },
            "results": rows,
        });
        println!("{v}");
        return Ok(EXIT_OK);
    }
    println!(
        "raw iceoryx2 ping-pong, one way: blocking p50 {:.1} µs p99 {:.1} µs; spinning (cores {}/{}) p50 {:.1} µs p99 {:.1} µs",
        floor_block.p50_us, floor_block.p99_us, spin_cores.0, spin_cores.1, floor_spin.p50_us, floor_spin.p99_us
    );
    println!(
        "machine speed: in-process simulation of N = {MACHINE_SPEED_N} on one core, {machine_speed:.0} UAV-steps/s (as `columba bench sim --n {MACHINE_SPEED_N}`)"
    );
    for f in &fanouts {
        println!(
            "raw fan-out floor, {} processes woken by a pipe each and answering on one pipe: {:.0} rounds/s (round p50 {:.1} µs, p99 {:.1} µs)",
            f.processes, f.rounds_per_s, f.round_p50_us, f.round_p99_us
        );
    }
    println!(
        "{:>6} {:>4} {:>7} {:>7} {:>7} {:>10} {:>14} {:>11} {:>11} {:>11} {:>11} {:>15} {:>12} {:>10} {:>10}",
        "N",
        "K",
        "agents",
        "wake",
        "place",
        "ticks/s",
        "UAV-upd/s",
        "tick p50",
        "tick p99",
        "rtt p50",
        "rtt p99",
        "tick/pingpong",
        "tick/fan-out",
        "in-proc/s",
        "vs in-proc"
    );
    for r in &rows {
        println!(
            "{:>6} {:>4} {:>7} {:>7} {:>7} {:>10.0} {:>14.0} {:>9.1}µs {:>9.1}µs {:>9.1}µs {:>9.1}µs {:>14.1}x {:>11.1}x {:>10.0} {:>9.2}x",
            r.n,
            r.uavs_per_agent,
            r.agents,
            r.wake,
            r.placement,
            r.ticks_per_s,
            r.uav_updates_per_s,
            r.tick_p50_us,
            r.tick_p99_us,
            r.round_trip_p50_us,
            r.round_trip_p99_us,
            r.tick_p50_us / (2.0 * floor_block.p50_us),
            r.tick_p50_us / fanout_of(r.agents).round_p50_us,
            r.inproc_ticks_per_s,
            r.ticks_per_s / r.inproc_ticks_per_s
        );
    }
    println!("(tick/pingpong: median tick latency over one raw blocking round trip;");
    println!(" tick/fan-out: over the median fan-out round of as many processes as the row has agents;");
    println!(" in-proc/s: the in-process simulator on one core over the same flight right after the row, ticks/s,");
    println!(" and vs in-proc the row's ticks/s over it)");
    println!("the host's tick by phase, mean µs (wall time, whoever ran on the host's core meanwhile; sharded, the");
    println!(" main thread's: it publishes to its own core's agents, waits for every thread, then applies and steps):");
    println!(
        "{:>6} {:>4} {:>7} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10} {:>7}",
        "N", "K", "wake", "place", "prepare", "publish", "wait", "apply", "step", "last-batch", "threads"
    );
    for r in &rows {
        let p = &r.host_phases;
        println!(
            "{:>6} {:>4} {:>7} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>10.1} {:>7}",
            r.n,
            r.uavs_per_agent,
            r.wake,
            r.placement,
            p.prepare_us,
            p.publish_us,
            p.wait_us,
            p.apply_us,
            p.step_us,
            p.last_batch,
            r.host_threads
        );
    }
    println!("the host's memory (resident, the peak of the run; per UAV: what it grew by from before the run):");
    println!("{:>6} {:>4} {:>12} {:>16}", "N", "K", "host RSS MB", "per UAV kB");
    for r in &rows {
        println!("{:>6} {:>4} {:>12.1} {:>16.1}", r.n, r.uavs_per_agent, r.host_rss_mb, r.host_rss_per_uav_kb);
    }
    Ok(EXIT_OK)
}

fn record(n: usize, ticks: u64, repeats: usize, json: bool) -> Result<u8, Failure> {
    if n == 0 || ticks == 0 || repeats == 0 {
        return Err(Failure::bad_input(anyhow::anyhow!("-n, --ticks and --repeats must be positive")));
    }
    let exe = std::env::current_exe().map_err(Failure::runtime)?;
    let bar = super::progress(4 * repeats as u64, json, "bench record");
    let r = columba_bench::record::measure(&exe, n, 50, ticks, repeats, || {
        if let Some(b) = &bar {
            b.inc(1);
        }
    })
    .map_err(Failure::runtime)?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if json {
        println!("{}", serde_json::to_string(&r).map_err(Failure::runtime)?);
        return Ok(EXIT_OK);
    }
    let s = &r.sim;
    println!(
        "recording overhead, in process: sim --scenario {} ({} UAVs, {} ticks) x {} pairs (median)",
        s.scenario, s.n_uavs, s.ticks, r.repeats
    );
    println!("  without --record {:>9.3} s", s.wall_s_plain);
    println!("  with --record    {:>9.3} s (until the file is closed)", s.wall_s_recorded);
    println!("  writer thread    {:>9.2} µs CPU per UAV-tick", s.writer_cpu_us_per_uav_tick);
    println!(
        "  overhead {:.1}% of the wall time  ({} bytes, {:.1} bytes per UAV-tick)",
        s.overhead * 100.0,
        s.file_bytes,
        s.bytes_per_uav_tick
    );
    println!(
        "recording overhead, lockstep N = {} (one UAV per agent), {} ticks x {} pairs (median)",
        r.n, r.ticks, r.repeats
    );
    println!("  without --record {:>9.0} ticks/s", r.ticks_per_s_plain);
    println!("  with --record    {:>9.0} ticks/s (incl. {:.0} ms writer drain)", r.ticks_per_s_recorded, r.drain_ms);
    println!(
        "  writer thread    {:>9.0} µs CPU per tick, {:.2} per UAV (off the tick loop)",
        r.writer_cpu_us_per_tick, r.writer_cpu_us_per_uav_tick
    );
    println!(
        "  overhead {:.1}% (median of the pairs)  ({} bytes, {:.1} bytes per UAV-tick)",
        r.overhead_pct, r.file_bytes, r.bytes_per_uav_tick
    );
    Ok(EXIT_OK)
}

fn sweep(a: &Args) -> Result<u8, Failure> {
    use columba_bench::sweep;
    use std::sync::atomic::Ordering;
    let (json, quick) = (a.json, a.quick);
    if a.ticks == 0 || a.repeats == 0 {
        return Err(Failure::bad_input(anyhow::anyhow!("--ticks and --repeats must be positive")));
    }
    let row_budget = super::wait_s("--row-budget-s", a.row_budget_s)?;
    // SIGINT/SIGTERM: the running host stops its agents and removes its files, then we exit 130.
    let stop = columba_bench::interrupt_flag();
    let interrupted = || {
        eprintln!("columba bench: interrupted; agents stopped, shared memory removed");
        Ok(130)
    };
    let exe = std::env::current_exe().map_err(Failure::runtime)?;
    let machine = sweep::machine();
    let net = sweep::ZenohNet {
        listen_ip: a.zenoh_listen.clone(),
        launcher: a.zenoh_launcher.as_deref().unwrap_or("").split_whitespace().map(String::from).collect(),
    };
    net.endpoint().map_err(|e| Failure::bad_input(e.context("--zenoh-listen")))?;
    for t in &a.transports {
        if !["iceoryx2", "uds", "inproc", "zenoh"].contains(&t.as_str()) {
            return Err(Failure::bad_input(anyhow::anyhow!(
                "--transports {t}: expected iceoryx2, uds, inproc or zenoh"
            )));
        }
    }
    let t0 = std::time::Instant::now();
    let floor = match sweep::floor(&exe, 5000, &stop, &net) {
        Ok(f) => f,
        Err(_) if stop.load(Ordering::Relaxed) => return interrupted(),
        Err(e) => return Err(Failure::runtime(e)),
    };
    let (mut configs, mut skipped) = sweep::configs(quick, machine.cores);
    if !a.transports.is_empty() {
        configs.retain(|c| a.transports.iter().any(|t| t == c.transport.name()));
        skipped.retain(|s| a.transports.contains(&s.transport));
    }
    let mut results = Vec::new();
    for (k, c) in configs.iter().enumerate() {
        let budget = sweep::Budget { warmup: 30, ticks: sweep::ticks_for(c.n, a.ticks, 20_000), wall: row_budget };
        if !json {
            eprintln!(
                "  [{}/{} {:.0} s] {} {} N={} K={} ({} ticks x {}) …",
                k + 1,
                configs.len(),
                t0.elapsed().as_secs_f64(),
                c.transport.name(),
                c.wait.name(),
                c.n,
                c.k,
                budget.ticks,
                a.repeats
            );
        }
        match sweep::measure(&exe, *c, budget, a.repeats, &stop, &net) {
            Ok(r) => results.push(r),
            Err(_) if stop.load(Ordering::Relaxed) => return interrupted(),
            Err(e) => eprintln!("  {} {} N={}: {}", c.transport.name(), c.wait.name(), c.n, super::one_clause_each(&e)),
        }
    }
    if !json {
        eprintln!("  sweep done in {:.0} s", t0.elapsed().as_secs_f64());
    }
    let ratios = sweep::ratios(&results, &floor, machine.cores);
    if let Some(path) = &a.csv {
        let mut out = String::from(
            "transport,wait,n,uavs_per_agent,agents,ticks,repeats,ticks_per_s,uav_updates_per_s,tick_p50_us,tick_p99_us,\
             round_trip_p50_us,round_trip_p99_us,cpu_us_per_tick,host_rss_mb,agent_rss_mb\n",
        );
        for r in &results {
            out += &format!(
                "{},{},{},{},{},{},{},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1}\n",
                r.transport,
                r.wait,
                r.n,
                r.uavs_per_agent,
                r.agents,
                r.ticks,
                r.repeats,
                r.ticks_per_s,
                r.uav_updates_per_s,
                r.tick_p50_us,
                r.tick_p99_us,
                r.round_trip_p50_us,
                r.round_trip_p99_us,
                r.cpu_us_per_tick,
                r.host_rss_mb,
                r.agent_rss_mb
            );
        }
        std::fs::write(path, out).map_err(Failure::runtime)?;
    }
    let plot = a.plot.clone().or_else(|| (!json).then(|| std::path::PathBuf::from("bench-ticks.svg")));
    let plot = match plot {
        Some(p) => match sweep::plot_svg(&results, &p) {
            Ok(()) => Some(p),
            Err(e) => {
                eprintln!("columba bench: no plot: {}", super::one_clause_each(&e));
                None
            }
        },
        None => None,
    };
    let report = sweep::Report { machine, floor, results, skipped, ratios };
    if json {
        println!("{}", serde_json::to_string(&report).map_err(Failure::runtime)?);
        return Ok(EXIT_OK);
    }
    let m = &report.machine;
    let f = &report.floor;
    println!("machine: {} cores, {}, kernel {}", m.cores, m.model, m.kernel);
    println!(
        "floor (one way, p50/p99 µs): iceoryx2 spin {:.1}/{:.1}, iceoryx2 block {:.1}/{:.1}, zenoh block (TCP {}) {:.1}/{:.1}, pipe same core {:.1}/{:.1}, pipe across cores {:.1}/{:.1}",
        f.iceoryx2_spin_one_way.p50_us,
        f.iceoryx2_spin_one_way.p99_us,
        f.iceoryx2_block_one_way.p50_us,
        f.iceoryx2_block_one_way.p99_us,
        a.zenoh_listen.as_deref().map_or("over loopback".to_string(), |ip| format!("to {ip}")),
        f.zenoh_block_one_way.p50_us,
        f.zenoh_block_one_way.p99_us,
        f.pipe_same_core_one_way.p50_us,
        f.pipe_same_core_one_way.p99_us,
        f.pipe_cross_core_one_way.p50_us,
        f.pipe_cross_core_one_way.p99_us
    );
    println!(
        "{:<9} {:<7} {:>5} {:>3} {:>9} {:>12} {:>9} {:>9} {:>9} {:>9} {:>9} {:>7} {:>7}",
        "transport",
        "wait",
        "N",
        "K",
        "ticks/s",
        "UAV-upd/s",
        "tick p50",
        "tick p99",
        "rtt p50",
        "rtt p99",
        "cpu/tick",
        "host MB",
        "agentMB"
    );
    for r in &report.results {
        println!(
            "{:<9} {:<7} {:>5} {:>3} {:>9.0} {:>12.0} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>7.1} {:>7.1}",
            r.transport,
            r.wait,
            r.n,
            r.uavs_per_agent,
            r.ticks_per_s,
            r.uav_updates_per_s,
            r.tick_p50_us,
            r.tick_p99_us,
            r.round_trip_p50_us,
            r.round_trip_p99_us,
            r.cpu_us_per_tick,
            r.host_rss_mb,
            r.agent_rss_mb
        );
        if let Some(note) = &r.note {
            println!("{:<9} {:<7} {:>5} {:>3}   ^ {note}", "", "", "", "");
        }
    }
    for s in &report.skipped {
        println!("{:<9} {:<7} {:>5} {:>3}   skipped: {}", s.transport, s.wait, s.n, s.uavs_per_agent, s.reason);
    }
    println!("ratios (this run):");
    for r in &report.ratios {
        println!(
            "  {:<78} {:>8.2}  target {:<6} {}",
            r.what,
            r.value,
            r.target,
            if r.target == "-" {
                "(no target)"
            } else if r.met {
                "met"
            } else {
                "NOT met"
            }
        );
    }
    if let Some(p) = &plot {
        println!("plot: {}", p.display());
    }
    Ok(EXIT_OK)
}
