//! End-to-end tests of the distributed runtime: a real host, real agent processes, real shared
//! memory. Each test uses its own run id (its own iceoryx2 prefix and root) and checks that no
//! file and no process of the run survives it.
mod common;
use common::*;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

#[test]
fn lockstep_run_of_paper_matches_sim_bit_for_bit_and_leaves_nothing() {
    let _g = serial();
    let id = run_id("paper");
    let out = columba().args(["run", "--scenario", "paper", "--json", "--run-id", &id]).output().unwrap();
    let v = json(&out);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(v["arrived"], true);
    assert_eq!(v["clean"], true);
    assert_eq!(v["mode"], "lockstep");
    assert_eq!(v["transport"], "iceoryx2");
    assert_eq!(v["agents"].as_array().unwrap().len(), 10, "one agent process per UAV");
    let sim = json(&columba().args(["sim", "--scenario", "paper", "--json"]).output().unwrap());
    assert_eq!(v["trajectory_hash"], sim["trajectory_hash"]);
    assert_eq!(v["ticks"], sim["ticks"]);
    for leg in ["downlink", "compute", "uplink", "round_trip", "tick"] {
        let p = &v["latency"][leg];
        for k in ["p50_us", "p99_us", "p999_us", "max_us"] {
            assert!(p[k].as_f64().unwrap() > 0.0, "{leg}.{k}");
        }
    }
    // The host's phases cover its tick loop: their sum over the ticks is the loop's time
    // (ticks / ticks_per_s, no warm-up in `columba run`), give or take the loop's own test.
    let h = &v["host_phases"];
    assert_eq!(h["ticks"], v["ticks"]);
    let phase = |k: &str| h[k].as_f64().unwrap_or_else(|| panic!("host_phases.{k}: {h}"));
    for k in ["prepare_us", "apply_us"] {
        assert!(phase(k) >= 0.0, "{k}: {h}");
    }
    for k in ["publish_us", "wait_us", "step_us"] {
        assert!(phase(k) > 0.0, "{k}: {h}");
    }
    let sum_us: f64 = ["prepare_us", "publish_us", "wait_us", "apply_us", "step_us"].iter().map(|&k| phase(k)).sum();
    let ticks = v["ticks"].as_f64().unwrap();
    let loop_us = ticks / v["ticks_per_s"].as_f64().unwrap() * 1e6;
    let covered = sum_us * ticks / loop_us;
    assert!((0.98..=1.0 + 1e-6).contains(&covered), "phases cover {covered} of the loop: {h}");
    let pids: Vec<u64> = v["agents"].as_array().unwrap().iter().map(|a| a["pid"].as_u64().unwrap()).collect();
    assert_eq!(pids.iter().collect::<std::collections::BTreeSet<_>>().len(), 10, "distinct processes");
    assert_clean_exit(&v, &id);
}

/// The safety rule's climbs and descents go through the host's validation: a lockstep run of a
/// head-on pair that only its vertical resolution separates flies as `columba sim` does, with no
/// command rejected.
#[test]
fn lockstep_run_of_a_safety_climb_matches_sim_with_no_command_rejected() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = dir.path().join("head-on.toml");
    std::fs::write(&scn, head_on_pair()).unwrap();
    let id = run_id("head-on");
    let out = columba().args(["run", "--json", "--run-id", &id, "--scenario"]).arg(&scn).output().unwrap();
    let v = json(&out);
    assert_eq!(v["mode"], "lockstep");
    assert_eq!(v["faults"]["rejected"], serde_json::json!({}), "{}", v["faults"]);
    assert!(v["safety_overrides"].as_u64().unwrap() > 0, "{v}");
    assert_eq!(v["collisions"], 0);
    assert_eq!(v["trajectory_hash"], sim_hash(&scn));
    assert_clean_exit(&v, &id);
}

#[test]
fn every_wait_strategy_gives_the_same_trajectory_in_lockstep() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 15.0);
    let expect = sim_hash(&scn);
    // Blocking and hybrid waits over the futex tick gate and over the iceoryx2 event services.
    let cases = [("block", "1", "gate"), ("block", "3", "events"), ("spin", "5", "gate"), ("hybrid", "2", "gate")];
    for (wait, k, wake) in cases.into_iter().chain([("hybrid", "1", "events")]) {
        let id = run_id(&format!("w-{wait}-{wake}"));
        let out = columba()
            .args(["run", "--json", "--wait", wait, "--wake", wake, "--uavs-per-agent", k, "--run-id", &id])
            .arg("--scenario")
            .arg(&scn)
            .output()
            .unwrap();
        let v = json(&out);
        assert_eq!(v["wait"], wait);
        // Spinning wakes nobody; the JSON still says which mechanism the run had.
        assert_eq!(v["wake"], wake, "wait {wait}");
        assert_eq!(v["trajectory_hash"].as_str().unwrap(), expect, "wait {wait}, wake {wake}");
        assert_eq!(v["ticks"], 150);
        let n_agents = 10usize.div_ceil(k.parse().unwrap());
        assert_eq!(v["agents"].as_array().unwrap().len(), n_agents);
        // 15 s is too short to arrive: the run completes with exit code 1.
        assert_eq!(out.status.code(), Some(1));
        assert_clean_exit(&v, &id);
    }
}

#[test]
fn answers_collected_while_agents_compute_keep_the_trajectory() {
    // 40 agents of one UAV: the tick gate wakes the host at 32, 16 and 0 answers still to come
    // (every 16), and it looks at the answered bits every 8 views while publishing, so most
    // commands are collected before the tick's last answer: the trajectory must not notice.
    // Without --placement (auto), 40 agents of one UAV are spread as with --placement spread.
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/swarm30.toml")).unwrap();
    let scn = dir.path().join("swarm40.toml");
    let text = edit(&edit(&text, "t_max = 300.0", "t_max = 8.0"), "count = 27,", "count = 37,");
    std::fs::write(&scn, text).unwrap();
    let sim = json(&columba().args(["sim", "--json", "--scenario"]).arg(&scn).output().unwrap());
    let mut spread_as = String::new();
    for placement in ["none", "spread", "auto"] {
        let id = run_id(&format!("early-{placement}"));
        let mut cmd = columba();
        cmd.args(["run", "--json", "--run-id", &id, "--scenario"]).arg(&scn);
        if placement != "auto" {
            cmd.args(["--placement", placement]);
        }
        let out = cmd.output().unwrap();
        let v = json(&out);
        match placement {
            "none" => assert_eq!(v["placement"], "none"),
            // `spread` on one core pins nothing and says none.
            "spread" => spread_as = v["placement"].as_str().unwrap().to_string(),
            _ => assert_eq!(v["placement"].as_str().unwrap(), spread_as, "auto spreads 40 agents"),
        }
        assert_eq!(v["agents"].as_array().unwrap().len(), 40);
        assert_eq!(v["wake"], "gate");
        assert_eq!(v["trajectory_hash"], sim["trajectory_hash"], "placement {placement}");
        assert_eq!(v["ticks"], sim["ticks"]);
        let last = v["host_phases"]["last_batch"].as_f64().unwrap();
        assert!((0.0..=40.0).contains(&last), "{last}");
        assert_clean_exit(&v, &id);
    }
}

#[test]
fn spread_placement_pins_host_and_agents_and_keeps_the_trajectory() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 10.0);
    let expect = sim_hash(&scn);
    let id = run_id("place");
    // One host thread: the plan of `placement::spread` (a sharded host plans its own, tested in
    // shard_e2e.rs).
    let out = columba()
        .args(["run", "--json", "--placement", "spread", "--host-threads", "1", "--run-id", &id])
        .arg("--scenario")
        .arg(&scn)
        .output()
        .unwrap();
    let v = json(&out);
    assert_eq!(v["trajectory_hash"].as_str().unwrap(), expect);
    assert_clean_exit(&v, &id);
    // The cores this test may use (CI and this machine: 2), read from the kernel as the host does.
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let allowed = status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:")).unwrap().trim().to_string();
    let cpus: Vec<u64> = allowed
        .split(',')
        .flat_map(|r| {
            let (a, b) = r.split_once('-').unwrap_or((r, r));
            a.parse::<u64>().unwrap()..=b.parse::<u64>().unwrap()
        })
        .collect();
    let agents = v["agents"].as_array().unwrap();
    let agent_cpus: Vec<Vec<u64>> =
        agents.iter().map(|a| a["cpus"].as_array().unwrap().iter().map(|c| c.as_u64().unwrap()).collect()).collect();
    if cpus.len() < 2 {
        assert_eq!(v["placement"], "none");
        return;
    }
    assert_eq!(v["placement"], "spread");
    // As planned for these cores, read back from the kernel: the host's core takes the last block.
    let cores: Vec<usize> = cpus.iter().map(|&c| c as usize).collect();
    let plan = columba_host::placement::spread(&cores, agents.len());
    assert_eq!(v["host_cpu"].as_u64(), plan.host_cpu.map(|c| c as u64));
    let want: Vec<Vec<u64>> = plan.agent_cpu.iter().map(|&c| vec![c as u64]).collect();
    assert_eq!(agent_cpus, want);
    if cores.len() == 2 {
        // This machine and CI: 7 agents on the other core, then 3 on the host's.
        assert_eq!(agent_cpus.iter().filter(|c| c[0] == cpus[0]).count(), 3, "{agent_cpus:?}");
        assert!(agent_cpus[7..].iter().all(|c| c[0] == cpus[0]), "{agent_cpus:?}");
    }
    // Without --placement (auto) 10 agents are not pinned: agents may use every allowed core.
    let id = run_id("noplace");
    let out = columba().args(["run", "--json", "--run-id", &id]).arg("--scenario").arg(&scn).output().unwrap();
    let v = json(&out);
    assert_eq!(v["placement"], "none");
    assert_eq!(v["trajectory_hash"].as_str().unwrap(), expect);
    assert_clean_exit(&v, &id);
    for a in v["agents"].as_array().unwrap() {
        assert_eq!(a["cpus"].as_array().unwrap().len(), cpus.len());
    }
}

#[test]
fn realtime_run_ticks_at_wall_rate_and_reports_command_age() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 6.0);
    let id = run_id("realtime");
    let t0 = Instant::now();
    let out = columba()
        .args(["run", "--json", "--mode", "realtime", "--realtime-factor", "10", "--run-id", &id, "--scenario"])
        .arg(&scn)
        .output()
        .unwrap();
    let wall = t0.elapsed();
    let v = json(&out);
    assert_eq!(v["mode"], "realtime");
    assert_eq!(v["ticks"], 60);
    // 60 ticks at 10 ms each: at least 0.6 s of wall time.
    assert!(wall >= Duration::from_millis(600), "{wall:?}");
    let rt = &v["realtime"];
    assert!(rt["command_age_mean_ticks"].as_f64().unwrap() >= 0.0);
    assert!(rt["deadline_misses"].as_u64().is_some());
    assert_clean_exit(&v, &id);
}

#[test]
fn two_runs_at_once_both_complete_correctly() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 20.0);
    let expect = sim_hash(&scn);
    let spawn = |id: &str| -> Child {
        columba()
            .args(["run", "--json", "--run-id", id, "--scenario"])
            .arg(&scn)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (ia, ib) = (run_id("twin-a"), run_id("twin-b"));
    let (a, b) = (spawn(&ia), spawn(&ib));
    for (c, id) in [(a, ia), (b, ib)] {
        let out = c.wait_with_output().unwrap();
        let v = json(&out);
        assert_eq!(v["trajectory_hash"].as_str().unwrap(), expect);
        assert_eq!(v["run_id"].as_str().unwrap(), id);
        assert_clean_exit(&v, &id);
    }
}

#[test]
fn external_agents_started_by_hand_fly_the_run() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 10.0);
    let expect = sim_hash(&scn);
    // inproc agents are threads of the host: they cannot be started by hand.
    for transport in ["iceoryx2", "uds"] {
        let id = run_id(&format!("ext-{transport}"));
        let host = columba()
            .args(["host", "--agents", "external", "--json", "--transport", transport, "--run-id", &id])
            .args(["--ready-timeout-s", "30", "--scenario"])
            .arg(&scn)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let agents: Vec<Child> = (0..10)
            .map(|i| {
                columba()
                    .args(["agent", "--transport", transport, "--run", &id, "--uav", &i.to_string()])
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap()
            })
            .collect();
        let out = host.wait_with_output().unwrap();
        let v = json(&out);
        assert_eq!(v["trajectory_hash"].as_str().unwrap(), expect, "{transport}");
        let wake = if transport == "iceoryx2" { "events" } else { "socket" };
        assert_eq!(v["wake"], wake, "agents started by hand are never woken through the tick gate");
        for mut a in agents {
            let st = a.wait().unwrap();
            assert_eq!(st.code(), Some(0), "an external agent exits 0 when the host says stop ({transport})");
        }
        assert_nothing_left(&id);
    }
}

#[test]
fn ctrl_c_stops_the_run_and_leaves_nothing() {
    let _g = serial();
    let id = run_id("sigint");
    let child = columba()
        .args(["run", "--json", "--mode", "realtime", "--run-id", &id])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json(&out);
    assert_eq!(v["interrupted"], true);
    assert_clean_exit(&v, &id);
}

#[test]
fn every_transport_and_wait_strategy_flies_the_same_trajectory() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 12.0);
    let expect = sim_hash(&scn);
    for transport in ["iceoryx2", "uds", "inproc"] {
        for wait in ["block", "spin", "hybrid"] {
            let id = run_id(&format!("{}-{wait}", &transport[..3]));
            let out = columba()
                .args(["run", "--json", "--transport", transport, "--wait", wait, "--run-id", &id, "--scenario"])
                .arg(&scn)
                .output()
                .unwrap();
            let v = json(&out);
            assert_eq!(v["transport"], transport);
            assert_eq!(v["trajectory_hash"].as_str().unwrap(), expect, "{transport}/{wait}");
            assert_eq!(v["agents"].as_array().unwrap().len(), 10);
            assert!(v["latency"]["round_trip"]["p50_us"].as_f64().unwrap() > 0.0);
            assert_clean_exit(&v, &id);
        }
    }
}

#[test]
fn realtime_and_packed_agents_work_over_every_transport() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 4.0);
    for transport in ["uds", "inproc"] {
        let id = run_id(&format!("rt-{transport}"));
        let out = columba()
            .args(["run", "--json", "--transport", transport, "--mode", "realtime", "--realtime-factor", "10"])
            .args(["--uavs-per-agent", "3", "--run-id", &id, "--scenario"])
            .arg(&scn)
            .output()
            .unwrap();
        let v = json(&out);
        assert_eq!(v["ticks"], 40, "{transport}");
        assert_eq!(v["agents"].as_array().unwrap().len(), 4);
        assert!(v["realtime"]["command_age_mean_ticks"].as_f64().is_some());
        assert_clean_exit(&v, &id);
    }
}
