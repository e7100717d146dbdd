//! `columba replay FILE.mcap`: re-run the recorded scenario and seed in process and check that
//! every UAV's state at every tick is identical, bit for bit, to the recording.
use super::{EXIT_INCOMPLETE, EXIT_OK, Failure};
use columba_record::read::{Recording, replay};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A recording written by `--record`.
    pub file: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Exit 0 when identical, 1 at the first difference.
pub fn run(a: Args) -> Result<u8, Failure> {
    let rec = Recording::open(&a.file).map_err(Failure::bad_input)?;
    let r = replay(&rec).map_err(Failure::bad_input)?;
    if a.json {
        println!("{}", serde_json::to_string(&r).map_err(Failure::runtime)?);
    } else if r.identical {
        let upto = if r.interrupted { ", up to the signal that ended the recorded flight" } else { "" };
        println!(
            "identical: {} ticks{upto}, every UAV bit for bit (trajectory hash {})",
            r.ticks_matched, r.replayed_trajectory_hash
        );
    } else if let Some(d) = &r.first_difference {
        let uav = d.uav.map_or(String::new(), |u| format!(", UAV {u}"));
        println!(
            "differs at tick {}{uav}: {} recorded {} replayed {} ({} ticks identical before)",
            d.tick, d.field, d.recorded, d.replayed, r.ticks_matched
        );
        if let Some(b) = &d.blame {
            println!("  {b}");
        }
    }
    Ok(if r.identical { EXIT_OK } else { EXIT_INCOMPLETE })
}
