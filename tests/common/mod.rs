//! Helpers shared by the end-to-end tests: the real binary, run ids, short scenarios, JSON output
//! and the checks that nothing of a run survives it (processes, /dev/shm files, sockets).
// Each test file uses a different subset.
#![allow(dead_code)]
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Mutex, MutexGuard};

/// The machine has two cores: the multi-process tests of one file run one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

pub fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The `columba` binary under test.
pub fn columba() -> Command {
    Command::new(env!("CARGO_BIN_EXE_columba"))
}

/// Starts `columba ARGS --scenario SCENARIO` with stdout and stderr piped, for a test that acts
/// while it runs.
pub fn spawn_on(args: &[&str], scenario: &Path) -> std::process::Child {
    columba()
        .args(args)
        .arg("--scenario")
        .arg(scenario)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits (at most 20 s) until the host of run `id` has claimed the id (its lock file exists).
pub fn wait_claimed(id: &str) {
    let lock = PathBuf::from(format!("/dev/shm/cb-{id}/run.lock"));
    let t0 = std::time::Instant::now();
    while !lock.exists() {
        assert!(t0.elapsed() < std::time::Duration::from_secs(20), "the run never claimed its id");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// A run id unique to this test process and `name` (run ids are at most 24 characters).
pub fn run_id(name: &str) -> String {
    let id = format!("t{}-{name}", std::process::id());
    assert!(id.len() <= 24, "run id {id} too long");
    id
}

/// `text` with the first `from` replaced by `to`; panics when `from` is not in it (a scenario
/// edit that silently matched nothing would test the unedited file).
pub fn edit(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "the scenario text has no `{from}` to replace");
    text.replacen(from, to, 1)
}

/// `paper` with a shorter time limit, as a file in `dir`.
pub fn short_paper(dir: &Path, t_max: f64) -> PathBuf {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper.toml")).unwrap();
    let text = edit(&text, "t_max = 300.0", &format!("t_max = {t_max:.1}"));
    let p = dir.join("short.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Two UAVs of type B flying head-on 400 m apart at 100 m, with nothing else steering them (no
/// cylinders, no formation, alignment or collision avoidance) and the safety rule on: only its
/// vertical resolution keeps them apart.
pub fn head_on_pair() -> String {
    let paper = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper.toml")).unwrap();
    let mut s = paper[..paper.find("[[cylinder]]").unwrap()].to_string();
    for (from, to) in [
        ("t_max = 300.0", "t_max = 30.0"),
        ("informed = [0, 1]", "informed = [0]"),
        (
            "  { count = 2, types = [\"A\"] },\n  { count = 4, types = [\"B\"] },\n  { count = 4, types = [\"C\"] },\n",
            "  { count = 2, types = [\"B\"] },\n",
        ),
        ("k_c = 300.0", "k_c = 0.0"),
        ("k_f = 0.1", "k_f = 0.0"),
        ("k_vn_e = 0.3", "k_vn_e = 0.0"),
        ("k_vn_h = 1.0", "k_vn_h = 0.0"),
        ("collision_lookahead = 0.5", "collision_lookahead = \"off\""),
        ("safety_margin = \"off\"", "safety_margin = 5.0"),
    ] {
        s = edit(&s, from, to);
    }
    s.push_str(
        "\n[[uav]]\nid = 0\npos = [0.0, 0.0, 100.0]\nspeed = 18.0\nheading = 0.0\n\n\
         [[uav]]\nid = 1\npos = [400.0, 0.0, 100.0]\nspeed = 18.0\nheading = 3.141592653589793\n",
    );
    s
}

/// The JSON object a command printed.
pub fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: stdout {:?} stderr {}", out.stdout, String::from_utf8_lossy(&out.stderr)))
}

/// The trajectory hash of `columba sim` on a scenario file.
pub fn sim_hash(scenario: &Path) -> String {
    let out = columba().args(["sim", "--json", "--scenario"]).arg(scenario).output().unwrap();
    json(&out)["trajectory_hash"].as_str().unwrap().to_string()
}

/// A run's losses as (UAV, detection path), in the order reported.
pub fn losses(v: &serde_json::Value) -> Vec<(u64, String)> {
    v["faults"]["losses"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| (l["uav"].as_u64().unwrap(), l["path"].as_str().unwrap().to_string()))
        .collect()
}

/// Whether a process runs (a zombie does not).
pub fn alive(pid: u64) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => !s.split(") ").nth(1).is_some_and(|r| r.starts_with('Z')),
        Err(_) => false,
    }
}

/// Files of the run left in /dev/shm: its prefix (iceoryx2 files, the uds socket) or its root.
pub fn leftovers(id: &str) -> Vec<String> {
    shm_matching(|n| n.starts_with(&format!("cb_{id}_")) || n == format!("cb-{id}"))
}

/// Names in /dev/shm for which `keep` holds.
pub fn shm_matching(keep: impl Fn(&str) -> bool) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| keep(n))
        .collect()
}

/// The command line of a process, one string per argument.
pub fn cmdline(pid: u32) -> Vec<String> {
    let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
    cmd.split(|b| *b == 0).filter(|a| !a.is_empty()).map(|a| String::from_utf8_lossy(a).into_owned()).collect()
}

/// Live processes with an argument equal to the run id (hosts, agents, ping-pong peers).
pub fn processes_of(id: &str) -> Vec<u32> {
    let mut out = vec![];
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        if alive(p as u64) && cmdline(p).iter().any(|a| a == id) {
            out.push(p);
        }
    }
    out
}

/// Live children of a process.
pub fn children_of(pid: u32) -> Vec<u32> {
    let mut out = vec![];
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        if let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat"))
            && let Some(rest) = stat.split(") ").nth(1)
            && !rest.starts_with('Z')
            && rest.split(' ').nth(1).and_then(|s| s.parse::<u32>().ok()) == Some(pid)
        {
            out.push(p);
        }
    }
    out
}

/// No process and no file of the run is left.
pub fn assert_nothing_left(id: &str) {
    assert_eq!(processes_of(id), Vec::<u32>::new(), "processes of {id} left behind");
    assert_eq!(leftovers(id), Vec::<String>::new(), "shared memory or sockets of {id} left behind");
}

/// Every agent process of a finished run is gone, and so are its files.
pub fn assert_clean_exit(v: &serde_json::Value, id: &str) {
    for a in v["agents"].as_array().unwrap().iter().filter(|a| !a["exit"].as_str().unwrap().starts_with("thread")) {
        // (Agents started by hand have no pid in the report.)
        if let Some(pid) = a["pid"].as_u64() {
            assert!(!alive(pid), "agent pid {pid} still alive");
        }
    }
    assert_nothing_left(id);
}
