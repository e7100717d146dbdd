//! End-to-end tests of agent identity: the run's secret in every hello, dead-node reports checked
//! before anyone is killed, and restarts whose ports another process holds. Real host, agents and
//! intruders (`columba agent` test doubles started by hand, as another process of the user would).
mod common;
use common::*;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// `columba agent` for agent `a` (its one UAV `a`) of run `id`, started by hand with `extra`.
fn intruder(id: &str, a: usize, extra: &[&str]) -> Child {
    columba()
        .args(["agent", "--run", id, "--agent", &a.to_string(), "--uavs", &format!("{a}-{a}")])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn a_spawned_agents_secret_is_in_its_environment_not_its_command_line() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 20.0);
    let id = run_id("secret-env");
    let run = spawn_on(&["run", "--json", "--mode", "realtime", "--realtime-factor", "10", "--run-id", &id], &scn);
    wait_claimed(&id);
    let secret = std::fs::read_to_string(format!("/dev/shm/cb-{id}/secret")).unwrap();
    let secret = secret.trim();
    assert_eq!(secret.len(), 32);
    let t0 = Instant::now();
    let agents = loop {
        let a = children_of(run.id());
        if a.len() == 10 {
            break a;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "agents {a:?}");
        std::thread::sleep(Duration::from_millis(20));
    };
    for pid in agents {
        assert!(!cmdline(pid).iter().any(|a| a.contains(secret)), "the secret is on a command line");
        let env = std::fs::read(format!("/proc/{pid}/environ")).unwrap();
        let env = String::from_utf8_lossy(&env);
        assert!(env.split('\0').any(|v| v == format!("COLUMBA_RUN_SECRET={secret}")), "agent {pid} lacks it");
    }
    let out = run.wait_with_output().unwrap();
    assert!(losses(&json(&out)).is_empty());
    assert_nothing_left(&id);
}

#[test]
fn a_dead_node_named_like_a_live_agent_kills_nobody() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 30.0);
    let id = run_id("impostor");
    let run = spawn_on(&["run", "--json", "--mode", "realtime", "--realtime-factor", "10", "--run-id", &id], &scn);
    wait_claimed(&id);
    std::thread::sleep(Duration::from_millis(800));
    // A process of the user makes a node named like agent 3's and dies (SIGKILL) with it.
    let out = intruder(&id, 3, &["--misbehave", "die-after-node"]).wait_with_output().unwrap();
    assert_eq!(out.status.code(), None, "it died by its signal");
    let out = run.wait_with_output().unwrap();
    let v = json(&out);
    assert!(losses(&v).is_empty(), "a healthy agent was declared lost: {}", v["faults"]);
    assert_eq!(v["ticks"], 300);
    assert_nothing_left(&id);
}

#[test]
fn a_hello_without_the_runs_secret_is_refused_and_counted() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 3.0);
    let id = run_id("squat-ext");
    let wrong = dir.path().join("wrong-secret");
    std::fs::write(&wrong, "0123456789abcdef0123456789abcdef\n").unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&wrong, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    let host = spawn_on(&["host", "--agents", "external", "--json", "--ready-timeout-s", "10", "--run-id", &id], &scn);
    wait_claimed(&id);
    // It says hello for UAV 3 before the agent of UAV 3, with a secret that is not the run's:
    // refused without a verdict (it cannot change what the run's agents read), it gives up and
    // frees the ports.
    let squatter = intruder(&id, 3, &["--secret-file", wrong.to_str().unwrap(), "--open-timeout-s", "2"]);
    let o = squatter.wait_with_output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("no verdict") && e.contains("check the secret"), "{e}");
    let agents: Vec<Child> = (0..10).map(|a| intruder(&id, a, &[])).collect();
    let out = host.wait_with_output().unwrap();
    let v = json(&out);
    assert!(matches!(out.status.code(), Some(0 | 1)), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(v["faults"]["rejected"], serde_json::json!({"wrong-secret": 1}), "{}", v["faults"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("refused a hello of agent 3 for UAV 3 (incarnation 0): wrong-secret"), "{err}");
    for c in agents {
        assert!(c.wait_with_output().unwrap().status.success());
    }
    assert_nothing_left(&id);
}

#[test]
fn a_restart_that_finds_its_ports_taken_says_so_and_is_retried() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 30.0);
    let id = run_id("squat-rst");
    let args = ["run", "--json", "--mode", "realtime", "--realtime-factor", "10", "--kill", "3@15", "--restart"];
    let more = ["on-failure", "--max-restarts", "2", "--restart-backoff-ms", "200", "--run-id", &id];
    let run = spawn_on(&[&args[..], &more[..]].concat(), &scn);
    wait_claimed(&id);
    // Once agent 3 has its ports (its process is up and the run flies), the squatter waits for
    // them to be free (after the kill at 1.5 s of wall time), and takes them.
    let t0 = Instant::now();
    while children_of(run.id()).len() < 10 {
        assert!(t0.elapsed() < Duration::from_secs(20));
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(500));
    let mut squatter = intruder(&id, 3, &["--misbehave", "squat", "--open-timeout-s", "60"]);
    let out = run.wait_with_output().unwrap();
    let _ = squatter.kill();
    let _ = squatter.wait();
    let v = json(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    let l = losses(&v);
    assert_eq!(l[0], (3, "exit".to_string()), "{}", v["faults"]);
    // Both restarts found the ports taken, said so, and the second left UAV 3 lost.
    assert_eq!(l[1..], [(3, "ports-taken".to_string()), (3, "ports-taken".to_string())], "{}", v["faults"]);
    assert_eq!(err.matches("found its ports held by another process").count(), 2, "{err}");
    assert!(err.contains("restart retried in") && err.contains("no restart left"), "{err}");
    assert_eq!(v["faults"]["outcomes"][0]["state"], "lost");
    assert_nothing_left(&id);
}

#[test]
fn the_soak_with_an_intruder_finds_nothing_broken() {
    let _g = serial();
    let out =
        columba().args(["bench", "soak", "--runs", "4", "--t-max", "8", "--intruder", "--json"]).output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let r = json(&out);
    for k in ["hangs", "orphan_processes", "leaked_files", "trajectories_changed"] {
        assert_eq!(r[k], 0, "{k}: {r}");
    }
    assert_eq!(r["completed"], 4);
    assert_eq!(r["injected_kills"], r["detected_kills"], "{r}");
    assert_eq!(r["trajectories_compared"], 2, "{r}");
    let i = &r["intruder"];
    for k in ["passes", "ports_refused", "notifies", "gate_wakes"] {
        assert!(i[k].as_u64().unwrap() > 0, "the intruder did nothing of {k}: {i}");
    }
}
