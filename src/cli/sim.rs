//! `columba sim`: the in-process simulator.
use super::{EXIT_INCOMPLETE, EXIT_OK, Failure};
use columba_record::{Finish, ScenarioRecord};
use columba_world::Summary;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub scenario: super::ScenarioArgs,
    /// The controller every UAV runs.
    #[arg(long, value_enum, default_value = "pigeon")]
    pub controller: super::ControllerArg,
    /// Seed of the start states (default: the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Write trajectory.csv and summary.json into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Lose UAV at time T (its agent gone: it holds its last command, neighbours see it lost);
    /// repeatable.
    #[arg(long = "lose", value_name = "UAV@T")]
    pub lose: Vec<columba_world::compare::Loss>,
    /// Record the run to an MCAP file (open it in Foxglove; `columba inspect`, `columba replay`).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Serve the run live to Foxglove over WebSocket while it flies (open `ws://ADDR` in
    /// Foxglove); ADDR defaults to 127.0.0.1:8765, port 0 takes any free port (printed).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = columba_record::live::DEFAULT_ADDR)]
    pub live: Option<std::net::SocketAddr>,
    /// Threads of each tick (the swarm cut into that many ranges of UAVs); every count flies the
    /// same bits.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=1024))]
    pub threads: u16,
    #[command(flatten)]
    pub toggles: super::RuleToggles,
}

pub fn run(a: Args) -> Result<u8, Failure> {
    let mut scn = a.scenario.load()?;
    a.toggles.apply(&mut scn)?;
    let seed = a.seed.unwrap_or(scn.seed);
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir)
            .map_err(|e| Failure::bad_input(anyhow::anyhow!("--out {}: {e}", dir.display())))?;
    }
    columba_world::compare::check_losses(&scn, &a.lose).map_err(Failure::bad_input)?;
    let mut meta = ScenarioRecord::new(&scn, seed, a.controller.variant(), a.scenario.rules.rules().name(), "sim");
    meta.losses = a.lose.iter().map(|&l| l.into()).collect();
    let recorder = super::recorder(a.record.as_deref(), a.live, &scn, meta)?;
    let mut sinks = super::TickSinks::new(&scn, a.json, a.out.as_deref(), recorder)?;
    // SIGINT/SIGTERM end the flight after the tick under way; the result so far is printed and
    // the recording finished, then the exit is 130.
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).map_err(Failure::runtime)?;
    }
    let threads = a.threads as usize;
    let summary = columba_world::sim::run_until(&scn, seed, a.controller.variant(), threads, &a.lose, &stop, |w| {
        sinks.on_tick(w)
    })
    .map_err(Failure::bad_input)?;
    let interrupted = stop.load(Ordering::Relaxed);
    let out = Output { summary: &summary, interrupted };
    let mut failed = sinks.close(|| Ok(Finish { summary: serde_json::to_value(out)?, ..Default::default() }));
    if let Some(dir) = &a.out {
        let written = (|| -> anyhow::Result<()> {
            let js = serde_json::to_string_pretty(&out)?;
            std::fs::write(dir.join("summary.json"), js + "\n")?;
            // The scenario as flown (rules applied), so `columba plot DIR` can draw its obstacles.
            std::fs::write(dir.join("scenario.toml"), toml::to_string(&scn)?)?;
            Ok(())
        })();
        if let Err(e) = written {
            failed.get_or_insert(Failure::runtime(e.context(format!("--out {}", dir.display()))));
        }
    }
    if a.json {
        println!("{}", serde_json::to_string(&out).map_err(Failure::runtime)?);
    } else {
        print_human(&summary);
        if interrupted {
            println!("  interrupted");
        }
    }
    if let Some(f) = failed {
        return Err(f);
    }
    Ok(if interrupted {
        super::EXIT_INTERRUPTED
    } else if summary.clean {
        EXIT_OK
    } else {
        EXIT_INCOMPLETE
    })
}

/// The `--json` object: the summary, and `interrupted` when a signal ended the flight.
#[derive(serde::Serialize, Clone, Copy)]
struct Output<'a> {
    #[serde(flatten)]
    summary: &'a Summary,
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    interrupted: bool,
}

pub fn print_human(s: &Summary) {
    let arrival = match s.arrival_time_s {
        Some(t) => format!("arrived at t = {t:.1} s"),
        None => {
            format!("did not arrive ({} of {} within R_arrive at t = {:.1} s)", s.arrived_count, s.n_uavs, s.sim_time_s)
        }
    };
    println!("{} seed {}: {} UAVs, {} controller, {}", s.scenario, s.seed, s.n_uavs, s.controller, arrival);
    println!(
        "  min separation {:.1} m, collisions {}, min clearance {:.1} m, penetrations {}",
        s.min_separation_m, s.collisions, s.min_clearance_m, s.penetrations
    );
    println!(
        "  order mean {:.3} min {:.3}, hierarchical share {:.2}, temporary targets {}, safety overrides {}",
        s.order_mean, s.order_min, s.hierarchical_share, s.temp_target_activations, s.safety_overrides
    );
    println!("  {} ticks in {:.2} s wall, trajectory hash {}", s.ticks, s.wall_s, s.trajectory_hash);
    println!("  {}", if s.clean { "clean run" } else { "not clean" });
}
