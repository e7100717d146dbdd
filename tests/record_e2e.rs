//! End-to-end tests of recording (`--record FILE.mcap`), `columba inspect` and `columba replay`:
//! real files written by the real binary and read back.
mod common;
use common::*;
use std::borrow::Cow;
use std::path::Path;
use std::process::Output;

/// The channels of every recording (faults, the control log and temporary targets only when
/// there are some; the latency summary only of a distributed run).
const TOPICS: [&str; 8] = ["/scenario", "/uavs", "/metrics", "/latency", "/summary", "/obstacles", "/scene", "/tf"];

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).to_string()
}

fn inspect(file: &Path) -> serde_json::Value {
    let out = columba().args(["inspect", "--json"]).arg(file).output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    json(&out)
}

fn count(info: &serde_json::Value, topic: &str) -> u64 {
    info["channels"].as_array().unwrap().iter().find(|c| c["topic"] == topic).unwrap()["messages"].as_u64().unwrap()
}

fn replay(file: &Path) -> Output {
    columba().arg("replay").arg(file).output().unwrap()
}

#[test]
fn sim_record_is_inspected_and_replays_identically() {
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 20.0);
    let file = dir.path().join("sim.mcap");
    let out = columba().args(["sim", "--json", "--scenario"]).arg(&scn).arg("--record").arg(&file).output().unwrap();
    assert!(out.status.code().is_some_and(|c| c <= 1), "{}", String::from_utf8_lossy(&out.stderr));
    let sim = json(&out);
    let info = inspect(&file);
    assert_eq!(info["scenario"]["name"], "paper");
    assert_eq!(info["scenario"]["mode"], "sim");
    assert_eq!(info["scenario"]["seed"], sim["seed"]);
    assert_eq!(info["n_uavs"], 10);
    assert_eq!(info["ticks"], 200);
    assert!((info["duration_s"].as_f64().unwrap() - 20.0).abs() < 1e-6);
    let topics: Vec<&str> = info["channels"].as_array().unwrap().iter().map(|c| c["topic"].as_str().unwrap()).collect();
    for t in TOPICS {
        assert!(topics.contains(&t), "channel {t} in {topics:?}");
    }
    let scene = info["channels"].as_array().unwrap().iter().find(|c| c["topic"] == "/scene").unwrap();
    assert_eq!(scene["schema"], "foxglove.SceneUpdate");
    for c in info["channels"].as_array().unwrap() {
        assert_eq!((&c["schema_encoding"], &c["message_encoding"]), (&"protobuf".into(), &"protobuf".into()), "{c}");
    }
    for t in ["/uavs", "/metrics", "/latency", "/tf"] {
        assert_eq!(count(&info, t), 200, "{t}");
    }
    assert!((1..200).contains(&count(&info, "/scene")), "the UAV entities are sent when one changes");
    assert_eq!((count(&info, "/scenario"), count(&info, "/summary"), count(&info, "/obstacles")), (1, 1, 1));
    assert_eq!(info["summary"]["trajectory_hash"], sim["trajectory_hash"]);
    assert_eq!(info["summary"]["safety_overrides"], sim["safety_overrides"]);
    // The text form names the same things.
    let text = stdout(&columba().arg("inspect").arg(&file).output().unwrap());
    let overrides = format!("safety overrides {}", sim["safety_overrides"]);
    for s in [
        "scenario paper",
        "10 UAVs, 200 ticks",
        "/scene",
        "foxglove.SceneUpdate",
        "trajectory hash",
        "fault events",
        overrides.as_str(),
    ] {
        assert!(text.contains(s), "{s:?} in\n{text}");
    }
    let out = replay(&file);
    assert_eq!(out.status.code(), Some(0), "{}{}", stdout(&out), String::from_utf8_lossy(&out.stderr));
    assert!(stdout(&out).starts_with("identical: 200 ticks"), "{}", stdout(&out));
}

#[test]
fn lockstep_run_record_has_latency_and_replays_identically() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 15.0);
    let file = dir.path().join("run.mcap");
    let id = run_id("lock");
    let out = columba()
        .args(["run", "--json", "--run-id", &id, "--scenario"])
        .arg(&scn)
        .arg("--record")
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "15 s is too short to arrive: {}", String::from_utf8_lossy(&out.stderr));
    let run = json(&out);
    let info = inspect(&file);
    assert_eq!(info["scenario"]["mode"], "lockstep");
    assert_eq!(info["scenario"]["run_id"], id.as_str());
    assert_eq!(info["ticks"], 150);
    assert_eq!(count(&info, "/latency/summary"), 1);
    assert!(info["latency"]["round_trip"]["p50_us"].as_f64().unwrap() > 0.0);
    assert_eq!(info["summary"]["trajectory_hash"], run["trajectory_hash"]);
    assert_eq!(info["summary"]["transport"], run["transport"]);
    let out = replay(&file);
    assert_eq!(out.status.code(), Some(0), "{}{}", stdout(&out), String::from_utf8_lossy(&out.stderr));
    assert!(stdout(&out).contains("identical: 150 ticks"), "{}", stdout(&out));
    assert!(stdout(&out).contains(run["trajectory_hash"].as_str().unwrap()));
}

#[test]
fn runs_with_a_kill_record_the_faults_and_the_control_log_and_replay_bit_for_bit() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 30.0);
    for (k, extra) in [&[][..], &["--restart", "on-failure"], &["--mode", "realtime", "--realtime-factor", "10"]]
        .into_iter()
        .enumerate()
    {
        let file = dir.path().join(format!("kill-{k}.mcap"));
        let id = run_id("kill");
        let out = columba()
            .args(["run", "--json", "--kill", "3@20", "--tick-timeout-ms", "500", "--run-id", &id, "--scenario"])
            .arg(&scn)
            .args(extra)
            .arg("--record")
            .arg(&file)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{extra:?}: {}", String::from_utf8_lossy(&out.stderr));
        let run = json(&out);
        let info = inspect(&file);
        let kinds: Vec<(&str, Option<u64>)> = info["faults"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| (e["kind"].as_str().unwrap(), e["uav"].as_u64()))
            .collect();
        assert!(kinds.contains(&("agent-loss", Some(3))), "{extra:?}: {kinds:?}");
        assert!(kinds.contains(&("uav-lost", Some(3))), "{extra:?}: {kinds:?}");
        assert!(count(&info, "/control") >= 1, "{extra:?}: the host's control log is recorded");
        assert_eq!(count(&info, "/log"), count(&info, "/faults"), "{extra:?}: a log line per fault");
        let text = stdout(&columba().arg("inspect").arg(&file).output().unwrap());
        assert!(text.contains("agent-loss UAV 3"), "{text}");
        // The replay re-applies the recorded losses, restarts and late commands.
        let out = replay(&file);
        assert_eq!(out.status.code(), Some(0), "{extra:?}: {}", stdout(&out));
        let identical = format!("identical: {} ticks", run["ticks"]);
        assert!(stdout(&out).starts_with(&identical), "{extra:?}: {}", stdout(&out));
        assert!(stdout(&out).contains(run["trajectory_hash"].as_str().unwrap()), "{}", stdout(&out));
    }
}

/// Copies a recording without its `/control` messages (what an older recorder wrote).
fn strip_control(src: &Path, dst: &Path) {
    let data = std::fs::read(src).unwrap();
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(dst).unwrap())).unwrap();
    for m in mcap::MessageStream::new(&data).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != "/control" {
            w.write(&m).unwrap();
        }
    }
    w.finish().unwrap();
}

#[test]
fn a_kill_replayed_without_its_control_log_differs_and_names_the_event_to_blame() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 10.0);
    let file = dir.path().join("kill.mcap");
    let id = run_id("blame");
    let out = columba()
        .args(["run", "--json", "--kill", "3@4", "--run-id", &id, "--scenario"])
        .arg(&scn)
        .arg("--record")
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let bare = dir.path().join("bare.mcap");
    strip_control(&file, &bare);
    let out = replay(&bare);
    assert_eq!(out.status.code(), Some(1), "{}", stdout(&out));
    let text = stdout(&out);
    assert!(text.starts_with("differs at tick"), "{text}");
    assert!(text.contains("no recorded event of UAV"), "the message says why: {text}");
    assert_eq!(replay(&file).status.code(), Some(0), "with its log it replays");
}

/// Copies a recording, adding 1 ulp to `x` of `uav` in the `/uavs` message of `tick`.
fn tamper(src: &Path, dst: &Path, tick: u64, uav: usize) {
    let data = std::fs::read(src).unwrap();
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(dst).unwrap())).unwrap();
    let mut changed = false;
    let mut dec = columba_record::proto::Decoder::default();
    for m in mcap::MessageStream::new(&data).unwrap() {
        let mut m = m.unwrap();
        if m.channel.topic == "/uavs" {
            let s = m.channel.schema.as_ref().unwrap();
            let mut v: columba_record::UavStates = dec.decode(s.id, &s.name, &s.data, &m.data).unwrap();
            if v.tick == tick {
                v.x[uav] = f64::from_bits(v.x[uav].to_bits() + 1);
                let mut buf = Vec::new();
                columba_record::proto::encode(&v, &mut buf);
                m.data = Cow::Owned(buf);
                changed = true;
            }
        }
        w.write(&m).unwrap();
    }
    w.finish().unwrap();
    assert!(changed);
}

#[test]
fn replay_finds_the_first_tampered_tick_and_uav() {
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 10.0);
    let file = dir.path().join("sim.mcap");
    let out = columba().args(["sim", "--scenario"]).arg(&scn).arg("--record").arg(&file).output().unwrap();
    assert!(out.status.code().is_some_and(|c| c <= 1));
    let bad = dir.path().join("tampered.mcap");
    tamper(&file, &bad, 37, 4);
    let out = replay(&bad);
    assert_eq!(out.status.code(), Some(1), "{}", stdout(&out));
    assert!(stdout(&out).starts_with("differs at tick 37, UAV 4: position.x"), "{}", stdout(&out));
    let out = columba().args(["replay", "--json"]).arg(&bad).output().unwrap();
    let v = json(&out);
    assert_eq!(v["identical"], false);
    assert_eq!(v["ticks_matched"], 36);
    assert_eq!(v["first_difference"]["tick"], 37);
    assert_eq!(v["first_difference"]["uav"], 4);
    // The untouched file still replays identically.
    assert_eq!(replay(&file).status.code(), Some(0));
}

#[test]
fn sim_with_scripted_losses_replays_identically() {
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 12.0);
    let file = dir.path().join("lose.mcap");
    let out =
        columba().args(["sim", "--lose", "2@5", "--scenario"]).arg(&scn).arg("--record").arg(&file).output().unwrap();
    assert!(out.status.code().is_some_and(|c| c <= 1), "{}", String::from_utf8_lossy(&out.stderr));
    let info = inspect(&file);
    assert_eq!(info["scenario"]["losses"][0]["uav"], 2);
    assert!(info["faults"].as_array().unwrap().iter().any(|e| e["kind"] == "uav-lost" && e["uav"] == 2));
    let out = replay(&file);
    assert_eq!(out.status.code(), Some(0), "{}", stdout(&out));
}

#[test]
fn bad_record_paths_and_files_are_bad_input() {
    let out = columba().args(["sim", "--record", "/nonexistent-dir/x.mcap"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file").unwrap();
    for cmd in ["inspect", "replay"] {
        let out = columba().arg(cmd).arg(&junk).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{cmd}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("junk.mcap"), "{cmd}");
    }
}

/// `paper` with the target 200 km away and a long time limit: a flight that is still under way
/// when a test signals it.
fn endless_paper(dir: &Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper.toml")).unwrap();
    let text = edit(&text, "target = [2000.0, 0.0, 100.0]", "target = [200000.0, 0.0, 100.0]");
    let text = edit(&text, "t_max = 300.0", "t_max = 100000.0");
    let p = dir.join("endless.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Starts `columba ARGS --record FILE`, waits until the recording holds some ticks, sends `sig`.
fn signalled(args: &[&str], scn: &Path, file: &Path, sig: i32) -> Output {
    use std::time::{Duration, Instant};
    let child = spawn_on(&[args, &["--record", file.to_str().unwrap()]].concat(), scn);
    let t0 = Instant::now();
    while std::fs::metadata(file).map_or(0, |m| m.len()) < 300_000 {
        assert!(t0.elapsed() < Duration::from_secs(60), "the recording never grew");
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: kill(2) on the child we spawned and have not reaped.
    unsafe { libc::kill(child.id() as i32, sig) };
    child.wait_with_output().unwrap()
}

#[test]
fn sim_and_run_stopped_by_sigint_or_sigterm_finish_a_recording_that_replays() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = endless_paper(dir.path());
    for (cmd, sig) in [("sim", libc::SIGINT), ("sim", libc::SIGTERM), ("run", libc::SIGINT), ("run", libc::SIGTERM)] {
        let file = dir.path().join(format!("{cmd}-{sig}.mcap"));
        let id = run_id("signalled");
        let mut args = vec![cmd, "--json"];
        if cmd == "run" {
            args.extend(["--run-id", &id]);
        }
        let out = signalled(&args, &scn, &file, sig);
        assert_eq!(out.status.code(), Some(130), "{cmd} {sig}: {}", String::from_utf8_lossy(&out.stderr));
        let v = json(&out);
        assert_eq!(v["interrupted"], true, "{cmd} {sig}");
        let ticks = v["ticks"].as_u64().unwrap_or_else(|| v["summary"]["ticks"].as_u64().unwrap());
        assert!(ticks > 0);
        let info = inspect(&file);
        assert_eq!(count(&info, "/summary"), 1, "{cmd} {sig}: the recording is finished");
        assert_eq!(count(&info, "/uavs"), ticks, "{cmd} {sig}: every tick flown is recorded");
        let r = replay(&file);
        assert_eq!(r.status.code(), Some(0), "{cmd} {sig}: {}", stdout(&r));
        assert!(stdout(&r).contains(&format!("identical: {ticks} ticks")), "{}", stdout(&r));
        if cmd == "run" {
            assert_nothing_left(&id);
        }
    }
}

#[test]
fn a_recording_that_fails_mid_flight_still_prints_the_result_and_exits_3() {
    use std::os::unix::process::CommandExt;
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 60.0);
    for cmd in ["sim", "run"] {
        let file = dir.path().join(format!("{cmd}-full.mcap"));
        let id = run_id("full");
        let mut c = columba();
        c.args([cmd, "--json", "--scenario"]).arg(&scn).arg("--record").arg(&file);
        if cmd == "run" {
            c.args(["--run-id", &id]);
        }
        // A disk that fills after 64 kB: writes past it fail (EFBIG) instead of signalling.
        // SAFETY: setrlimit and signal are async-signal-safe and touch only the child.
        unsafe {
            c.pre_exec(|| {
                let lim = libc::rlimit { rlim_cur: 64 << 10, rlim_max: 64 << 10 };
                libc::setrlimit(libc::RLIMIT_FSIZE, &lim);
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                Ok(())
            });
        }
        let out = c.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(3), "{cmd}: {err}");
        let v = json(&out);
        let hash = v["trajectory_hash"].as_str().or_else(|| v["summary"]["trajectory_hash"].as_str()).unwrap();
        assert_eq!(hash, sim_hash(&scn), "{cmd}: the flight's result is printed");
        assert!(err.contains("--record") && err.contains("File too large"), "{cmd}: {err}");
        assert_eq!(err.matches("File too large").count(), 1, "{cmd}: one clause each: {err}");
        if cmd == "run" {
            assert_nothing_left(&id);
        }
    }
}
