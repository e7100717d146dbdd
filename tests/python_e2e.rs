//! The Python agent package (`agents/python`, docs/python.md) against the real host: its payload
//! layouts against the Rust definitions, its own unit tests, and its demo agent flying UAV 0 of a
//! run whose other agents the host spawns. The package is installed into a virtual environment
//! (`COLUMBA_PYTHON` names its python; otherwise one is made under the target directory).
mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

const PACKAGE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/agents/python");

/// Exits 0 when every module of the installed `columba_agent` is the one in the source tree
/// `sys.argv[1]`.
const INSTALLED_IS_THE_SOURCE: &str = "\
import columba_agent, filecmp, os, sys
src = os.path.join(sys.argv[1], 'columba_agent')
inst = os.path.dirname(columba_agent.__file__)
mods = [f for f in os.listdir(src) if f.endswith('.py')]
sys.exit(any(not filecmp.cmp(os.path.join(src, f), os.path.join(inst, f), shallow=False) for f in mods))
";

/// A python with the package (and PyPI `iceoryx2`) installed.
fn python() -> &'static Path {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        if let Some(p) = std::env::var_os("COLUMBA_PYTHON") {
            return PathBuf::from(p);
        }
        let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("columba-pyenv");
        let py = venv.join("bin/python");
        let ok = |c: &mut Command| c.status().is_ok_and(|s| s.success());
        let pip = |extra: &[&str]| {
            let mut c = Command::new(&py);
            c.args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check"]).args(extra).arg(PACKAGE);
            assert!(ok(&mut c), "pip install {extra:?} {PACKAGE}");
        };
        if !ok(Command::new(&py).args(["-c", "import columba_agent, iceoryx2"])) {
            assert!(ok(Command::new("python3").arg("-m").arg("venv").arg(&venv)), "python3 -m venv {}", venv.display());
            pip(&[]);
        } else if !ok(Command::new(&py).args(["-c", INSTALLED_IS_THE_SOURCE, PACKAGE])) {
            // An install from an older source tree (say, another wire version): this tree's.
            pip(&["--no-deps", "--force-reinstall"]);
        }
        py
    })
}

#[test]
fn the_python_payloads_have_the_rust_layouts_field_by_field() {
    // The wire module is plain ctypes: any python3 reads it from the source tree.
    let out = Command::new("python3")
        .args(["-m", "columba_agent.layout"])
        .env("PYTHONPATH", PACKAGE)
        .output()
        .expect("python3");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let py: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rust = columba_model::layout::payloads();
    assert_eq!(py.as_object().unwrap().len(), rust.len(), "the same types on both sides: {py}");
    for l in &rust {
        let p = &py[l.rust];
        assert!(p.is_object(), "{} has no Python mirror", l.rust);
        assert_eq!(p["type_name"], l.type_name, "{}", l.rust);
        assert_eq!(
            (p["size"].as_u64(), p["align"].as_u64()),
            (Some(l.size as u64), Some(l.align as u64)),
            "{}",
            l.rust
        );
        let fields: Vec<(String, u64, u64)> = p["fields"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| (f[0].as_str().unwrap().to_string(), f[1].as_u64().unwrap(), f[2].as_u64().unwrap()))
            .collect();
        let want: Vec<(String, u64, u64)> =
            l.fields.iter().map(|&(n, o, s)| (n.to_string(), o as u64, s as u64)).collect();
        assert_eq!(fields, want, "{}: fields (name, offset, size)", l.rust);
    }
}

#[test]
fn the_python_package_passes_its_own_tests() {
    let _g = serial();
    let out = Command::new(python())
        .args(["-m", "unittest", "discover", "-s", "tests"])
        .current_dir(PACKAGE)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
}

/// The host of a short `paper` run whose agent 0 is external, and the Python demo flying UAV 0
/// with `demo_args`: the demo's exit status and stderr, the host's report and log.
fn fly_python(id: &str, demo_args: &[&str]) -> (Option<i32>, String, serde_json::Value, String) {
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 4.0);
    let host = spawn_on(&["run", "--json", "--run-id", id, "--external-agents", "0"], &scn);
    wait_claimed(id);
    let demo = Command::new(python())
        .args(["-m", "columba_agent.demo", "--run", id, "--uav", "0"])
        .args(demo_args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let d = demo.wait_with_output().unwrap();
    let out = host.wait_with_output().unwrap();
    let v = json(&out);
    assert_clean_exit(&v, id);
    (
        d.status.code(),
        String::from_utf8_lossy(&d.stderr).into_owned(),
        v,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_python_agent_flies_uav_0_beside_the_hosts_agents_and_stops_cleanly() {
    let _g = serial();
    let id = run_id("pyfly");
    let (code, err, v, log) = fly_python(&id, &[]);
    assert_eq!(code, Some(0), "demo: {err}\nhost: {log}");
    assert_eq!(v["faults"]["rejected"].as_object().unwrap().len(), 0, "{}", v["faults"]);
    assert_eq!(v["faults"]["losses"].as_array().unwrap().len(), 0, "{}", v["faults"]);
    let ticks = v["ticks"].as_u64().unwrap();
    assert!(ticks > 0, "{v}");
    let a0 = &v["agents"][0];
    assert_eq!(
        (a0["exit"].as_str(), a0["pid"].is_null(), a0["transport"].as_str()),
        (Some("external"), true, Some("iceoryx2"))
    );
    for leg in ["compute", "round_trip"] {
        assert_eq!(a0["latency"][leg]["count"].as_u64(), Some(ticks), "{a0}");
        assert!(a0["latency"][leg]["p50_us"].as_f64().unwrap() > 0.0, "{a0}");
    }
    for a in &v["agents"].as_array().unwrap()[1..] {
        assert_eq!(a["exit"], "exit 0", "{a}");
    }
}

#[test]
fn a_bad_python_command_comes_back_to_the_agent_with_its_reason() {
    let _g = serial();
    let id = run_id("pybad");
    let (code, err, v, log) = fly_python(&id, &["--bad", "out-of-limits", "--bad-at", "10"]);
    assert_eq!(code, Some(0), "demo: {err}\nhost: {log}");
    assert_eq!(v["faults"]["rejected"], serde_json::json!({"out-of-limits": 1}), "{}", v["faults"]);
    let d = &v["faults"]["rejected_detail"][0];
    assert_eq!((d["uav"].as_u64(), d["tick"].as_u64(), d["field"].as_str()), (Some(0), Some(10), Some("h_c")), "{d}");
    // What the agent was told: reason, UAV, tick, field and the range.
    let told = err.lines().find(|l| l.contains("rejected")).unwrap_or_else(|| panic!("demo said: {err}"));
    for part in ["out-of-limits", "UAV 0", "tick 10", "h_c"] {
        assert!(told.contains(part), "{told}");
    }
    assert!(log.contains("rejected a command of UAV 0 (agent 0) at tick 10: out-of-limits: h_c"), "{log}");
}
