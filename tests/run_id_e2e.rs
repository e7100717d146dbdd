//! End-to-end tests of a run's hold on its id: its root is its own (created with mode 0700, never
//! through a link) and a live run's id cannot be taken by a second run. Real host and agents; the
//! link and the foreign directory are planted, when the tests run as root (as CI does), by a child
//! that drops to `nobody` before it acts.
mod common;
use common::*;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::Stdio;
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
    let first = columba()
        .args(["run", "--json", "--run-id", &id, "--scenario"])
        .arg(&scn)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lock = Path::new(&root_of(&id)).join("run.lock");
    let t0 = Instant::now();
    while !lock.exists() {
        assert!(t0.elapsed() < Duration::from_secs(20), "the first run never claimed its id");
        std::thread::sleep(Duration::from_millis(20));
    }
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
