//! End-to-end tests of the comparative simulation: `columba compare` (keys of the JSON rows),
//! `columba plot` (figures from a real run directory and a compare directory), and the
//! Olfati-Saber baseline flown by real agent processes in lockstep (same bits as `columba sim`).
mod common;
use common::*;

const KEYS: &[&str] = &[
    "controller",
    "rules",
    "scenario",
    "runs",
    "clean_rate",
    "arrival_rate",
    "arrival_time_mean_s",
    "arrival_time_sd_s",
    "collision_runs",
    "min_separation_m",
    "penetration_runs",
    "unarrived_runs",
    "min_clearance_m",
    "order_mean",
    "order_min",
    "hierarchical_share",
    "temp_target_activations",
    "safety_overrides",
    "control_effort_mean",
];

#[test]
fn compare_json_has_every_key_for_pigeon_and_olfati_saber() {
    let _g = serial();
    let out = columba()
        .args(["compare", "--scenario", "paper", "--seeds", "2", "--controllers", "pigeon,olfati-saber", "--json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json(&out);
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for (row, name) in rows.iter().zip(["pigeon", "olfati-saber"]) {
        for k in KEYS {
            assert!(row.get(*k).is_some(), "{name}: no key {k} in {row}");
        }
        assert_eq!(row["controller"], name);
        assert_eq!(row["rules"], "scale");
        assert_eq!(row["scenario"], "paper");
        assert_eq!(row["runs"], 2);
        assert!(row["control_effort_mean"].as_f64().unwrap() > 0.0);
    }
    assert_eq!(rows[0]["clean_rate"], 1.0, "pigeon flies paper cleanly on seeds 1 and 2");
    assert_eq!(rows[1]["hierarchical_share"], 0.0, "the baseline has no modes");
    // Deterministic whatever the threads.
    let again = columba()
        .args(["compare", "--seeds", "2", "--controllers", "pigeon,olfati-saber", "--json", "--threads", "1"])
        .output()
        .unwrap();
    assert_eq!(json(&again), v);
}

#[test]
fn compare_with_safety_turns_the_rule_on_and_counts_its_overrides() {
    let _g = serial();
    // A generated U in which the defaults fly into the wall on two of seeds 1..3.
    let dir = tempfile::tempdir().unwrap();
    let u = dir.path().join("u.toml");
    let out = columba()
        .args(["scenario", "generate", "trap", "--shape", "u", "--seed", "6", "--out", u.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let run = |extra: &[&str]| {
        let mut args = vec!["compare", "--scenario", u.to_str().unwrap(), "--seeds", "3", "--controllers", "pigeon"];
        args.push("--json");
        args.extend_from_slice(extra);
        let out = columba().args(&args).output().unwrap();
        assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
        json(&out)[0].clone()
    };
    let off = run(&[]);
    assert_eq!(off["safety_overrides"], 0.0, "off by default");
    assert!(off["penetration_runs"].as_u64().unwrap() > 0, "{off}");
    let on = run(&["--with", "safety"]);
    assert_eq!(on["rules"], "scale-with-safety");
    assert!(on["safety_overrides"].as_f64().unwrap() > 0.0, "{on}");
    assert_eq!(on["penetration_runs"], 0, "{on}");
    let out = columba().args(["compare", "--seeds", "1", "--with", "warp_drive"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--with: unknown rule `warp_drive` (one of safety)"), "{err}");
}

#[test]
fn compare_lose_option_is_checked_and_recorded() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 40.0);
    let out = columba()
        .args(["compare", "--seeds", "1", "--controllers", "pigeon", "--json", "--lose", "0@10", "--scenario"])
        .arg(&scn)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(json(&out)[0]["lost"], serde_json::json!(["0@10"]));
    let bad = columba().args(["compare", "--seeds", "1", "--lose", "10@5"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    let bad = columba().args(["sim", "--lose", "0"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn plot_writes_the_pngs_of_a_run_directory_and_of_a_compare_directory() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 60.0);
    let run = dir.path().join("run");
    let out =
        columba().args(["sim", "--lose", "1@30", "--out"]).arg(&run).arg("--scenario").arg(&scn).output().unwrap();
    assert!(run.join("trajectory.csv").exists(), "{}", String::from_utf8_lossy(&out.stderr));
    let figs = dir.path().join("figs");
    let out = columba().args(["plot", "--out"]).arg(&figs).arg(&run).output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    for name in ["trajectories", "distance", "order", "separation"] {
        let p = figs.join(format!("{name}.png"));
        let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name} is a PNG");
        assert!(bytes.len() > 5_000, "{name}: {} bytes", bytes.len());
    }
    let cmp = dir.path().join("cmp");
    let out = columba()
        .args(["compare", "--seeds", "1", "--controllers", "pigeon,egalitarian", "--out"])
        .arg(&cmp)
        .arg("--scenario")
        .arg(&scn)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let out = columba().args(["plot", "--format", "svg"]).arg(&cmp).output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let svg = std::fs::read_to_string(cmp.join("compare.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("pigeon"));
    let out = columba().args(["plot"]).arg(dir.path()).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "neither a run nor a compare directory");
}

#[test]
fn lockstep_run_of_olfati_saber_matches_sim_bit_for_bit() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 40.0);
    let id = format!("t{}-olfati", std::process::id());
    let run = columba()
        .args(["run", "--controller", "olfati-saber", "--json", "--run-id", &id, "--scenario"])
        .arg(&scn)
        .output()
        .unwrap();
    let v = json(&run);
    assert_eq!(v["controller"], "olfati-saber");
    let sim = json(
        &columba().args(["sim", "--controller", "olfati-saber", "--json", "--scenario"]).arg(&scn).output().unwrap(),
    );
    assert_eq!(v["trajectory_hash"], sim["trajectory_hash"]);
    assert_eq!(v["ticks"], sim["ticks"]);
    assert_eq!(v["control_effort_mean"], sim["control_effort_mean"]);
}
