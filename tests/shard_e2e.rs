//! End-to-end tests of the sharded host (`sim-host/src/shard.rs`): with the agents spread over the
//! cores, a host thread per core prepares, publishes to and collects from the agents of its core.
//! Real host, real agent processes, real shared memory; each test has its own run id and checks
//! that nothing of the run survives it. On a machine with one core nothing is sharded, and the
//! tests check that instead.
mod common;
use columba_host::placement::{SHARDED_HOST_CORE_SHARE, allowed_cpus, spread_with};
use common::*;
use std::path::{Path, PathBuf};

/// swarm30 (30 UAVs, an agent each: `--placement auto` spreads them) flying for at most `t_max` s.
fn swarm30(dir: &Path, t_max: f64) -> PathBuf {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/swarm30.toml")).unwrap();
    let text = edit(&text, "t_max = 300.0", &format!("t_max = {t_max:.1}"));
    let p = dir.join("swarm30.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// The host threads a default run of 30 agents gets here: one per core (at most 8).
fn threads_here() -> usize {
    let n = allowed_cpus().len().min(8);
    if n < 2 { 1 } else { n }
}

fn run(scn: &Path, id: &str, args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let out = columba().args(["run", "--json", "--run-id", id, "--scenario"]).arg(scn).args(args).output().unwrap();
    let v = json(&out);
    (out.status.code(), v)
}

#[test]
fn a_sharded_run_flies_bit_for_bit_as_sim_and_as_a_single_host_thread() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = swarm30(dir.path(), 10.0);
    let sim = json(&columba().args(["sim", "--json", "--scenario"]).arg(&scn).output().unwrap());
    for threads in ["0", "1"] {
        let id = run_id(&format!("shard-{threads}"));
        // (Exit 1: 10 s are too short to arrive.)
        let (_, v) = run(&scn, &id, &["--host-threads", threads]);
        assert!(v["faults"]["losses"].as_array().unwrap().is_empty(), "{}", v["faults"]);
        assert_eq!(v["trajectory_hash"], sim["trajectory_hash"], "--host-threads {threads}");
        assert_eq!(v["ticks"], sim["ticks"]);
        let want = if threads == "1" { 1 } else { threads_here() };
        assert_eq!(v["host_threads"], want, "--host-threads {threads}");
        let agents = v["agents"].as_array().unwrap();
        assert_eq!(agents.len(), 30);
        if want > 1 {
            // Pinned as the sharded plan says: fewer agents on the host's core, which also does
            // the tick's serial part.
            let plan = spread_with(&allowed_cpus()[..want], 30, SHARDED_HOST_CORE_SHARE);
            assert_eq!(v["host_cpu"].as_u64(), plan.host_cpu.map(|c| c as u64));
            let got: Vec<u64> = agents.iter().map(|a| a["cpus"][0].as_u64().unwrap()).collect();
            let expect: Vec<u64> = plan.agent_cpu.iter().map(|&c| c as u64).collect();
            assert_eq!(got, expect);
        }
        for leg in ["downlink", "compute", "uplink", "round_trip", "tick"] {
            assert!(v["latency"][leg]["p50_us"].as_f64().unwrap() > 0.0, "{leg}");
        }
        assert!(v["host_phases"]["publish_us"].as_f64().unwrap() > 0.0);
        assert_clean_exit(&v, &id);
    }
}

#[test]
fn agents_killed_on_every_host_thread_are_lost_by_exit_and_restarted() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = swarm30(dir.path(), 300.0);
    let id = run_id("shard-kill");
    // Agent 3 is served by a worker thread, agent 27 by the main thread (the host's core's
    // agents come last).
    let (code, v) =
        run(&scn, &id, &["--kill", "3@2", "--kill", "27@3", "--restart", "on-failure", "--restart-backoff-ms", "20"]);
    assert_eq!(code, Some(1), "a run with a fault exits 1: {}", v["faults"]);
    assert_eq!(v["host_threads"], threads_here());
    let mut l = losses(&v);
    l.sort();
    assert_eq!(l.len(), 2, "{}", v["faults"]);
    for ((uav, path), want) in l.iter().zip([3, 27]) {
        assert_eq!(*uav, want);
        assert!(["exit", "node-dead"].contains(&path.as_str()), "{l:?}");
    }
    for loss in v["faults"]["losses"].as_array().unwrap() {
        assert_eq!(loss["injected"], true);
        assert!(loss["detection_ms"].as_f64().unwrap() < 1000.0, "{loss}");
    }
    let mut restarted: Vec<u64> =
        v["faults"]["restarts"].as_array().unwrap().iter().map(|r| r["agent"].as_u64().unwrap()).collect();
    restarted.sort();
    assert_eq!(restarted, [3, 27], "{}", v["faults"]);
    for o in v["faults"]["outcomes"].as_array().unwrap() {
        assert_eq!(o["state"], "restarted", "{o}");
        assert_eq!(o["final_incarnation"], 1);
    }
    assert_eq!(v["faults"]["injected_kills"], 2);
    assert_clean_exit(&v, &id);
}

#[test]
fn misbehaving_agents_of_every_host_thread_are_rejected_and_lost() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = swarm30(dir.path(), 3.0);
    let id = run_id("shard-bad");
    // NaN commands on a worker thread's agent and on the main thread's; a hung agent on each.
    let (code, v) = run(
        &scn,
        &id,
        &[
            "--tick-timeout-ms",
            "400",
            "--misbehave",
            "2:nan",
            "--misbehave",
            "28:nan",
            "--misbehave",
            "5:hang-after-first-tick",
            "--misbehave",
            "25:hang-after-first-tick",
        ],
    );
    assert_eq!(code, Some(1), "{}", v["faults"]);
    assert_eq!(v["host_threads"], threads_here());
    let mut l = losses(&v);
    l.sort();
    let want: Vec<(u64, String)> =
        [(2, "faulty"), (5, "deadline"), (25, "deadline"), (28, "faulty")].map(|(u, p)| (u, p.to_string())).into();
    assert_eq!(l, want, "{}", v["faults"]);
    assert_eq!(v["faults"]["rejected"]["not-finite"], 6, "three each, then faulty: {}", v["faults"]);
    for loss in v["faults"]["losses"].as_array().unwrap().iter().filter(|l| l["path"] == "deadline") {
        let ms = loss["detection_ms"].as_f64().unwrap();
        assert!(ms >= 300.0, "detected at the 400 ms tick deadline, not before: {ms}");
    }
    // The others flew every tick.
    assert_eq!(v["ticks"], 30);
    assert_clean_exit(&v, &id);
}

#[test]
fn an_intruder_on_either_host_thread_changes_no_trajectory() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = swarm30(dir.path(), 3.0);
    let expect = sim_hash(&scn);
    let id = run_id("shard-foreign");
    // Agents 6 (a worker thread's) and 26 (the main thread's) also try to command the next UAV.
    let (_, v) = run(&scn, &id, &["--misbehave", "6:other-uav-service", "--misbehave", "26:other-uav-service"]);
    assert_eq!(v["host_threads"], threads_here());
    assert_eq!(v["trajectory_hash"].as_str().unwrap(), expect, "{}", v["faults"]);
    assert!(v["faults"]["losses"].as_array().unwrap().is_empty(), "{}", v["faults"]);
    assert_clean_exit(&v, &id);
}

#[test]
fn packed_agents_are_sharded_whole_and_keep_the_trajectory() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = swarm30(dir.path(), 10.0);
    let expect = sim_hash(&scn);
    // 4 UAVs per agent: 8 agents, the last with 2; each host thread serves whole agents.
    let id = run_id("shard-packed");
    let (_, v) = run(&scn, &id, &["--uavs-per-agent", "4", "--placement", "spread"]);
    assert_eq!(v["host_threads"], threads_here());
    assert_eq!(v["agents"].as_array().unwrap().len(), 8);
    assert_eq!(v["trajectory_hash"].as_str().unwrap(), expect, "{}", v["faults"]);
    assert!(v["faults"]["losses"].as_array().unwrap().is_empty(), "{}", v["faults"]);
    assert_clean_exit(&v, &id);
}
