//! Fault injection end to end, over every transport: agents killed, hung, lying; the host must
//! detect, report and survive every fault, exit with code 1, and leave no process or file behind.
//!
//! The same test runs over each transport where the fault can exist (`iceoryx2::…`, `uds::…`,
//! `inproc::…`). iceoryx2 and uds agents are processes: every fault applies. inproc agents are
//! threads of the host, so:
//! - a kill (`--kill`, `--chaos`, a lost agent) is the host throwing the thread's kill switch:
//!   the thread ends at its next poll and is lost by `thread-exit` (a thread cannot be SIGKILLed
//!   without taking the host with it);
//! - `kill -9` of an agent by hand does not exist (there is no agent pid: it is the host's);
//! - external agents do not exist (a thread of the host cannot be started from another
//!   terminal), so neither do a dead external agent nor agents orphaned by a dead host;
//! - `ignore-sigterm` means ignoring the host's stop (no signal reaches a thread); the host ends
//!   the thread with its kill switch instead of SIGKILL.
//!
//! Every misbehaviour of the agent loop (hang, late, NaN, out of limits, wrong tick, commanding
//! another UAV, crash at start) applies to all three.
mod common;
use common::*;
use std::process::Stdio;
use std::time::{Duration, Instant};

/// A run id for a test of transport `t` (tagged by its first letter).
fn tid(t: &str, name: &str) -> String {
    run_id(&format!("{}-{name}", &t[..1]))
}

/// The loss paths by which a killed (or crashed) agent may be detected.
fn exit_paths(t: &str) -> &'static [&'static str] {
    match t {
        "iceoryx2" => &["exit", "node-dead"],
        "uds" => &["exit", "disconnected"],
        _ => &["thread-exit"],
    }
}

/// Runs `columba run` over `t` on a short paper with extra arguments; returns (exit code, JSON).
fn run_with(t: &str, id: &str, t_max: f64, args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), t_max);
    let out = columba()
        .args(["run", "--json", "--transport", t, "--run-id", id, "--tick-timeout-ms", "400", "--scenario"])
        .arg(&scn)
        .args(args)
        .output()
        .unwrap();
    (out.status.code(), json(&out))
}

fn agent(v: &serde_json::Value, a: u64) -> serde_json::Value {
    v["agents"].as_array().unwrap().iter().find(|x| x["agent"] == a).unwrap().clone()
}

fn kill_3_at_20_on_paper_is_detected_and_the_other_nine_arrive(t: &str) {
    let id = tid(t, "kill3");
    let out = columba().args(["run", "--json", "--transport", t, "--kill", "3@20", "--run-id", &id]).output().unwrap();
    let v = json(&out);
    assert_eq!(out.status.code(), Some(1), "a run with a fault exits 1");
    let l = &v["faults"]["losses"][0];
    assert_eq!(l["uav"], 3);
    assert!((l["t_s"].as_f64().unwrap() - 20.0).abs() < 0.11);
    assert!(exit_paths(t).contains(&l["path"].as_str().unwrap()), "{l}");
    assert_eq!(l["injected"], true);
    assert!(l["detection_ms"].as_f64().unwrap() < 1000.0);
    assert_eq!(v["faults"]["injected_kills"], 1);
    assert_eq!(v["arrived"], true, "every UAV but the lost one arrives");
    assert!(v["arrived_count"].as_u64().unwrap() >= 9);
    assert_eq!(v["faults"]["outcomes"][0]["state"], "lost");
    assert_clean_exit(&v, &id);
}

/// Processes only: the agent of a UAV has a pid of its own to kill.
/// The process of run `id` whose command line has `flag value`, once it appears.
fn wait_for_process(id: &str, flag: &str, value: &str, within: Duration) -> u32 {
    let until = Instant::now() + within;
    loop {
        let found =
            processes_of(id).into_iter().find(|&p| cmdline(p).windows(2).any(|w| w[0] == flag && w[1] == value));
        if let Some(p) = found {
            return p;
        }
        assert!(Instant::now() < until, "no process with {flag} {value} appeared");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn kill_9_by_hand_is_handled_like_an_injected_kill(t: &str) {
    let id = tid(t, "byhand");
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 6.0);
    // Realtime ×2: a deadline of 100 ms of wall time, which a busy machine rarely misses.
    let child = columba()
        .args(["run", "--json", "--transport", t, "--mode", "realtime", "--realtime-factor", "2", "--run-id", &id])
        .arg("--scenario")
        .arg(&scn)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Find the agent of UAV 5 by its command line and kill it.
    let victim = wait_for_process(&id, "--uavs", "5-5", Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(300));
    unsafe { libc::kill(victim as i32, libc::SIGKILL) };
    let out = child.wait_with_output().unwrap();
    let v = json(&out);
    assert_eq!(out.status.code(), Some(1));
    // (Other agents may miss a realtime deadline on a busy machine: look for UAV 5's loss.)
    let l = v["faults"]["losses"].as_array().unwrap().iter().find(|l| l["uav"] == 5).cloned();
    let l = l.unwrap_or_else(|| panic!("UAV 5 not lost: {}", v["faults"]));
    assert_eq!(l["injected"], false);
    assert!(exit_paths(t).contains(&l["path"].as_str().unwrap()), "{l}");
    assert!(l["detection_ms"].as_f64().unwrap() < 1000.0);
    assert_clean_exit(&v, &id);
}

fn a_restarted_agent_gets_a_new_incarnation_and_flies_on(t: &str) {
    let id = tid(t, "restart");
    // Realtime, so that wall time passes for the restart while the world flies on.
    let (code, v) = run_with(
        t,
        &id,
        8.0,
        &["--mode", "realtime", "--realtime-factor", "4", "--kill", "2@2", "--restart", "on-failure"],
    );
    assert_eq!(code, Some(1));
    let r = &v["faults"]["restarts"][0];
    assert_eq!(r["agent"], 2, "{}", v["faults"]);
    assert_eq!(r["incarnation"], 1);
    assert!(r["t_s"].as_f64().unwrap() >= 2.0);
    assert_eq!(v["faults"]["outcomes"][0]["state"], "restarted");
    assert_eq!(v["faults"]["outcomes"][0]["final_incarnation"], 1);
    assert_eq!(agent(&v, 2)["incarnation"], 1);
    assert_clean_exit(&v, &id);
}

fn restarts_stop_at_the_maximum(t: &str) {
    let id = tid(t, "maxrst");
    let (code, v) =
        run_with(t, &id, 3.0, &["--misbehave", "4:crash-at-start", "--restart", "always", "--max-restarts", "2"]);
    assert_eq!(code, Some(1));
    // Incarnations 0, 1 and 2 all crash: three losses, two restarts, then it stays lost.
    let l = losses(&v);
    assert_eq!(l.len(), 3, "{}", v["faults"]);
    assert!(l.iter().all(|(u, p)| *u == 4 && exit_paths(t).contains(&p.as_str())), "{l:?}");
    assert_eq!(v["faults"]["outcomes"][0]["state"], "lost");
    assert_clean_exit(&v, &id);
}

fn chaos_kills_are_seeded_and_every_one_is_detected(t: &str) {
    let mut seen = vec![];
    for k in 0..2 {
        let id = tid(t, &format!("chaos{k}"));
        let (code, v) = run_with(t, &id, 10.0, &["--chaos", "rate=0.4,seed=5,max=3", "--restart", "on-failure"]);
        assert_eq!(code, Some(1));
        let injected = v["faults"]["injected_kills"].as_u64().unwrap();
        assert!(injected >= 1);
        let detected = v["faults"]["losses"].as_array().unwrap().iter().filter(|l| l["injected"] == true).count();
        assert_eq!(detected as u64, injected, "every injected kill detected: {}", v["faults"]);
        seen.push(
            v["faults"]["losses"]
                .as_array()
                .unwrap()
                .iter()
                .map(|l| (l["uav"].clone(), l["t_s"].clone()))
                .collect::<Vec<_>>(),
        );
        assert_clean_exit(&v, &id);
    }
    assert_eq!(seen[0], seen[1], "the same chaos seed kills the same agents at the same times");
}

/// A misbehaving agent 6 on a short paper over `t`; returns the JSON.
fn misbehaving(t: &str, kind: &str, t_max: f64) -> serde_json::Value {
    let kind = if kind == "hang" { "hang-after-first-tick" } else { kind };
    let id = tid(t, &kind[..kind.len().min(8)]);
    let (code, v) = run_with(t, &id, t_max, &["--misbehave", &format!("6:{kind}")]);
    assert_eq!(code, Some(1), "{kind}: {}", v["faults"]);
    assert_clean_exit(&v, &id);
    v
}

fn crash_at_start_is_a_loss_by_exit_and_the_run_goes_on(t: &str) {
    let v = misbehaving(t, "crash-at-start", 3.0);
    let l = losses(&v);
    assert_eq!(l.len(), 1, "{l:?}");
    assert_eq!(l[0].0, 6);
    assert!(exit_paths(t).contains(&l[0].1.as_str()), "{l:?}");
    assert_eq!(v["ticks"], 30);
}

fn a_hung_agent_is_lost_by_deadline(t: &str) {
    let v = misbehaving(t, "hang", 3.0);
    assert_eq!(losses(&v), vec![(6, "deadline".to_string())]);
    let ms = v["faults"]["losses"][0]["detection_ms"].as_f64().unwrap();
    assert!(ms >= 300.0, "detected at the 400 ms tick deadline, not before: {ms}");
}

fn a_late_agent_is_lost_by_deadline_and_its_late_answers_rejected(t: &str) {
    let v = misbehaving(t, "late", 3.0);
    assert_eq!(losses(&v), vec![(6, "deadline".to_string())]);
}

fn nan_commands_are_rejected_and_make_the_agent_faulty(t: &str) {
    let v = misbehaving(t, "nan", 3.0);
    assert_eq!(losses(&v), vec![(6, "faulty".to_string())]);
    assert_eq!(v["faults"]["rejected"]["not-finite"], 3);
    let d = &v["faults"]["rejected_detail"];
    assert_eq!(d.as_array().unwrap().len(), 3, "{d}");
    assert_eq!(
        (d[0]["reason"].as_str(), d[0]["uav"].as_u64(), d[0]["field"].as_str()),
        (Some("not-finite"), Some(6), Some("v_c"))
    );
}

fn commands_outside_the_type_limits_are_rejected(t: &str) {
    let v = misbehaving(t, "out-of-limits", 3.0);
    assert_eq!(losses(&v), vec![(6, "faulty".to_string())]);
    assert_eq!(v["faults"]["rejected"]["out-of-limits"], 3);
    // Each rejection says which field failed, its value and the range it had to be in: the
    // agent asks for twice its type's top speed.
    let d = &v["faults"]["rejected_detail"];
    assert_eq!(d.as_array().unwrap().len(), 3, "{d}");
    for e in d.as_array().unwrap() {
        assert_eq!(
            (e["reason"].as_str(), e["uav"].as_u64(), e["agent"].as_u64()),
            (Some("out-of-limits"), Some(6), Some(6))
        );
        assert_eq!(e["field"].as_str(), Some("v_c"), "{e}");
        let (lo, hi) = (e["limit"][0].as_f64().unwrap(), e["limit"][1].as_f64().unwrap());
        assert!(0.0 < lo && lo < hi && (e["value"].as_f64().unwrap() - 2.0 * hi).abs() < 1e-9, "{e}");
    }
}

fn commands_for_the_wrong_tick_are_rejected(t: &str) {
    let v = misbehaving(t, "wrong-tick", 3.0);
    assert_eq!(losses(&v), vec![(6, "faulty".to_string())]);
    assert_eq!(v["faults"]["rejected"]["wrong-tick"], 3);
}

fn commanding_another_uav_changes_nothing_for_it(t: &str) {
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 3.0);
    let id = tid(t, "foreign");
    let out = columba()
        .args(["run", "--json", "--transport", t, "--run-id", &id, "--misbehave", "6:other-uav-service"])
        .arg("--scenario")
        .arg(&scn)
        .output()
        .unwrap();
    let v = json(&out);
    // UAV 7 flies exactly as without the intruder: the whole trajectory is unchanged.
    assert_eq!(v["trajectory_hash"].as_str().unwrap(), sim_hash(&scn), "{}", v["faults"]);
    assert!(v["faults"]["losses"].as_array().unwrap().is_empty());
    let refused = String::from_utf8_lossy(&out.stderr).contains("refused us");
    let rejected = v["faults"]["rejected"]["wrong-publisher"].as_u64().unwrap_or(0) > 0;
    if t == "iceoryx2" {
        assert!(refused || rejected, "the intruder was either refused by iceoryx2 or rejected by the host");
    } else {
        // A stream or channel belongs to one agent: the host knows who sent each command.
        assert!(rejected, "{}", v["faults"]);
    }
    assert_clean_exit(&v, &id);
}

fn an_agent_that_ignores_the_stop_is_killed_and_nothing_is_left(t: &str) {
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 2.0);
    let id = tid(t, "sigterm");
    let out = columba()
        .args(["run", "--json", "--transport", t, "--run-id", &id, "--misbehave", "6:ignore-sigterm"])
        .arg("--scenario")
        .arg(&scn)
        .output()
        .unwrap();
    let v = json(&out);
    let expect = if t == "inproc" { "thread killed" } else { "signal 9" };
    assert_eq!(agent(&v, 6)["exit"], expect, "escalated to a kill");
    assert_eq!(agent(&v, 5)["exit"], if t == "inproc" { "thread" } else { "exit 0" });
    assert_clean_exit(&v, &id);
}

fn sigterm_to_the_host_stops_the_run_with_130_and_leaves_nothing(t: &str) {
    let id = tid(t, "term");
    let child = columba()
        .args(["run", "--json", "--transport", t, "--mode", "realtime", "--run-id", &id])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json(&out);
    assert_eq!(v["interrupted"], true);
    assert_clean_exit(&v, &id);
}

fn killing_the_host_takes_every_agent_down_and_the_next_run_works(t: &str) {
    let id = tid(t, "hostkill");
    let mut child = columba()
        .args(["run", "--transport", t, "--mode", "realtime", "--run-id", &id])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let host = child.id();
    let agents: Vec<u32> = children_of(host);
    assert_eq!(agents.len(), if t == "inproc" { 0 } else { 10 }, "agents running before the kill");
    unsafe { libc::kill(host as i32, libc::SIGKILL) };
    child.wait().unwrap();
    let until = Instant::now() + Duration::from_secs(3);
    while agents.iter().any(|&p| alive(p as u64)) && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    for pid in &agents {
        assert!(!alive(*pid as u64), "agent {pid} outlived its host");
    }
    // The next run with the same id starts cleanly over the stale files of the dead one.
    let (code, v) = run_with(t, &id, 3.0, &[]);
    assert!(matches!(code, Some(0 | 1)), "{v}");
    assert_eq!(v["ticks"], 30);
    assert!(v["faults"]["losses"].as_array().unwrap().is_empty());
    assert_clean_exit(&v, &id);
}

/// Agents started by hand: iceoryx2 and uds.
fn external(t: &str, id: &str) -> Vec<std::process::Child> {
    (0..10)
        .map(|i| {
            columba()
                .args(["agent", "--transport", t, "--run", id, "--uav", &i.to_string()])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect()
}

fn an_external_agent_killed_is_lost_by_its_transport(t: &str) {
    let dir = tempfile::tempdir().unwrap();
    // Realtime at half the wall rate: the deadline (two 200 ms periods) is slower than the
    // transport's check (iceoryx2: a dead-node listing every 100 ms or more, on an idle-priority
    // thread, and the host's look every 100 ms).
    let scn = short_paper(dir.path(), 3.0);
    let id = tid(t, "extdead");
    let host = columba()
        .args(["host", "--agents", "external", "--json", "--transport", t, "--mode", "realtime"])
        .args(["--realtime-factor", "0.5", "--run-id", &id, "--scenario"])
        .arg(&scn)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut agents = external(t, &id);
    std::thread::sleep(Duration::from_millis(1200));
    agents[4].kill().unwrap();
    let out = host.wait_with_output().unwrap();
    let v = json(&out);
    let path = if t == "iceoryx2" { "node-dead" } else { "disconnected" };
    assert_eq!(losses(&v), vec![(4, path.to_string())], "{}", v["faults"]);
    assert!(v["faults"]["losses"][0]["detection_ms"].as_f64().unwrap() < 1000.0);
    for a in &mut agents {
        let _ = a.wait();
    }
    assert_nothing_left(&id);
}

fn external_agents_exit_within_a_second_when_the_host_is_killed(t: &str) {
    let id = tid(t, "orphans");
    let mut host = columba()
        .args(["host", "--agents", "external", "--transport", t, "--mode", "realtime", "--run-id", &id])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut agents = external(t, &id);
    std::thread::sleep(Duration::from_millis(1500));
    host.kill().unwrap();
    host.wait().unwrap();
    let t0 = Instant::now();
    for a in &mut agents {
        let _ = a.wait();
    }
    assert!(t0.elapsed() < Duration::from_millis(1000), "agents took {:?} to notice", t0.elapsed());
    // Stale files of the killed host: the next run with this id removes them and works.
    let (code, v) = run_with(t, &id, 3.0, &[]);
    assert!(matches!(code, Some(0 | 1)), "{v}");
    assert_eq!(v["ticks"], 30);
    assert_clean_exit(&v, &id);
}

/// One module per transport, each test taking the serial lock (two cores).
macro_rules! suite {
    ($transport:ident: $($test:ident),* $(,)?) => {
        mod $transport {
            $(
                #[test]
                fn $test() {
                    let _g = super::serial();
                    super::$test(stringify!($transport));
                }
            )*
        }
    };
}

suite!(iceoryx2:
    kill_3_at_20_on_paper_is_detected_and_the_other_nine_arrive,
    kill_9_by_hand_is_handled_like_an_injected_kill,
    a_restarted_agent_gets_a_new_incarnation_and_flies_on,
    restarts_stop_at_the_maximum,
    chaos_kills_are_seeded_and_every_one_is_detected,
    crash_at_start_is_a_loss_by_exit_and_the_run_goes_on,
    a_hung_agent_is_lost_by_deadline,
    a_late_agent_is_lost_by_deadline_and_its_late_answers_rejected,
    nan_commands_are_rejected_and_make_the_agent_faulty,
    commands_outside_the_type_limits_are_rejected,
    commands_for_the_wrong_tick_are_rejected,
    commanding_another_uav_changes_nothing_for_it,
    an_agent_that_ignores_the_stop_is_killed_and_nothing_is_left,
    sigterm_to_the_host_stops_the_run_with_130_and_leaves_nothing,
    killing_the_host_takes_every_agent_down_and_the_next_run_works,
    an_external_agent_killed_is_lost_by_its_transport,
    external_agents_exit_within_a_second_when_the_host_is_killed,
);

suite!(uds:
    kill_3_at_20_on_paper_is_detected_and_the_other_nine_arrive,
    kill_9_by_hand_is_handled_like_an_injected_kill,
    a_restarted_agent_gets_a_new_incarnation_and_flies_on,
    restarts_stop_at_the_maximum,
    chaos_kills_are_seeded_and_every_one_is_detected,
    crash_at_start_is_a_loss_by_exit_and_the_run_goes_on,
    a_hung_agent_is_lost_by_deadline,
    a_late_agent_is_lost_by_deadline_and_its_late_answers_rejected,
    nan_commands_are_rejected_and_make_the_agent_faulty,
    commands_outside_the_type_limits_are_rejected,
    commands_for_the_wrong_tick_are_rejected,
    commanding_another_uav_changes_nothing_for_it,
    an_agent_that_ignores_the_stop_is_killed_and_nothing_is_left,
    sigterm_to_the_host_stops_the_run_with_130_and_leaves_nothing,
    killing_the_host_takes_every_agent_down_and_the_next_run_works,
    an_external_agent_killed_is_lost_by_its_transport,
    external_agents_exit_within_a_second_when_the_host_is_killed,
);

// Not here, because they cannot exist for threads of the host (see the top of the file):
// kill -9 by hand, external agents killed, external agents orphaned by a dead host.
suite!(inproc:
    kill_3_at_20_on_paper_is_detected_and_the_other_nine_arrive,
    a_restarted_agent_gets_a_new_incarnation_and_flies_on,
    restarts_stop_at_the_maximum,
    chaos_kills_are_seeded_and_every_one_is_detected,
    crash_at_start_is_a_loss_by_exit_and_the_run_goes_on,
    a_hung_agent_is_lost_by_deadline,
    a_late_agent_is_lost_by_deadline_and_its_late_answers_rejected,
    nan_commands_are_rejected_and_make_the_agent_faulty,
    commands_outside_the_type_limits_are_rejected,
    commands_for_the_wrong_tick_are_rejected,
    commanding_another_uav_changes_nothing_for_it,
    an_agent_that_ignores_the_stop_is_killed_and_nothing_is_left,
    sigterm_to_the_host_stops_the_run_with_130_and_leaves_nothing,
    killing_the_host_takes_every_agent_down_and_the_next_run_works,
);

/// SIGSTOP then SIGCONT to a waiting iceoryx2 agent (a debugger, Ctrl-Z and fg, a benchmark
/// pausing processes) interrupts its wait: it must look again and fly on, not exit. A lockstep
/// run of swarm-200 (20 UAVs per agent, 1,551 ticks) with agent 0 paused 100 ms at a time
/// loses nobody and gives the trajectory of `columba sim`.
fn a_paused_and_resumed_agent_flies_on(wake: &str) {
    let _g = serial();
    let id = run_id(&format!("pause-{wake}"));
    let scn = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/swarm-200.toml"));
    let child = columba()
        .args(["run", "--json", "--wake", wake, "--uavs-per-agent", "20", "--run-id", &id, "--scenario"])
        .arg(scn)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let victim = wait_for_process(&id, "--agent", "0", Duration::from_secs(20));
    // Pauses spread over the run, so some find the agent blocked in its wait. The run advances
    // only between pauses (the host waits for the paused agent), so eight of them fit in the
    // first part of even a fast run.
    let mut pauses = 0;
    for _ in 0..8 {
        std::thread::sleep(Duration::from_millis(50));
        if !alive(victim as u64) {
            break;
        }
        unsafe { libc::kill(victim as i32, libc::SIGSTOP) };
        std::thread::sleep(Duration::from_millis(100));
        unsafe { libc::kill(victim as i32, libc::SIGCONT) };
        pauses += 1;
    }
    let out = child.wait_with_output().unwrap();
    let v = json(&out);
    assert!(pauses >= 4, "the run ended after {pauses} pauses: {v}");
    // (1: flown to the end but not clean; swarm-200 seed 1 has close pairs in `columba sim` too.)
    assert!(matches!(out.status.code(), Some(0 | 1)), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(v["faults"]["losses"].as_array().unwrap().len(), 0, "{}", v["faults"]);
    assert_eq!(agent(&v, 0)["exit"], "exit 0");
    assert_eq!(v["trajectory_hash"].as_str().unwrap(), sim_hash(scn));
    assert_clean_exit(&v, &id);
}

#[test]
fn a_paused_and_resumed_agent_flies_on_with_events() {
    a_paused_and_resumed_agent_flies_on("events");
}

#[test]
fn a_paused_and_resumed_agent_flies_on_with_the_gate() {
    a_paused_and_resumed_agent_flies_on("gate");
}
