//! The Zenoh transport end to end, over loopback TCP: lockstep runs give `columba sim`'s
//! trajectory (one UAV per agent, and packed agents on several threads); an agent started by
//! hand that is SIGKILLed is lost by its liveliness token and rejoins as its next incarnation;
//! agents see their host SIGKILLed and exit within a second. Mixed runs (shared-memory agents
//! and Zenoh agents in one run, `--remote-agents`) give the same trajectory, and their remote
//! agents are supervised as in a Zenoh run. Each test listens on a port of its own and leaves no
//! process and no file behind.
mod common;
use common::*;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// A TCP port free on loopback now (the host binds it a moment later).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn endpoint() -> String {
    format!("tcp/127.0.0.1:{}", free_port())
}

/// `columba agent --transport zenoh` of UAV `uav` of run `id`, started by hand.
fn agent(ep: &str, id: &str, uav: usize, extra: &[&str]) -> Child {
    columba()
        .args(["agent", "--transport", "zenoh", "--connect", ep, "--run", id, "--uav", &uav.to_string()])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Agents by hand, the first of them agent `first`: each exits successfully within 5 s.
fn assert_agents_exit_ok(agents: &mut [Child], first: usize) {
    for (u, a) in agents.iter_mut().enumerate() {
        let s = wait_exit(a, Duration::from_secs(5)).unwrap_or_else(|| panic!("agent {} still running", u + first));
        assert!(s.success(), "agent {}: {s}", u + first);
    }
}

fn wait_exit(c: &mut Child, within: Duration) -> Option<std::process::ExitStatus> {
    let t0 = Instant::now();
    while t0.elapsed() < within {
        if let Some(s) = c.try_wait().unwrap() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

#[test]
fn lockstep_over_zenoh_matches_sim_one_uav_per_agent_and_packed() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let paper = short_paper(dir.path(), 40.0);
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/swarm-200.toml")).unwrap();
    let swarm = dir.path().join("swarm-200-short.toml");
    std::fs::write(&swarm, edit(&text, "t_max = 300.0", "t_max = 10.0")).unwrap();
    for (scn, k, threads) in [(&paper, "1", "1"), (&swarm, "50", "2")] {
        let id = run_id(&format!("zl{k}"));
        let ep = endpoint();
        let out = columba()
            .args(["run", "--transport", "zenoh", "--listen", &ep, "--uavs-per-agent", k, "--agent-threads", threads])
            .args(["--json", "--run-id", &id, "--scenario"])
            .arg(scn)
            .output()
            .unwrap();
        let v = json(&out);
        let what = format!("{k} per agent, {threads} threads");
        assert_eq!(v["transport"], "zenoh", "{what}");
        assert_eq!(v["wake"], "zenoh", "{what}");
        assert_eq!(v["trajectory_hash"].as_str().unwrap(), sim_hash(scn), "{what}: lockstep over Zenoh = sim");
        assert!(v["faults"]["losses"].as_array().unwrap().is_empty(), "{what}: {}", v["faults"]);
        assert!(v["agents"].as_array().unwrap().iter().all(|a| a["exit"] == "exit 0"), "{what}: {}", v["agents"]);
        assert_clean_exit(&v, &id);
    }
}

#[test]
fn a_remote_agent_killed_is_lost_by_liveliness_and_rejoins_as_its_next_incarnation() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 30.0);
    let id = run_id("zlive");
    let ep = endpoint();
    // Lockstep with a deadline far away: only the token can tell the host the agent is gone.
    let host = spawn_on(
        &["host", "--agents", "external", "--transport", "zenoh", "--listen", &ep, "--run-id", &id, "--json"]
            .iter()
            .chain(&["--tick-timeout-ms", "60000"])
            .copied()
            .collect::<Vec<_>>(),
        &scn,
    );
    wait_claimed(&id);
    // Agents 4 and 7 answer the first tick and then hang, holding the swarm at tick 1.
    let hang: &[&str] = &["--misbehave", "hang-after-first-tick"];
    let mut agents: Vec<Child> =
        (0..10).map(|u| agent(&ep, &id, u, if u == 4 || u == 7 { hang } else { &[] })).collect();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(agents[4].try_wait().unwrap().is_none(), "agent 4 hangs, alive");
    agents[4].kill().unwrap();
    agents[4].wait().unwrap();
    // Its supervisor starts it again as the next incarnation, while agent 7 still holds the tick.
    agents[4] = agent(&ep, &id, 4, &["--incarnation", "1"]);
    std::thread::sleep(Duration::from_millis(2000));
    let mut seventh = agents.remove(7);
    seventh.kill().unwrap();
    seventh.wait().unwrap();
    let out = host.wait_with_output().unwrap();
    let v = json(&out);
    // Agent 4's token went away, or its next incarnation's hello came first; agent 7 (not
    // restarted) only its token could tell.
    let l = losses(&v);
    assert_eq!(l.len(), 2, "{}", v["faults"]);
    assert!(l[0].0 == 4 && ["liveliness", "replaced"].contains(&l[0].1.as_str()), "{}", v["faults"]);
    assert_eq!(l[1], (7, "liveliness".to_string()), "{}", v["faults"]);
    let r = &v["faults"]["restarts"];
    assert_eq!(r.as_array().unwrap().len(), 1, "{}", v["faults"]);
    assert_eq!((r[0]["agent"].as_u64(), r[0]["incarnation"].as_u64()), (Some(4), Some(1)));
    assert_agents_exit_ok(&mut agents, 0);
    assert_nothing_left(&id);
}

#[test]
fn remote_agents_exit_within_a_second_of_their_host_being_killed() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 100.0);
    let id = run_id("zhost");
    let ep = endpoint();
    let mut host = spawn_on(
        &[
            "host",
            "--agents",
            "external",
            "--transport",
            "zenoh",
            "--listen",
            &ep,
            "--run-id",
            &id,
            "--mode",
            "realtime",
        ],
        &scn,
    );
    wait_claimed(&id);
    let mut agents: Vec<Child> = (0..10).map(|u| agent(&ep, &id, u, &[])).collect();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(agents.iter_mut().all(|a| a.try_wait().unwrap().is_none()), "the agents fly");
    host.kill().unwrap();
    host.wait().unwrap();
    let t0 = Instant::now();
    for (u, a) in agents.iter_mut().enumerate() {
        let s = wait_exit(a, Duration::from_secs(1).saturating_sub(t0.elapsed()))
            .unwrap_or_else(|| panic!("agent {u} still running a second after its host was killed"));
        assert!(!s.success(), "agent {u} exits with a failure: its host is gone");
    }
    // The killed host could not remove its root: the test does.
    std::fs::remove_dir_all(format!("/dev/shm/cb-{id}")).unwrap();
    assert_nothing_left(&id);
}

/// The transports of a run's agents, in agent order, and whether each has latency figures.
fn agent_transports(v: &serde_json::Value) -> Vec<(String, bool)> {
    v["agents"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| {
            let l = &a["latency"];
            let measured = l["compute"]["count"].as_u64() > Some(0) && l["round_trip"]["p50_us"].as_f64() > Some(0.0);
            (a["transport"].as_str().unwrap().to_string(), measured)
        })
        .collect()
}

#[test]
fn a_mixed_run_of_shared_memory_and_zenoh_agents_matches_sim() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 40.0);
    let expected: Vec<(String, bool)> =
        (0..10).map(|a| (if a < 5 { "iceoryx2" } else { "zenoh" }.to_string(), true)).collect();
    // The host spawns all ten, 5-9 over its Zenoh endpoint; woken by the tick gate.
    let id = run_id("zmix");
    let ep = endpoint();
    let out = columba()
        .args(["run", "--remote-agents", "5-9", "--spawn-remote", "--listen", &ep, "--json", "--run-id", &id])
        .arg("--scenario")
        .arg(&scn)
        .output()
        .unwrap();
    let v = json(&out);
    assert_eq!((v["transport"].as_str(), v["wake"].as_str()), (Some("iceoryx2+zenoh"), Some("gate+zenoh")));
    assert_eq!(v["trajectory_hash"].as_str().unwrap(), sim_hash(&scn), "mixed lockstep = sim");
    assert_eq!(agent_transports(&v), expected, "{}", v["agents"]);
    assert!(v["faults"]["losses"].as_array().unwrap().is_empty(), "{}", v["faults"]);
    assert!(v["agents"].as_array().unwrap().iter().all(|a| a["exit"] == "exit 0"), "{}", v["agents"]);
    assert_clean_exit(&v, &id);

    // Agents 5-9 started by hand (as on other machines), the host's woken by iceoryx2 events.
    let id = run_id("zmixh");
    let ep = endpoint();
    let host = spawn_on(
        &["host", "--remote-agents", "5-9", "--listen", &ep, "--wake", "events", "--json", "--run-id", &id],
        &scn,
    );
    wait_claimed(&id);
    let mut remote: Vec<Child> = (5..10).map(|u| agent(&ep, &id, u, &[])).collect();
    let v = json(&host.wait_with_output().unwrap());
    assert_eq!(v["wake"].as_str(), Some("events+zenoh"));
    assert_eq!(v["trajectory_hash"].as_str().unwrap(), sim_hash(&scn), "mixed lockstep, agents by hand = sim");
    assert_eq!(agent_transports(&v), expected, "{}", v["agents"]);
    for a in &v["agents"].as_array().unwrap()[5..] {
        assert_eq!((a["exit"].as_str(), a["pid"].is_null()), (Some("external"), true), "{a}");
    }
    assert_agents_exit_ok(&mut remote, 5);
    assert_nothing_left(&id);
}

#[test]
fn a_remote_agent_of_a_mixed_run_is_lost_by_liveliness_and_rejoins_while_the_local_ones_fly_on() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 30.0);
    let id = run_id("zmixl");
    let ep = endpoint();
    // Realtime: the run goes on while remote agent 7 is gone; a deadline of two periods would
    // lose it too, so the token must be seen first (it is, well within a second).
    let host = spawn_on(
        &["host", "--remote-agents", "6-9", "--listen", &ep, "--run-id", &id, "--json", "--mode", "realtime"]
            .iter()
            .chain(&["--realtime-factor", "4"])
            .copied()
            .collect::<Vec<_>>(),
        &scn,
    );
    wait_claimed(&id);
    let mut remote: Vec<Child> = (6..10).map(|u| agent(&ep, &id, u, &[])).collect();
    std::thread::sleep(Duration::from_millis(2500));
    remote[1].kill().unwrap();
    remote[1].wait().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    // Its supervisor starts it again as the next incarnation.
    remote[1] = agent(&ep, &id, 7, &["--incarnation", "1"]);
    let v = json(&host.wait_with_output().unwrap());
    let l = losses(&v);
    assert_eq!(l.len(), 1, "{}", v["faults"]);
    assert_eq!(l[0].0, 7, "{}", v["faults"]);
    assert!(["liveliness", "deadline"].contains(&l[0].1.as_str()), "{}", v["faults"]);
    let r = &v["faults"]["restarts"];
    assert_eq!(r.as_array().unwrap().len(), 1, "{}", v["faults"]);
    assert_eq!((r[0]["agent"].as_u64(), r[0]["incarnation"].as_u64()), (Some(7), Some(1)));
    let a = &v["agents"].as_array().unwrap();
    assert!(a[..6].iter().all(|a| a["transport"] == "iceoryx2" && a["exit"] == "exit 0"), "{}", v["agents"]);
    assert!(a[6..].iter().all(|a| a["transport"] == "zenoh"), "{}", v["agents"]);
    assert_agents_exit_ok(&mut remote, 6);
    assert_nothing_left(&id);
}
