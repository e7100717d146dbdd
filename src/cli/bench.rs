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
}

pub fn run(a: Args) -> Result<u8, Failure> {
    match a.what {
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
