//! `columba compare`: every controller over seeds 1..K, one table.
use super::{ControllerArg, EXIT_OK, Failure, ScenarioArgs};
use clap::ValueEnum;
use columba_world::compare::{Loss, Row, aggregate_with, check_losses, run_seeds_with};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Seeds 1..=K.
    #[arg(long, default_value_t = 20)]
    pub seeds: u64,
    /// Comma-separated controllers (default: all five: pigeon, egalitarian, hierarchical,
    /// no-temp-targets, olfati-saber).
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
    /// Lose UAV at time T in every run (its agent gone: it holds its last command); repeatable.
    #[arg(long = "lose", value_name = "UAV@T")]
    pub lose: Vec<Loss>,
    #[command(flatten)]
    pub toggles: super::RuleToggles,
}

pub fn run(a: Args) -> Result<u8, Failure> {
    let mut scn = a.scenario.load()?;
    a.toggles.apply(&mut scn)?;
    if a.seeds == 0 {
        return Err(Failure::bad_input(anyhow::anyhow!("--seeds must be at least 1")));
    }
    let controllers =
        if a.controllers.is_empty() { ControllerArg::value_variants().to_vec() } else { a.controllers.clone() };
    let threads = a.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let seeds: Vec<u64> = (1..=a.seeds).collect();
    let rules = a.scenario.rules.rules();
    check_losses(&scn, &a.lose).map_err(Failure::bad_input)?;
    let mut rows: Vec<Row> = Vec::new();
    let mut all_runs = Vec::new();
    let bar = super::progress((controllers.len() * seeds.len()) as u64, a.json, "compare");
    for c in &controllers {
        if let Some(b) = &bar {
            b.set_message(format!("compare {}", c.variant().name()));
        }
        let tick = |_| {
            if let Some(b) = &bar {
                b.inc(1);
            }
        };
        let runs = run_seeds_with(&scn, c.variant(), &seeds, threads, &a.lose, tick).map_err(Failure::bad_input)?;
        let mut row = aggregate_with(c.variant(), rules, &runs, &a.lose);
        if !a.toggles.with.is_empty() {
            row.rules = format!("{}-with-{}", row.rules, a.toggles.with.join("+"));
        }
        if !a.toggles.without.is_empty() {
            row.rules = format!("{}-without-{}", row.rules, a.toggles.without.join("+"));
        }
        rows.push(row);
        all_runs.extend(runs);
    }
    if let Some(b) = bar {
        b.finish_and_clear();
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
        let lost: Vec<String> = a.lose.iter().map(|l| format!("{}@{}", l.uav, l.t)).collect();
        let lost = if lost.is_empty() { String::new() } else { format!(", lost {}", lost.join(" ")) };
        let without = if a.toggles.without.is_empty() {
            String::new()
        } else {
            format!(" without {}", a.toggles.without.join(", "))
        };
        println!("{} ({} rules{without}), seeds 1..{}{lost}", scn.name, rules.name(), a.seeds);
        println!(
            "{:<16} {:>6} {:>7} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>7} {:>7} {:>7}",
            "controller",
            "clean",
            "arrive",
            "t_arr s",
            "pen.runs",
            "col.runs",
            "unarr.runs",
            "min sep",
            "min clr",
            "order",
            "H share",
            "|u| N"
        );
        for r in &rows {
            println!(
                "{:<16} {:>3}/{:<2} {:>6.0}% {:>9} {:>9} {:>9} {:>9} {:>8.1} {:>8.1} {:>7.3} {:>7.2} {:>7.2}",
                r.controller,
                r.clean_runs,
                r.runs,
                r.arrival_rate * 100.0,
                r.arrival_time_mean_s.map_or("-".into(), |t| format!("{t:.1}")),
                r.penetration_runs,
                r.collision_runs,
                r.unarrived_runs,
                r.min_separation_m,
                r.min_clearance_m,
                r.order_mean,
                r.hierarchical_share,
                r.control_effort_mean
            );
        }
    }
    Ok(EXIT_OK)
}
