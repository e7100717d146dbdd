//! The arrival and trap rules at scale, end to end: a distributed lockstep run of `swarm-200`
//! with its 200 UAVs packed 20 to an agent process gives the same trajectory, bit for bit, as `columba sim`; the run
//! leaves no shared memory and no agent process behind. The time limit is cut to 20 s (a temp
//! scenario file) to keep the test quick; the trajectory hash covers every UAV at every tick.
mod common;
use common::edit;
use std::process::{Command, Output};

fn columba() -> Command {
    Command::new(env!("CARGO_BIN_EXE_columba"))
}

fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: stdout {:?} stderr {}", out.stdout, String::from_utf8_lossy(&out.stderr)))
}

/// Files of the run left in /dev/shm (its iceoryx2 prefix or root directory).
fn leftovers(id: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|name| name.starts_with(&format!("cb_{id}_")) || *name == format!("cb-{id}"))
        .collect()
}

fn alive(pid: u64) -> bool {
    // A zombie is not alive: read the state from /proc.
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => !s.split(") ").nth(1).is_some_and(|r| r.starts_with('Z')),
        Err(_) => false,
    }
}

#[test]
fn lockstep_runs_of_swarm_200_packed_and_threaded_match_sim() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/swarm-200.toml")).unwrap();
    assert!(text.contains("t_max = 300.0"));
    let scn = dir.path().join("swarm-200-short.toml");
    std::fs::write(&scn, edit(&text, "t_max = 300.0", "t_max = 20.0")).unwrap();

    let sim = json(&columba().args(["sim", "--json", "--scenario"]).arg(&scn).output().unwrap());
    assert_eq!(sim["n_uavs"], 200);
    assert_eq!(sim["ticks"], 200);

    // Packed 20 to an agent; then fewer, bigger agents running their controllers on several
    // threads, on every transport: the same trajectory.
    for (transport, k, threads) in
        [("iceoryx2", "20", "1"), ("iceoryx2", "50", "3"), ("uds", "100", "2"), ("inproc", "50", "2")]
    {
        let id = format!("t{}-s200-{transport}-{k}", std::process::id());
        let out = columba()
            .args(["run", "--transport", transport, "--uavs-per-agent", k, "--agent-threads", threads])
            .args(["--mode", "lockstep", "--json", "--run-id", &id, "--scenario"])
            .arg(&scn)
            .output()
            .unwrap();
        let v = json(&out);
        let what = format!("{transport}, {k} per agent, {threads} threads");
        // 20 s is too short to arrive: the run completes with exit code 1.
        assert_eq!(out.status.code(), Some(1), "{what}: {}", String::from_utf8_lossy(&out.stderr));
        assert_eq!(v["mode"], "lockstep");
        let agents = 200 / k.parse::<usize>().unwrap();
        assert_eq!(v["agents"].as_array().unwrap().len(), agents, "{what}");
        assert_eq!(v["agent_threads"], threads.parse::<u64>().unwrap(), "{what}");
        assert_eq!(v["ticks"], sim["ticks"]);
        assert_eq!(v["trajectory_hash"], sim["trajectory_hash"], "{what}: distributed lockstep = sim, bit for bit");

        for a in v["agents"].as_array().unwrap().iter().filter(|a| a["exit"] != "thread") {
            let pid = a["pid"].as_u64().unwrap();
            assert!(!alive(pid), "agent pid {pid} still alive");
        }
        assert_eq!(leftovers(&id), Vec::<String>::new(), "shared memory left behind");
    }
}
