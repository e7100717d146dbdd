//! End-to-end tests of a run's hold on its id: its root is its own (created with mode 0700, never
//! through a link) and a live run's id cannot be taken by a second run. Real host and agents; the
//! link and the foreign directory are planted, when the tests run as root (as CI does), by a child
//! that drops to `nobody` before it acts.
mod common;
use common::*;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::time::{Duration, Instant};

const NOBODY: u32 = 65534;

fn root_of(id: &str) -> String {
    format!("/dev/shm/cb-{id}")
}

/// Runs `argv` as `nobody` when this process is root, else as this user.
fn as_other_user(argv: &[&str]) {
    let mut c = std::process::Command::new(argv[0]);
    c.args(&argv[1..]);
    if columba_os::euid() == 0 {
        c.uid(NOBODY).gid(NOBODY);
    }
    assert!(c.status().unwrap().success(), "{argv:?}");
}

#[test]
fn a_second_run_with_a_live_runs_id_refuses_and_touches_nothing() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 30.0);
    let id = run_id("same-id");
    let first = spawn_on(&["run", "--json", "--run-id", &id], &scn);
    wait_claimed(&id);
    let second = columba().args(["run", "--json", "--run-id", &id, "--scenario"]).arg(&scn).output().unwrap();
    assert_eq!(second.status.code(), Some(3));
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(err.contains("in use by a live run"), "{err}");
    let out = first.wait_with_output().unwrap();
    let v = json(&out);
    assert!(losses(&v).is_empty(), "the second run broke the first: {}", v["faults"]);
    assert_eq!(v["trajectory_hash"].as_str().unwrap(), sim_hash(&scn));
    assert_clean_exit(&v, &id);
}

#[test]
fn a_root_planted_as_a_link_or_by_another_user_is_refused_and_its_files_survive() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 2.0);
    // A directory of the other user's, with a file in it, and a link to it where the run's root goes.
    // (In /dev/shm too, so that it can become a root itself below.)
    let target = std::path::PathBuf::from(format!("/dev/shm/columba-planted-{}", std::process::id()));
    let t = target.to_str().unwrap();
    as_other_user(&["mkdir", "-m", "0777", t]);
    as_other_user(&["touch", &format!("{t}/keep")]);
    let id = run_id("link-root");
    as_other_user(&["ln", "-s", t, &root_of(&id)]);
    let out = columba().args(["run", "--json", "--run-id", &id, "--scenario"]).arg(&scn).output().unwrap();
    assert_eq!(out.status.code(), Some(3));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("symbolic link"), "{err}");
    assert!(target.join("keep").exists(), "the link's target lost its files");
    assert_eq!(std::fs::read_dir(&target).unwrap().count(), 1, "the run wrote into the link's target");
    std::fs::remove_file(root_of(&id)).unwrap();
    if columba_os::euid() == 0 {
        // The other user's directory itself as the root.
        let id = run_id("foreign-root");
        std::fs::rename(&target, root_of(&id)).unwrap();
        let out = columba().args(["run", "--json", "--run-id", &id, "--scenario"]).arg(&scn).output().unwrap();
        assert_eq!(out.status.code(), Some(3));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(&format!("belongs to uid {NOBODY}")), "{err}");
        assert!(Path::new(&root_of(&id)).join("keep").exists(), "the other user's file was removed");
        std::fs::remove_dir_all(root_of(&id)).unwrap();
    } else {
        std::fs::remove_dir_all(&target).unwrap();
    }
}

/// The descriptor (in process `pid`) of the tick gate's memory, once the host made it.
fn gate_fd_of(pid: u32, within: Duration) -> Option<String> {
    let t0 = Instant::now();
    while t0.elapsed() < within {
        for e in std::fs::read_dir(format!("/proc/{pid}/fd")).into_iter().flatten().flatten() {
            if std::fs::read_link(e.path()).is_ok_and(|l| l.to_string_lossy().contains("memfd:columba-gate")) {
                return Some(e.path().display().to_string());
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

#[test]
fn the_tick_gate_has_no_file_and_cannot_be_truncated_under_the_host() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 30.0);
    let id = run_id("sealed");
    let run = spawn_on(&["run", "--json", "--wake", "gate", "--run-id", &id], &scn);
    let gate = gate_fd_of(run.id(), Duration::from_secs(20)).expect("the host made a tick gate");
    assert!(shm_matching(|f| f.contains(&id) && f.contains("gate")).is_empty(), "the gate is not a file");
    // Truncated or grown through /proc by this user (root in CI): refused by the seals.
    let f = std::fs::OpenOptions::new().read(true).write(true).open(&gate).unwrap();
    assert!(f.set_len(0).is_err(), "the gate's size is sealed");
    assert!(f.set_len(1 << 20).is_err(), "the gate's size is sealed");
    drop(f);
    if columba_os::euid() == 0 {
        let st = std::process::Command::new("truncate").args(["-s", "0", &gate]).uid(NOBODY).gid(NOBODY).status();
        assert!(!st.unwrap().success(), "another user cannot even open the gate");
    }
    let out = run.wait_with_output().unwrap();
    let v = json(&out);
    assert_eq!(v["wake"], "gate");
    assert!(losses(&v).is_empty(), "{}", v["faults"]);
    assert_eq!(v["trajectory_hash"].as_str().unwrap(), sim_hash(&scn));
    assert_clean_exit(&v, &id);
}

#[test]
fn iceoryx2s_management_file_is_its_users_only_and_a_planted_one_is_refused() {
    use std::os::unix::fs::PermissionsExt;
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 30.0);
    let id = run_id("mgmt");
    let prefix = format!("cb_{id}_");
    let run = spawn_on(&["run", "--json", "--run-id", &id], &scn);
    // While the run flies, its management file (iceoryx2 makes it 0666) is the user's only.
    let t0 = Instant::now();
    let name = loop {
        let mgmt = shm_matching(|f| f.starts_with(&prefix) && f.ends_with(".global_mgmt"));
        let path = mgmt.first().map(|f| format!("/dev/shm/{f}"));
        if let Some(p) = path.filter(|p| std::fs::metadata(p).is_ok_and(|m| m.permissions().mode() & 0o777 == 0o600)) {
            break p;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "no owner-only management file: {mgmt:?}");
        std::thread::sleep(Duration::from_millis(5));
    };
    let out = run.wait_with_output().unwrap();
    assert!(losses(&json(&out)).is_empty());
    assert_nothing_left(&id);
    if columba_os::euid() != 0 {
        return;
    }
    // Planted with garbage by another user for a run id it knows: refused, and left alone.
    let other = run_id("mgmt-planted");
    let planted = name.replace(&prefix, &format!("cb_{other}_"));
    as_other_user(&["sh", "-c", &format!("printf garbage > {planted}")]);
    let out = columba().args(["run", "--json", "--run-id", &other, "--scenario"]).arg(&scn).output().unwrap();
    assert_eq!(out.status.code(), Some(3));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("management file") && err.contains(&format!("uid {NOBODY}")), "{err}");
    assert_eq!(std::fs::read(&planted).unwrap(), b"garbage", "the planted file was touched");
    std::fs::remove_file(&planted).unwrap();
    assert_nothing_left(&other);
}
