//! Input that cannot be meant is refused with exit 2 and the bound in the message, before
//! anything starts: waits beyond a day, a realtime factor no agent could keep up with, kills after
//! the run ends, a run that cannot end, and scenario files too large to be one (read no further).
mod common;
use common::*;
use std::time::{Duration, Instant};

fn refused(args: &[&str], needle: &str) {
    let t0 = Instant::now();
    let out = columba().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: `{needle}` not in: {err}");
    assert_eq!(err.trim().lines().count(), 1, "{args:?}: one line: {err}");
    assert!(t0.elapsed() < Duration::from_secs(10), "{args:?} took {:?}", t0.elapsed());
}

#[test]
fn waits_factors_and_kills_beyond_their_bounds_exit_2_naming_the_bound() {
    refused(&["run", "--ready-timeout-s", "1e300"], "at most 86400 s");
    refused(&["run", "--tick-timeout-ms", "999999999999"], "at most a day");
    refused(&["run", "--mode", "realtime", "--realtime-factor", "1e12"], "at most 100");
    refused(&["run", "--kill", "3@1000"], "after the run ends (t_max = 300 s)");
    refused(&["bench", "--row-budget-s", "1e300"], "at most 86400 s");
    refused(&["agent", "--run", "x", "--agent", "0", "--uavs", "0-0", "--open-timeout-s", "1e300"], "at most 86400 s");
}

#[test]
fn a_run_that_cannot_end_and_oversized_scenario_files_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper.toml")).unwrap();
    let endless = dir.path().join("endless.toml");
    std::fs::write(&endless, edit(&text, "t_max = 300.0", "t_max = 1e300")).unwrap();
    refused(&["sim", "--scenario", endless.to_str().unwrap()], "at most 10000000");
    let big = dir.path().join("big.toml");
    std::fs::write(&big, vec![b'#'; 5 << 20]).unwrap();
    refused(&["sim", "--scenario", big.to_str().unwrap()], "larger than 4 MiB");
    // An endless file is read no further than the bound.
    refused(&["sim", "--scenario", "/dev/zero"], "larger than 4 MiB");
}
