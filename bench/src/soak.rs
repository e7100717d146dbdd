//! Soak test of fault handling: many seeded chaos runs (random kills, restarts on), each a real
//! `columba run` process with a watchdog; counts hangs, orphan processes, leaked shared-memory
//! files and injected kills that went undetected. With an intruder ([`crate::intruder`]) beside
//! every run, every other run is a lockstep flight without faults whose trajectory must be the
//! in-process simulator's, bit for bit.
use columba_transport::ipc::RunSpace;
use serde::Serialize;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[derive(Debug, Default, Clone, Serialize)]
pub struct SoakReport {
    pub runs: usize,
    pub completed: usize,
    pub hangs: usize,
    pub orphan_processes: usize,
    pub leaked_files: usize,
    /// The first leaked files, by path.
    pub leaked_paths: Vec<String>,
    pub injected_kills: u64,
    pub detected_kills: u64,
    pub restarts: u64,
    /// Every loss, by detection path (injected kills and anything else).
    pub losses_by_path: std::collections::BTreeMap<String, u64>,
    pub detection_ms_mean: f64,
    pub detection_ms_max: f64,
    pub wall_s: f64,
    /// Lockstep runs (intruder mode) whose trajectory hash was compared with `sim`'s, and those
    /// that differed.
    pub trajectories_compared: usize,
    pub trajectories_changed: usize,
    /// What the intruders did, over all runs (intruder mode).
    pub intruder: Option<crate::intruder::IntruderCounts>,
}

/// Processes alive with an argument equal to `arg` (e.g. a run id).
pub fn processes_mentioning(arg: &str) -> Vec<u32> {
    let mut out = vec![];
    let Ok(rd) = std::fs::read_dir("/proc") else { return out };
    for e in rd.flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let zombie = std::fs::read_to_string(format!("/proc/{p}/stat"))
            .map(|s| s.split(") ").nth(1).is_some_and(|r| r.starts_with('Z')))
            .unwrap_or(true);
        if let Ok(cmd) = std::fs::read(format!("/proc/{p}/cmdline"))
            && !zombie
            && cmd.split(|b| *b == 0).any(|a| a == arg.as_bytes())
        {
            out.push(p);
        }
    }
    out
}

/// Runs `runs` chaos runs of `scn` through `exe`.
pub fn soak(
    exe: &std::path::Path,
    scn: &columba_world::Scenario,
    runs: usize,
    timeout: Duration,
    intruder: bool,
) -> anyhow::Result<SoakReport> {
    let t0 = Instant::now();
    let dir = std::env::temp_dir().join(format!("columba-soak-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let file = dir.join("scenario.toml");
    std::fs::write(&file, toml::to_string(scn)?)?;
    let scenario = file.to_string_lossy().to_string();
    let scenario = scenario.as_str();
    let mut r = SoakReport { runs, intruder: intruder.then(Default::default), ..Default::default() };
    let mut det_sum = 0.0;
    let n = scn.n_uavs();
    for k in 1..=runs {
        let space = RunSpace::new(&format!("soak{}-{k}", std::process::id() % 100_000)).map_err(anyhow::Error::msg)?;
        let lockstep = intruder && k % 2 == 0;
        let mut cmd = Command::new(exe);
        cmd.args(["run", "--json", "--scenario", scenario, "--seed", &k.to_string()]);
        if !lockstep {
            cmd.args(["--mode", "realtime", "--realtime-factor", "10"]).args([
                "--chaos",
                &format!("rate=0.15,seed={k},max=3"),
                "--restart",
                "on-failure",
            ]);
        }
        let mut child = cmd.args(["--run-id", &space.run_id]).stdout(Stdio::piped()).stderr(Stdio::null()).spawn()?;
        let pest = intruder.then(|| crate::intruder::Intruder::start(space.clone(), child.id(), n));
        let until = Instant::now() + timeout;
        let mut finished = false;
        while Instant::now() < until {
            if child.try_wait()?.is_some() {
                finished = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        if !finished {
            r.hangs += 1;
            let _ = child.kill();
        }
        let out = child.wait_with_output()?;
        if let (Some(p), Some(total)) = (pest, r.intruder.as_mut()) {
            *total += p.stop();
        }
        if finished && let Ok(v) = serde_json::from_slice::<serde_json::Value>(&out.stdout) {
            r.completed += 1;
            if lockstep {
                let sim = columba_world::sim::run(scn, k as u64, columba_world::Variant::Pigeon, 1, &[], |_| {})?;
                r.trajectories_compared += 1;
                r.trajectories_changed += (v["trajectory_hash"].as_str() != Some(&sim.trajectory_hash)) as usize;
            }
            let f = &v["faults"];
            r.injected_kills += f["injected_kills"].as_u64().unwrap_or(0);
            for l in f["losses"].as_array().into_iter().flatten() {
                *r.losses_by_path.entry(l["path"].as_str().unwrap_or("?").to_string()).or_default() += 1;
                if l["injected"] == true {
                    r.detected_kills += 1;
                    let ms = l["detection_ms"].as_f64().unwrap_or(0.0);
                    det_sum += ms;
                    r.detection_ms_max = r.detection_ms_max.max(ms);
                }
            }
            r.restarts += f["restarts"].as_array().map_or(0, |a| a.len() as u64);
        }
        std::thread::sleep(Duration::from_millis(100));
        let orphans = processes_mentioning(&space.run_id);
        r.orphan_processes += orphans.len();
        for p in orphans {
            // SAFETY: kill(2) of a leftover process, so the soak itself leaves nothing behind.
            unsafe { libc::kill(p as i32, libc::SIGKILL) };
        }
        let mut leaked = space.leftovers();
        // An intruder's open racing the host's removal of the run's files can make the run's
        // empty directories again: those are the intruder's, and hold no file of the run.
        if intruder {
            leaked.retain(|p| !(p == &space.root && holds_no_file(p)));
        }
        r.leaked_files += leaked.len();
        let room = 10usize.saturating_sub(r.leaked_paths.len());
        r.leaked_paths.extend(leaked.iter().take(room).map(|p| p.display().to_string()));
        space.remove_files();
    }
    let _ = std::fs::remove_dir_all(&dir);
    r.detection_ms_mean = if r.detected_kills > 0 { det_sum / r.detected_kills as f64 } else { 0.0 };
    r.wall_s = t0.elapsed().as_secs_f64();
    Ok(r)
}

/// Whether a directory tree holds directories only (never following links).
fn holds_no_file(dir: &std::path::Path) -> bool {
    let Ok(rd) = std::fs::read_dir(dir) else { return false };
    rd.flatten().all(|e| e.file_type().is_ok_and(|t| t.is_dir()) && holds_no_file(&e.path()))
}
