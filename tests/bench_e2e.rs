//! `columba bench` end to end: a sweep or a runtime benchmark killed by SIGTERM (or Ctrl-C) stops
//! the run it is in, exits 130 and leaves no agent process and no shared memory of any of its runs.
mod common;
use common::*;
use std::process::Stdio;
use std::time::{Duration, Instant};

/// Every process below `pid` (children, grandchildren, …).
fn descendants(pid: u32) -> Vec<u32> {
    let mut out = children_of(pid);
    let mut k = 0;
    while k < out.len() {
        out.extend(children_of(out[k]));
        k += 1;
    }
    out
}

#[test]
fn sigterm_stops_the_sweep_and_leaves_nothing() {
    let _g = serial();
    // The full sweep with long rows takes minutes on any machine, so the signal always lands
    // inside it (a quick sweep can finish before a fixed delay on a fast, quiet machine).
    for (sig, after_ms) in [(libc::SIGTERM, 4000), (libc::SIGINT, 9000)] {
        signal_stops_and_leaves_nothing(&["bench", "--json", "--repeats", "3", "--ticks", "5000"], sig, after_ms);
    }
}

#[test]
fn sigterm_stops_the_runtime_benchmark_and_leaves_nothing() {
    let _g = serial();
    // Early: in the raw ping-pong floor; later: inside the 100-agent run (a million ticks
    // would take many minutes).
    let args = ["bench", "runtime", "--configs", "100:1", "--ticks", "1000000"];
    for (sig, after_ms) in [(libc::SIGINT, 300), (libc::SIGTERM, 7000)] {
        signal_stops_and_leaves_nothing(&args, sig, after_ms);
    }
}

/// Starts `columba ARGS`, sends `sig` after `after_ms`, and checks the exit code 130 and that no
/// process and no shared memory of any of its runs is left.
fn signal_stops_and_leaves_nothing(args: &[&str], sig: i32, after_ms: u64) {
    let child = columba().args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let pid = child.id();
    // Its run ids start with its pid in hex (`RunSpace::generate`).
    let prefix = format!("{pid:x}-");
    let mine = |n: &str| n.starts_with(&format!("cb_{prefix}")) || n.starts_with(&format!("cb-{prefix}"));
    // Wait into the benchmark, remembering every process it started.
    let mut seen = Vec::new();
    let until = Instant::now() + Duration::from_millis(after_ms);
    while Instant::now() < until {
        for p in descendants(pid) {
            if !seen.contains(&p) {
                seen.push(p);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(!seen.is_empty(), "{args:?} started no process in {after_ms} ms");
    unsafe { libc::kill(pid as i32, sig) };
    // Watchdog: a benchmark that ignores the signal fails the test instead of hanging it.
    let waited = Instant::now();
    let mut child = child;
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if waited.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("{args:?} did not exit within 60 s of signal {sig}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = child.wait_with_output().unwrap();
    assert_eq!(status.code(), Some(130), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    // (Every process of the benchmark names its run id; a pid reused since by another does not.)
    // Its children die with it (parent-death signal): give the kernel a moment.
    let left = || -> Vec<u32> {
        seen.iter().copied().filter(|&p| alive(p as u64) && cmdline(p).iter().any(|a| a.starts_with(&prefix))).collect()
    };
    let grace = Instant::now() + Duration::from_secs(2);
    while !left().is_empty() && Instant::now() < grace {
        std::thread::sleep(Duration::from_millis(20));
    }
    let left = left();
    assert_eq!(left, Vec::<u32>::new(), "processes of {args:?} left behind");
    assert_eq!(shm_matching(mine), Vec::<String>::new(), "shared memory of {args:?} left behind");
}

/// A runtime benchmark flies the ticks asked for and reports the ticks it timed: its swarm must
/// not arrive first (at about 1100 ticks the scaled swarm of 10 used to end the run).
#[test]
fn bench_runtime_flies_and_reports_the_ticks_asked_for() {
    let _g = serial();
    let out = columba().args(["bench", "runtime", "--configs", "10:1", "--ticks", "2500", "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json(&out);
    // The machine's speed of the same run, beside the floors.
    let speed = v["floor"]["sim_uav_steps_per_s"].as_f64().unwrap_or(0.0);
    assert!(speed > 0.0, "no machine-speed reading: {}", v["floor"]);
    let row = &v["results"][0];
    assert_eq!(row["n"], 10);
    assert_eq!(row["ticks"], 2500, "{row}");
    let ticks_per_s = row["ticks_per_s"].as_f64().unwrap();
    assert!(ticks_per_s > 0.0, "{row}");
    // The host's phases are over the timed ticks too, and add up to their mean tick.
    let h = &row["host_phases"];
    assert_eq!(h["ticks"], 2500, "{row}");
    let sum_us: f64 =
        ["prepare_us", "publish_us", "wait_us", "apply_us", "step_us"].iter().map(|&k| h[k].as_f64().unwrap()).sum();
    let covered = sum_us * ticks_per_s / 1e6;
    assert!((0.98..=1.0 + 1e-6).contains(&covered), "phases cover {covered} of the tick: {row}");
}

/// A runtime benchmark keeps to the cores it was given (`taskset -c C columba bench runtime`):
/// its floors pin threads to single cores and must hand back the mask they found, not every
/// core of the machine, so a one-core run is not spread over two. (They used to unpin to every
/// core, and the host then spread its agents over cores it was never given.)
#[test]
fn bench_runtime_keeps_to_the_cores_it_was_given() {
    use std::os::unix::process::CommandExt;
    let _g = serial();
    let mut cmd = columba();
    cmd.args(["bench", "runtime", "--configs", "20:1", "--ticks", "50", "--placement", "spread", "--json"]);
    // SAFETY: sched_setaffinity (async-signal-safe) on the child before exec, with a valid set.
    unsafe {
        cmd.pre_exec(|| {
            let mut all: libc::cpu_set_t = std::mem::zeroed();
            libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut all);
            let first = (0..libc::CPU_SETSIZE as usize).find(|&c| libc::CPU_ISSET(c, &all)).unwrap_or(0);
            let mut one: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(first, &mut one);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &one) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json(&out);
    let row = &v["results"][0];
    assert_eq!(row["n"], 20, "{row}");
    assert_eq!(row["ticks"], 50, "{row}");
    // One core given: nothing to spread over, so the plan pins nothing.
    assert_eq!(row["placement"], "none", "a one-core run was spread: {row}");
}

#[test]
fn bench_sim_reports_speed_and_where_the_time_goes() {
    let mut cmd = columba();
    cmd.args(["bench", "sim", "--n", "50,100", "--threads", "1,2", "--ticks", "5", "--repeats", "1", "--json"]);
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json(&out);
    let rows = v["rows"].as_array().unwrap();
    let keys: Vec<(u64, u64)> =
        rows.iter().map(|r| (r["n"].as_u64().unwrap(), r["threads"].as_u64().unwrap())).collect();
    assert_eq!(keys, [(50, 1), (50, 2), (100, 1), (100, 2)]);
    for r in rows {
        let n = r["n"].as_f64().unwrap();
        let tick_us = r["tick_us"].as_f64().unwrap();
        assert!((r["uav_steps_per_s"].as_f64().unwrap() - n / tick_us * 1e6).abs() < 1e-6 * n / tick_us * 1e6);
        // The three phases are parts of the tick: positive, and together within its time.
        let phases = ["prepare_ns", "controllers_ns", "dynamics_ns"].map(|k| r[k].as_f64().unwrap());
        assert!(phases.iter().all(|&p| p > 0.0), "{r}");
        let per_step_ns = tick_us * 1e3 / n;
        assert!(phases.iter().sum::<f64>() <= per_step_ns * 1.000_001, "{r}");
    }
    assert!(v["growth_exponent"].as_f64().unwrap().is_finite());
    for bad in [["--n", "0"], ["--threads", "0"]] {
        let bad = columba().args(["bench", "sim"]).args(bad).output().unwrap();
        assert_eq!(bad.status.code(), Some(2), "{}", String::from_utf8_lossy(&bad.stderr));
    }
}

#[test]
fn the_zenoh_rows_run_alone_on_the_address_given_with_their_peers_under_the_launcher() {
    use std::os::unix::fs::PermissionsExt;
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("launched");
    let launcher = dir.path().join("launch");
    std::fs::write(&launcher, format!("#!/bin/sh\necho \"$*\" >> '{}'\nexec \"$@\"\n", log.display())).unwrap();
    std::fs::set_permissions(&launcher, std::fs::Permissions::from_mode(0o700)).unwrap();
    let out = columba()
        .args(["bench", "--quick", "--json", "--ticks", "20", "--repeats", "1", "--transports", "zenoh"])
        .args(["--zenoh-listen", "127.0.0.1", "--zenoh-launcher"])
        .arg(&launcher)
        .output()
        .unwrap();
    let v = json(&out);
    let rows = v["results"].as_array().unwrap();
    assert!(!rows.is_empty() && rows.iter().all(|r| r["transport"] == "zenoh"), "{}", v["results"]);
    assert!(v["skipped"].as_array().unwrap().iter().all(|s| s["transport"] == "zenoh"), "{}", v["skipped"]);
    assert!(v["floor"]["zenoh_block_one_way"]["p50_us"].as_f64().unwrap() > 0.0, "{}", v["floor"]);
    // The raw ping-pong's peer and every Zenoh agent went through the launcher.
    let launched = std::fs::read_to_string(&log).unwrap();
    assert!(launched.lines().any(|l| l.contains("bench peer") && l.contains("--zenoh tcp/127.0.0.1:")), "{launched}");
    let agents = launched.lines().filter(|l| l.contains(" agent ") && l.contains("--transport zenoh")).count();
    assert_eq!(agents, rows.iter().map(|r| r["agents"].as_u64().unwrap() as usize).sum::<usize>(), "{launched}");
    // A bad address is refused before anything runs.
    let out =
        columba().args(["bench", "--quick", "--transports", "zenoh", "--zenoh-listen", "nowhere"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
}
