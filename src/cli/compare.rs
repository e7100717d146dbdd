//! `columba compare`: every controller over seeds 1..K, one table.
use super::{ControllerArg, EXIT_OK, Failure, ScenarioArgs};
use clap::ValueEnum;
use columba_core::compare::{Row, aggregate, run_seeds};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Seeds 1..=K.
    #[arg(long, default_value_t = 20)]
    pub seeds: u64,
    /// Comma-separated controllers (default: pigeon, egalitarian, hierarchical, no-temp-targets).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub controllers: Vec<ControllerArg>,
    /// Worker threads (default: the number of cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print a JSON array, one object per controller.
    #[arg(long)]
    pub json: bool,
    /// Write compare.json and runs.json (every run's summary) into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<u8, Failure> {
    let scn = a.scenario.load()?;
    if a.seeds == 0 {
        return Err(Failure::bad_input(anyhow::anyhow!("--seeds must be at least 1")));
    }
    let controllers =
        if a.controllers.is_empty() { ControllerArg::value_variants().to_vec() } else { a.controllers.clone() };
    let threads = a.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let seeds: Vec<u64> = (1..=a.seeds).collect();
    let rules = a.scenario.rules.rules();
    let mut rows: Vec<Row> = Vec::new();
    let mut all_runs = Vec::new();
    for c in &controllers {
        let runs = run_seeds(&scn, c.variant(), &seeds, threads).map_err(Failure::bad_input)?;
        rows.push(aggregate(c.variant(), rules, &runs));
        all_runs.extend(runs);
    }
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir)
            .map_err(|e| Failure::bad_input(anyhow::anyhow!("--out {}: {e}", dir.display())))?;
        let w = |name: &str, v: String| std::fs::write(dir.join(name), v + "\n").map_err(Failure::runtime);
        w("compare.json", serde_json::to_string_pretty(&rows).map_err(Failure::runtime)?)?;
        w("runs.json", serde_json::to_string_pretty(&all_runs).map_err(Failure::runtime)?)?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&rows).map_err(Failure::runtime)?);
    } else {
        println!("{} ({} rules), seeds 1..{}", scn.name, rules.name(), a.seeds);
        println!(
            "{:<16} {:>6} {:>7} {:>9} {:>9} {:>9} {:>8} {:>8} {:>7} {:>7}",
            "controller",
            "clean",
            "arrive",
            "t_arr s",
            "pen.runs",
            "col.runs",
            "min sep",
            "min clr",
            "order",
            "H share"
        );
        for r in &rows {
            println!(
                "{:<16} {:>3}/{:<2} {:>6.0}% {:>9} {:>9} {:>9} {:>8.1} {:>8.1} {:>7.3} {:>7.2}",
                r.controller,
                r.clean_runs,
                r.runs,
                r.arrival_rate * 100.0,
                r.arrival_time_mean_s.map_or("-".into(), |t| format!("{t:.1}")),
                r.penetration_runs,
                r.collision_runs,
                r.min_separation_m,
                r.min_clearance_m,
                r.order_mean,
                r.hierarchical_share
            );
        }
    }
    Ok(EXIT_OK)
}
