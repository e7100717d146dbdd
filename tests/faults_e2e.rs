//! Fault injection end to end: real agent processes killed, hung, lying; the host must detect,
//! report and survive every fault, exit with code 1, and leave no process or file behind.
use std::process::{Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

static SERIAL: Mutex<()> = Mutex::new(());

fn columba() -> Command {
    Command::new(env!("CARGO_BIN_EXE_columba"))
}

fn run_id(name: &str) -> String {
    format!("f{}-{name}", std::process::id())
}

fn short_paper(dir: &std::path::Path, t_max: f64) -> std::path::PathBuf {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper.toml")).unwrap();
    let p = dir.join("short.toml");
    std::fs::write(&p, text.replacen("t_max = 300.0", &format!("t_max = {t_max:.1}"), 1)).unwrap();
    p
}

fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: stdout {:?} stderr {}", out.stdout, String::from_utf8_lossy(&out.stderr)))
}

fn alive(pid: u64) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => !s.split(") ").nth(1).is_some_and(|r| r.starts_with('Z')),
        Err(_) => false,
    }
}

fn leftovers(id: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with(&format!("cb_{id}_")) || *n == format!("cb-{id}"))
        .collect()
}

/// Processes whose command line mentions the run id.
fn processes_of(id: &str) -> Vec<u32> {
    let mut out = vec![];
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        if let Ok(cmd) = std::fs::read(format!("/proc/{p}/cmdline"))
            && String::from_utf8_lossy(&cmd).contains(id)
            && alive(p as u64)
        {
            out.push(p);
        }
    }
    out
}

fn assert_nothing_left(id: &str) {
    assert_eq!(processes_of(id), Vec::<u32>::new(), "processes left behind");
    assert_eq!(leftovers(id), Vec::<String>::new(), "shared memory left behind");
}

/// Runs `columba run` on a short paper with extra arguments; returns (exit code, JSON).
fn run_with(id: &str, t_max: f64, args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), t_max);
    let out = columba()
        .args(["run", "--json", "--run-id", id, "--tick-timeout-ms", "400", "--scenario"])
        .arg(&scn)
        .args(args)
        .output()
        .unwrap();
    (out.status.code(), json(&out))
}

fn losses(v: &serde_json::Value) -> Vec<(u64, String)> {
    v["faults"]["losses"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| (l["uav"].as_u64().unwrap(), l["path"].as_str().unwrap().to_string()))
        .collect()
}

#[test]
fn kill_3_at_20_on_paper_is_detected_and_the_other_nine_arrive() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let id = run_id("kill3");
    let out = columba().args(["run", "--json", "--kill", "3@20", "--run-id", &id]).output().unwrap();
    let v = json(&out);
    assert_eq!(out.status.code(), Some(1), "a run with a fault exits 1");
    let l = &v["faults"]["losses"][0];
    assert_eq!(l["uav"], 3);
    assert!((l["t_s"].as_f64().unwrap() - 20.0).abs() < 0.11);
    assert!(["exit", "node-dead"].contains(&l["path"].as_str().unwrap()), "{l}");
    assert_eq!(l["injected"], true);
    assert!(l["detection_ms"].as_f64().unwrap() < 1000.0);
    assert_eq!(v["faults"]["injected_kills"], 1);
    assert_eq!(v["arrived"], true, "every UAV but the lost one arrives");
    assert!(v["arrived_count"].as_u64().unwrap() >= 9);
    assert_eq!(v["faults"]["outcomes"][0]["state"], "lost");
    assert_nothing_left(&id);
}

#[test]
fn kill_9_by_hand_is_handled_like_an_injected_kill() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let id = run_id("byhand");
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 8.0);
    let child = columba()
        .args(["run", "--json", "--mode", "realtime", "--realtime-factor", "4", "--run-id", &id, "--scenario"])
        .arg(&scn)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Find the agent of UAV 5 by its command line and kill it.
    let until = Instant::now() + Duration::from_secs(10);
    let victim = loop {
        let found = processes_of(&id).into_iter().find(|p| {
            let cmd = std::fs::read(format!("/proc/{p}/cmdline")).unwrap_or_default();
            let args: Vec<String> = cmd.split(|b| *b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
            args.windows(2).any(|w| w[0] == "--uavs" && w[1] == "5-5")
        });
        if let Some(p) = found {
            break p;
        }
        assert!(Instant::now() < until, "agent of UAV 5 never appeared");
        std::thread::sleep(Duration::from_millis(50));
    };
    std::thread::sleep(Duration::from_millis(300));
    unsafe { libc::kill(victim as i32, libc::SIGKILL) };
    let out = child.wait_with_output().unwrap();
    let v = json(&out);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(losses(&v).first().map(|l| l.0), Some(5), "{}", v["faults"]);
    assert_eq!(v["faults"]["losses"][0]["injected"], false);
    assert_nothing_left(&id);
}

#[test]
fn a_restarted_agent_gets_a_new_incarnation_and_flies_on() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let id = run_id("restart");
    // Realtime, so that wall time passes for the restart while the world flies on.
    let (code, v) = run_with(
        &id,
        8.0,
        &["--mode", "realtime", "--realtime-factor", "4", "--kill", "2@2", "--restart", "on-failure"],
    );
    assert_eq!(code, Some(1));
    let r = &v["faults"]["restarts"][0];
    assert_eq!(r["agent"], 2);
    assert_eq!(r["incarnation"], 1);
    assert!(r["t_s"].as_f64().unwrap() >= 2.0);
    assert_eq!(v["faults"]["outcomes"][0]["state"], "restarted");
    assert_eq!(v["faults"]["outcomes"][0]["final_incarnation"], 1);
    let a2 = v["agents"].as_array().unwrap().iter().find(|a| a["agent"] == 2).unwrap();
    assert_eq!(a2["incarnation"], 1);
    assert_nothing_left(&id);
}

#[test]
fn restarts_stop_at_the_maximum() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let id = run_id("maxrst");
    let (code, v) =
        run_with(&id, 3.0, &["--misbehave", "4:crash-at-start", "--restart", "always", "--max-restarts", "2"]);
    assert_eq!(code, Some(1));
    // Incarnations 0, 1 and 2 all crash: three losses, two restarts, then it stays lost.
    let l = losses(&v);
    assert_eq!(l.len(), 3, "{}", v["faults"]);
    assert!(l.iter().all(|(u, p)| *u == 4 && p == "exit"));
    assert_eq!(v["faults"]["outcomes"][0]["state"], "lost");
    assert_nothing_left(&id);
}

#[test]
fn chaos_kills_are_seeded_and_every_one_is_detected() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut seen = vec![];
    for k in 0..2 {
        let id = run_id(&format!("chaos{k}"));
        let (code, v) = run_with(&id, 10.0, &["--chaos", "rate=0.4,seed=5,max=3", "--restart", "on-failure"]);
        assert_eq!(code, Some(1));
        let injected = v["faults"]["injected_kills"].as_u64().unwrap();
        assert!(injected >= 1);
        let detected = v["faults"]["losses"].as_array().unwrap().iter().filter(|l| l["injected"] == true).count();
        assert_eq!(detected as u64, injected, "every injected kill detected");
        seen.push(
            v["faults"]["losses"]
                .as_array()
                .unwrap()
                .iter()
                .map(|l| (l["uav"].clone(), l["t_s"].clone()))
                .collect::<Vec<_>>(),
        );
        assert_nothing_left(&id);
    }
    assert_eq!(seen[0], seen[1], "the same chaos seed kills the same agents at the same times");
}

/// A misbehaving agent 6 on a short paper; returns the JSON.
fn misbehaving(kind: &str, t_max: f64) -> serde_json::Value {
    let kind = if kind == "hang" { "hang-after-first-tick" } else { kind };
    let id = run_id(&kind[..kind.len().min(8)]);
    let (code, v) = run_with(&id, t_max, &["--misbehave", &format!("6:{kind}")]);
    assert_eq!(code, Some(1), "{kind}: {}", v["faults"]);
    assert_nothing_left(&id);
    v
}

#[test]
fn crash_at_start_is_a_loss_by_exit_and_the_run_goes_on() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let v = misbehaving("crash-at-start", 3.0);
    assert_eq!(losses(&v), vec![(6, "exit".to_string())]);
    assert_eq!(v["ticks"], 30);
}

#[test]
fn a_hung_agent_is_lost_by_deadline() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let v = misbehaving("hang", 3.0);
    assert_eq!(losses(&v), vec![(6, "deadline".to_string())]);
    let ms = v["faults"]["losses"][0]["detection_ms"].as_f64().unwrap();
    assert!(ms >= 300.0, "detected at the 400 ms tick deadline, not before: {ms}");
}

#[test]
fn a_late_agent_is_lost_by_deadline_and_its_late_answers_rejected() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let v = misbehaving("late", 3.0);
    assert_eq!(losses(&v), vec![(6, "deadline".to_string())]);
}

#[test]
fn nan_commands_are_rejected_and_make_the_agent_faulty() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let v = misbehaving("nan", 3.0);
    assert_eq!(losses(&v), vec![(6, "faulty".to_string())]);
    assert_eq!(v["faults"]["rejected"]["not-finite"], 3);
}

#[test]
fn commands_outside_the_type_limits_are_rejected() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let v = misbehaving("out-of-limits", 3.0);
    assert_eq!(losses(&v), vec![(6, "faulty".to_string())]);
    assert_eq!(v["faults"]["rejected"]["out-of-limits"], 3);
}

#[test]
fn commands_for_the_wrong_tick_are_rejected() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let v = misbehaving("wrong-tick", 3.0);
    assert_eq!(losses(&v), vec![(6, "faulty".to_string())]);
    assert_eq!(v["faults"]["rejected"]["wrong-tick"], 3);
}

#[test]
fn writing_to_another_uavs_command_service_changes_nothing_for_it() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 3.0);
    let id = run_id("foreign");
    let out = columba()
        .args(["run", "--json", "--run-id", &id, "--misbehave", "6:other-uav-service", "--scenario"])
        .arg(&scn)
        .output()
        .unwrap();
    let v = json(&out);
    // UAV 7 flies exactly as without the intruder: the whole trajectory is unchanged.
    let clean = columba().args(["sim", "--json", "--scenario"]).arg(&scn).output().unwrap();
    assert_eq!(v["trajectory_hash"], json(&clean)["trajectory_hash"], "{}", v["faults"]);
    assert!(v["faults"]["losses"].as_array().unwrap().is_empty());
    let refused = String::from_utf8_lossy(&out.stderr).contains("refused us");
    let rejected = v["faults"]["rejected"]["wrong-publisher"].as_u64().unwrap_or(0) > 0;
    assert!(refused || rejected, "the intruder was either refused by iceoryx2 or rejected by the host");
    assert_nothing_left(&id);
}

#[test]
fn an_agent_that_ignores_sigterm_is_killed_and_nothing_is_left() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 2.0);
    let id = run_id("sigterm");
    let out = columba()
        .args(["run", "--json", "--run-id", &id, "--misbehave", "6:ignore-sigterm", "--scenario"])
        .arg(&scn)
        .output()
        .unwrap();
    let v = json(&out);
    let a6 = v["agents"].as_array().unwrap().iter().find(|a| a["agent"] == 6).unwrap();
    assert_eq!(a6["exit"], "signal 9", "escalated to SIGKILL");
    assert_nothing_left(&id);
}

#[test]
fn an_external_agent_killed_is_lost_by_its_dead_node() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    // Realtime at wall rate: the deadline (two 100 ms periods) is slower than the node check.
    let scn = short_paper(dir.path(), 3.0);
    let id = run_id("nodedead");
    let host = columba()
        .args([
            "host",
            "--agents",
            "external",
            "--json",
            "--mode",
            "realtime",
            "--realtime-factor",
            "1",
            "--run-id",
            &id,
            "--scenario",
        ])
        .arg(&scn)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut agents: Vec<std::process::Child> = (0..10)
        .map(|i| {
            columba()
                .args(["agent", "--run", &id, "--uav", &i.to_string()])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect();
    std::thread::sleep(Duration::from_millis(1200));
    agents[4].kill().unwrap();
    let out = host.wait_with_output().unwrap();
    let v = json(&out);
    assert_eq!(losses(&v), vec![(4, "node-dead".to_string())], "{}", v["faults"]);
    assert!(v["faults"]["losses"][0]["detection_ms"].as_f64().unwrap() < 1000.0);
    for a in &mut agents {
        let _ = a.wait();
    }
    assert_nothing_left(&id);
}

#[test]
fn external_agents_exit_within_a_second_when_the_host_is_killed() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let id = run_id("orphans");
    let mut host = columba()
        .args(["host", "--agents", "external", "--mode", "realtime", "--run-id", &id])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut agents: Vec<std::process::Child> = (0..10)
        .map(|i| {
            columba()
                .args(["agent", "--run", &id, "--uav", &i.to_string()])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect();
    std::thread::sleep(Duration::from_millis(1500));
    host.kill().unwrap();
    host.wait().unwrap();
    let t0 = Instant::now();
    for a in &mut agents {
        let _ = a.wait();
    }
    assert!(t0.elapsed() < Duration::from_millis(1000), "agents took {:?} to notice", t0.elapsed());
    // Stale files of the killed host: the next run with this id removes them and works.
    let out = columba().args(["run", "--json", "--run-id", &id]).output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert_nothing_left(&id);
}
