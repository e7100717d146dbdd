//! `columba inspect FILE.mcap`: what a recording holds.
use super::{EXIT_OK, Failure};
use columba_record::read::{Info, Recording};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A recording written by `--record`.
    pub file: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> Result<u8, Failure> {
    let rec = Recording::open(&a.file).map_err(Failure::bad_input)?;
    let info = rec.info().map_err(Failure::bad_input)?;
    if a.json {
        println!("{}", serde_json::to_string(&info).map_err(Failure::runtime)?);
    } else {
        print_human(&info);
    }
    Ok(EXIT_OK)
}

fn print_human(i: &Info) {
    let s = &i.scenario;
    println!("{} ({} bytes)", i.file, i.bytes);
    println!(
        "  scenario {} seed {}, {} controller, {} rules, recorded by columba {} ({})",
        s.name, s.seed, s.controller, s.rules, s.columba_version, s.mode
    );
    if let Some(id) = &s.run_id {
        println!("  run id {id}");
    }
    for l in &s.losses {
        println!("  UAV {} lost at t = {:.1} s (scripted)", l.uav, l.t);
    }
    println!(
        "  {} UAVs, {} ticks, duration {:.1} s simulated (dt_ctrl {} s, t_max {} s)",
        i.n_uavs, i.ticks, i.duration_s, s.dt_ctrl, s.t_max
    );
    println!("  channels:");
    println!("    {:<20} {:<26} {:<11} {:>9}", "topic", "schema", "encoding", "messages");
    for c in &i.channels {
        println!("    {:<20} {:<26} {:<11} {:>9}", c.topic, c.schema, c.message_encoding, c.messages);
    }
    if let Some(v) = &i.summary {
        let f = |k: &str| match v.get(k) {
            None | Some(serde_json::Value::Null) => "-".to_string(),
            Some(serde_json::Value::String(s)) => s.clone(),
            Some(serde_json::Value::Number(x)) if x.is_f64() => format!("{:.3}", x.as_f64().unwrap_or(0.0)),
            Some(x) => x.to_string(),
        };
        println!("  summary:");
        println!(
            "    arrived {} ({} of {}), arrival time {} s, clean {}",
            f("arrived"),
            f("arrived_count"),
            f("n_uavs"),
            f("arrival_time_s"),
            f("clean")
        );
        println!(
            "    min separation {} m, collisions {}, min clearance {} m, penetrations {}",
            f("min_separation_m"),
            f("collisions"),
            f("min_clearance_m"),
            f("penetrations")
        );
        println!(
            "    order mean {}, hierarchical share {}, temporary targets {}, safety overrides {}",
            f("order_mean"),
            f("hierarchical_share"),
            f("temp_target_activations"),
            f("safety_overrides")
        );
        println!("    ticks {}, trajectory hash {}", f("ticks"), f("trajectory_hash"));
        if v.get("ticks_per_s").is_some() {
            println!("    {} mode over {}, {} ticks/s", f("mode"), f("transport"), f("ticks_per_s"));
        }
    } else {
        println!("  no summary (the run did not finish)");
    }
    if let Some(l) = &i.latency {
        let legs = [
            ("downlink", l.downlink),
            ("compute", l.compute),
            ("uplink", l.uplink),
            ("round_trip", l.round_trip),
            ("tick", l.tick),
        ];
        for (leg, p) in legs {
            println!(
                "  latency {leg:<10} p50 {:>8.1} µs  p99 {:>8.1} µs  max {:>8.1} µs",
                p.p50_us, p.p99_us, p.max_us
            );
        }
    }
    if i.faults.is_empty() {
        println!("  fault events: none");
    } else {
        println!("  fault events:");
        for e in &i.faults {
            let uav = e.uav.map_or(String::new(), |u| format!(" UAV {u}"));
            let detail = e.detail.to_string();
            let detail = if detail.is_empty() { detail } else { format!(" {detail}") };
            println!("    t = {:>7.1} s  {}{uav}{detail}", e.t, e.kind);
        }
    }
}
