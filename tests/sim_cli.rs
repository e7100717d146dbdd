//! End-to-end tests of `columba sim`: the real binary, real files, real exit codes.
mod common;
use common::{edit, head_on_pair};
use std::process::Command;

fn columba() -> Command {
    Command::new(env!("CARGO_BIN_EXE_columba"))
}

#[test]
fn paper_json_has_every_key_and_is_deterministic() {
    let run = || {
        let out = columba().args(["sim", "--scenario", "paper", "--seed", "1", "--json"]).output().unwrap();
        assert!(out.status.code().is_some());
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let a = run();
    for key in [
        "scenario",
        "seed",
        "n_uavs",
        "arrived",
        "arrived_count",
        "arrival_time_s",
        "min_separation_m",
        "collisions",
        "min_clearance_m",
        "penetrations",
        "order_mean",
        "order_min",
        "hierarchical_share",
        "temp_target_activations",
        "ticks",
        "wall_s",
        "trajectory_hash",
    ] {
        assert!(a.get(key).is_some(), "missing key {key}");
    }
    assert_eq!(a["n_uavs"], 10);
    let b = run();
    assert_eq!(a["trajectory_hash"], b["trajectory_hash"]);
    assert_eq!(a["ticks"], b["ticks"]);
}

/// glibc picks the FMA builds of its sin, cos and atan2 at run time; with them switched off a
/// libm-based trajectory changed bits (`src/trig.rs`). The hash must not depend on the CPU's
/// features: every run below gives the same hash with glibc's FMA and AVX2 code paths off.
#[test]
fn the_trajectory_hash_does_not_depend_on_the_cpus_math_code_paths() {
    let dir = tempfile::tempdir().unwrap();
    let point_mass = dir.path().join("point-mass.toml");
    let paper = edit(&columba_paper(), "dynamics = \"fixed-wing\"", "dynamics = \"point-mass\"");
    assert!(paper.contains("point-mass"), "the paper scenario names its dynamics");
    std::fs::write(&point_mass, paper).unwrap();
    let runs: [&[&str]; 4] = [
        &["--scenario", "paper", "--seed", "3"],
        &["--scenario", "trap", "--seed", "1"],
        &["--scenario", "paper", "--controller", "olfati-saber"],
        &["--scenario", point_mass.to_str().unwrap()],
    ];
    for args in runs {
        let hash = |tunables: Option<&str>| {
            let mut cmd = columba();
            cmd.arg("sim").args(args).arg("--json");
            if let Some(t) = tunables {
                cmd.env("GLIBC_TUNABLES", t);
            }
            let out = cmd.output().unwrap();
            assert!(out.status.code().is_some_and(|c| c <= 1), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            v["trajectory_hash"].as_str().unwrap().to_string()
        };
        let plain = hash(None);
        let no_fma = hash(Some("glibc.cpu.hwcaps=-AVX2,-FMA,-AVX2_Usable,-FMA_Usable"));
        assert_eq!(plain, no_fma, "{args:?}");
    }
}

#[test]
fn default_seed_of_paper_arrives_clean_with_exit_zero() {
    let out = columba().args(["sim", "--json"]).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["arrived"], true);
    assert_eq!(v["collisions"], 0);
    assert_eq!(v["penetrations"], 0);
    assert_eq!(out.status.code(), Some(0));
}

/// `--threads T` cuts every tick's work over T threads: every summary field but the wall time is
/// the same for every T, with and without a lost UAV.
#[test]
fn every_thread_count_flies_the_same_run() {
    let run = |threads: &str, lose: &[&str]| {
        let out = columba()
            .args(["sim", "--scenario", "swarm30", "--seed", "3", "--json", "--threads", threads])
            .args(lose)
            .output()
            .unwrap();
        assert!(matches!(out.status.code(), Some(0 | 1)), "{}", String::from_utf8_lossy(&out.stderr));
        let mut v = serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap();
        v.as_object_mut().unwrap().remove("wall_s");
        v
    };
    for lose in [&[][..], &["--lose", "4@20"][..]] {
        let one = run("1", lose);
        for t in ["2", "3", "7"] {
            assert_eq!(run(t, lose), one, "--threads {t} {lose:?}");
        }
    }
    assert_ne!(run("1", &[])["trajectory_hash"], run("1", &["--lose", "4@20"])["trajectory_hash"]);
    let bad = columba().args(["sim", "--threads", "0"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn out_dir_holds_a_csv_per_tick_and_the_summary() {
    let dir = tempfile::tempdir().unwrap();
    let out = columba().args(["sim", "--scenario", "paper", "--seed", "2", "--out"]).arg(dir.path()).output().unwrap();
    assert!(out.status.code() == Some(0) || out.status.code() == Some(1));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap()).unwrap();
    let csv = std::fs::read_to_string(dir.path().join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(lines.next().unwrap().starts_with("tick,t,uav,x,y,z"));
    let rows = lines.count() as u64;
    assert_eq!(rows, summary["ticks"].as_u64().unwrap() * 10);
}

#[test]
fn a_broken_scenario_exits_2_with_one_line_naming_file_and_position() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    let paper = columba_paper();
    std::fs::write(&path, edit(&paper, "r_comm = 250.0", "r_comm = = 250.0")).unwrap();
    let out = columba().args(["sim", "--scenario"]).arg(&path).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    let line = paper.lines().position(|l| l.starts_with("r_comm")).unwrap() + 1;
    assert!(err.contains(&format!("bad.toml:{line}:")), "{err}");

    std::fs::write(&path, edit(&paper, "radius = 60.0", "radius = -60.0")).unwrap();
    let out = columba().args(["sim", "--scenario"]).arg(&path).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("cylinder[0]"), "{err}");

    let out = columba().args(["sim", "--scenario", "no-such-scenario"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = columba().args(["sim", "--bogus"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn a_file_cut_inside_a_character_is_refused_as_not_utf8() {
    let paper = columba_paper();
    let at = paper.find('§').expect("paper.toml holds a multi-byte character");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cut.toml");
    std::fs::write(&path, &paper.as_bytes()[..at + 1]).unwrap();
    let out = columba().args(["sim", "--scenario"]).arg(&path).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.starts_with("columba: error: ") && err.contains("not UTF-8"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
}

fn columba_paper() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper.toml")).unwrap()
}

mod fuzz {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, .. ProptestConfig::default() })]
        /// Random mutations of a scenario file through the real binary: always a clean exit code
        /// (0, 1 or 2), never a panic (101) or a signal; refusals say why on one line.
        #[test]
        fn mutated_files_never_panic_the_binary(cut in 0usize..6000, junk in "[ -~]{0,12}", line in 0usize..200) {
            // Bytes, not chars: a cut inside a multi-byte character is an input too.
            let paper = columba_paper();
            let mut lines: Vec<Vec<u8>> = paper.lines().map(|l| l.as_bytes().to_vec()).collect();
            let l = line % lines.len();
            let half = lines[l].len() / 2;
            lines[l].truncate(half);
            lines[l].extend_from_slice(junk.as_bytes());
            let mut text = lines.join(&b'\n');
            text.truncate(text.len().min(cut.max(text.len() / 2)));
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("m.toml");
            std::fs::write(&path, &text).unwrap();
            let mut cmd = columba();
            cmd.args(["sim", "--json", "--scenario"]).arg(&path);
            let out = cmd.output().unwrap();
            let code = out.status.code();
            prop_assert!(matches!(code, Some(0) | Some(1) | Some(2)), "exit {:?}: {}", code, String::from_utf8_lossy(&out.stderr));
            if code == Some(2) {
                let err = String::from_utf8_lossy(&out.stderr);
                prop_assert!(err.starts_with("columba: error: "), "{}", err);
                prop_assert_eq!(err.trim_end().lines().count(), 1);
            }
        }
    }
}

#[test]
fn generated_traps_of_every_shape_are_files_that_sim_flies() {
    let dir = tempfile::tempdir().unwrap();
    for shape in ["u", "v", "l", "canyon"] {
        let file = dir.path().join(format!("{shape}.toml"));
        let out = columba()
            .args(["scenario", "generate", "trap", "--shape", shape, "--seed", "4", "--out"])
            .arg(&file)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
        let text = std::fs::read_to_string(&file).unwrap();
        assert!(text.starts_with(&format!("# Generated by `columba scenario generate trap --shape {shape} --seed 4`")));
        // A short flight of it: the file loads and flies.
        let short = dir.path().join(format!("{shape}-short.toml"));
        std::fs::write(&short, edit(&text, "t_max = 300.0", "t_max = 5.0")).unwrap();
        let out = columba().args(["sim", "--json", "--scenario"]).arg(&short).output().unwrap();
        assert!(matches!(out.status.code(), Some(0 | 1)), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["scenario"], format!("gen-trap-{shape}-4"));
        assert_eq!(v["ticks"], 50);
    }
    let out = columba().args(["scenario", "generate", "forest", "--shape", "u", "--seed", "1"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn output_into_a_closed_pipe_ends_quietly_with_141() {
    let mut child = columba()
        .args(["sim", "--scenario", "paper", "--json"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before anything is printed.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(141), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.stderr.is_empty(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// Two UAVs flying head-on at one altitude with nothing else to steer them (no formation,
/// alignment or collision avoidance): with the safety rule they pass `safety_separation` apart
/// vertically, the lower id above; without its vertical resolution they collide.
#[test]
fn the_safety_rule_resolves_a_head_on_pair_vertically() {
    let s = head_on_pair();
    let dir = tempfile::tempdir().unwrap();
    let fly = |text: &str, name: &str| {
        let file = dir.path().join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let out_dir = dir.path().join(name);
        let out = columba()
            .arg("sim")
            .arg("--scenario")
            .arg(&file)
            .arg("--json")
            .arg("--out")
            .arg(&out_dir)
            .output()
            .unwrap();
        assert!(out.status.code().is_some(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let csv = std::fs::read_to_string(out_dir.join("trajectory.csv")).unwrap();
        let mut lines = csv.lines();
        let head: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
        let (uav, z) = (col("uav"), col("z"));
        let mut z_range = [(f64::INFINITY, f64::NEG_INFINITY); 2];
        for l in lines {
            let f: Vec<&str> = l.split(',').collect();
            let (i, z): (usize, f64) = (f[uav].parse().unwrap(), f[z].parse().unwrap());
            z_range[i] = (z_range[i].0.min(z), z_range[i].1.max(z));
        }
        (v, z_range)
    };
    let (on, z) = fly(&s, "on");
    assert_eq!(on["collisions"], 0, "{on}");
    // The whole separation by the closest approach.
    assert!(on["min_separation_m"].as_f64().unwrap() >= 12.0, "{on}");
    assert!(on["safety_overrides"].as_u64().unwrap() > 0, "{on}");
    assert!(z[0].1 > 103.0 && z[1].0 < 97.0, "UAV 0 climbs, UAV 1 descends: {z:?}");
    let (off, _) = fly(&edit(&s, "safety_separation = 12.0", "safety_separation = 0.0"), "off");
    assert!(off["collisions"].as_u64().unwrap() > 0, "{off}");
}

#[test]
fn sim_with_and_without_name_the_rules_as_compare_does() {
    let run = |extra: &[&str]| {
        let out = columba().args(["sim", "--scenario", "trap", "--json"]).args(extra).output().unwrap();
        assert!(out.status.code().is_some_and(|c| c <= 1), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let off = run(&[]);
    let on = run(&["--with", "safety"]);
    assert_eq!(off["safety_overrides"], 0);
    assert!(on["safety_overrides"].as_u64().unwrap() > 0, "{on}");
    assert_ne!(on["trajectory_hash"], off["trajectory_hash"]);
    let ablated = run(&["--without", "target_turn"]);
    assert_ne!(ablated["trajectory_hash"], off["trajectory_hash"]);
    for (flag, name) in [("--with", "warp_drive"), ("--without", "warp_drive")] {
        let out = columba().args(["sim", flag, name]).output().unwrap();
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(&format!("{flag}: unknown rule `warp_drive`")), "{err}");
    }
}
