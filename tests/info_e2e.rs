//! The run's info end to end: an agent started by hand (over iceoryx2, next to agents the host
//! spawned) is told what its hello must carry and the verdict on it, is watched by the node
//! that said the hello whatever its name, and comes back after a loss as the incarnation the
//! host expects.
mod common;
use common::*;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// `columba agent` by hand for agent 0 (UAV 0) of run `id`, with `extra` arguments.
fn agent0(id: &str, extra: &[&str]) -> Child {
    columba()
        .args(["agent", "--run", id, "--uav", "0"])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits (at most 20 s) for `child` to exit; its status and stderr.
fn finish(child: Child) -> (Option<i32>, String) {
    let out = child.wait_with_output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn a_hello_the_host_does_not_expect_is_refused_and_the_agent_is_told_why() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 3.0);
    let id = run_id("refused");
    let host = spawn_on(&["run", "--json", "--run-id", &id, "--external-agents", "0"], &scn);
    wait_claimed(&id);
    // The wrong incarnation: refused, with the host's reason, status 5.
    let (code, err) = finish(agent0(&id, &["--incarnation", "3"]));
    assert_eq!(code, Some(5), "{err}");
    assert!(err.contains("wrong-incarnation") && err.contains("expects incarnation 0"), "{err}");
    // UAVs that are not the agent's: refused by the agent itself, from the run's info.
    let out = columba().args(["agent", "--run", &id, "--agent", "0", "--uavs", "0-1"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("flies UAVs 0-0") && err.contains("10 in all"), "{err}");
    // Without --incarnation it says the one the host expects, and flies.
    let (code, err) = finish(agent0(&id, &[]));
    assert_eq!(code, Some(0), "{err}");
    let out = host.wait_with_output().unwrap();
    let v = json(&out);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("refused a hello of agent 0 for UAV 0 (incarnation 3): wrong-incarnation"), "{log}");
    assert_eq!(v["faults"]["rejected"]["stray-hello"], 1, "{}", v["faults"]);
    assert_eq!(v["faults"]["rejected"].as_object().unwrap().len(), 1, "{}", v["faults"]);
    let a0 = &v["agents"][0];
    assert_eq!((a0["exit"].as_str(), a0["pid"].is_null()), (Some("external"), true), "{a0}");
    assert!(a0["latency"]["round_trip"]["count"].as_u64().unwrap() > 0, "{a0}");
    assert_eq!(v["agents"][1]["exit"], "exit 0");
    assert_clean_exit(&v, &id);
}

#[test]
fn an_agent_by_hand_is_watched_by_its_node_whatever_its_name_and_comes_back_as_the_next_incarnation() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    // Realtime at half the wall rate: the deadline (two 200 ms periods) is slower than the
    // dead-node check, which is the path under test.
    let scn = short_paper(dir.path(), 4.0);
    let id = run_id("oddname");
    let args = ["run", "--json", "--run-id", &id, "--external-agents", "0", "--mode", "realtime"];
    let host = spawn_on(&[&args[..], &["--realtime-factor", "0.5"]].concat(), &scn);
    wait_claimed(&id);
    let mut first = agent0(&id, &["--misbehave", "odd-node-name"]);
    std::thread::sleep(Duration::from_millis(1500));
    first.kill().unwrap();
    first.wait().unwrap();
    // Once the host has seen the loss (and freed the dead node's ports), a new process by hand
    // takes the incarnation the run's info says.
    std::thread::sleep(Duration::from_millis(1000));
    let t0 = Instant::now();
    let (code, err) = finish(agent0(&id, &[]));
    assert_eq!(code, Some(0), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(20));
    let out = host.wait_with_output().unwrap();
    let v = json(&out);
    assert_eq!(losses(&v), vec![(0, "node-dead".to_string())], "{}", v["faults"]);
    let restarts = v["faults"]["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 1, "{}", v["faults"]);
    assert_eq!((restarts[0]["agent"].as_u64(), restarts[0]["incarnation"].as_u64()), (Some(0), Some(1)));
    assert_eq!(v["agents"][0]["incarnation"], 1);
    assert_eq!(v["faults"]["rejected"].as_object().unwrap().len(), 0, "{}", v["faults"]);
    assert_clean_exit(&v, &id);
}
