//! Two machines over Zenoh: the host runs in one network namespace and its agents in another,
//! joined by a veth pair with addresses of a private test range that exist inside those two
//! namespaces only. A lockstep run gives `columba sim`'s trajectory, a realtime run flies without
//! losses. Needs root (`ip netns`); where namespaces cannot be made, the test says so and skips.
mod common;
use common::*;
use std::process::{Child, Command, Stdio};

/// Two namespaces joined by a veth pair, removed on drop.
struct Pair {
    host: String,
    agents: String,
}

const HOST_ADDR: &str = "10.231.7.1";
const AGENT_ADDR: &str = "10.231.7.2";

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip").args(args).output().map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
    }
}

impl Pair {
    fn new(tag: &str) -> Result<Pair, String> {
        let p = Pair { host: format!("cbh-{tag}"), agents: format!("cba-{tag}") };
        ip(&["netns", "add", &p.host])?;
        ip(&["netns", "add", &p.agents])?;
        let (vh, va) = (format!("vh{tag}"), format!("va{tag}"));
        ip(&["link", "add", &vh, "netns", &p.host, "type", "veth", "peer", "name", &va, "netns", &p.agents])?;
        for (ns, dev, addr) in [(&p.host, &vh, HOST_ADDR), (&p.agents, &va, AGENT_ADDR)] {
            ip(&["-n", ns, "addr", "add", &format!("{addr}/30"), "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(p)
    }

    /// `columba ARGS` inside namespace `ns`.
    fn columba_in(&self, ns: &str, args: &[&str]) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns, env!("CARGO_BIN_EXE_columba")]).args(args);
        c
    }
}

impl Drop for Pair {
    fn drop(&mut self) {
        // Deleting a namespace deletes the veth end inside it, and with it the pair.
        let _ = ip(&["netns", "del", &self.host]);
        let _ = ip(&["netns", "del", &self.agents]);
    }
}

/// Flies `scn` with the host in one namespace and ten agents in the other; the host's JSON.
fn fly(pair: &Pair, id: &str, scn: &std::path::Path, mode: &[&str]) -> serde_json::Value {
    let listen = format!("tcp/{HOST_ADDR}:7447");
    let mut args = vec!["host", "--agents", "external", "--transport", "zenoh", "--listen", &listen];
    args.extend(["--run-id", id, "--json", "--scenario", scn.to_str().unwrap()]);
    args.extend(mode);
    let host = pair.columba_in(&pair.host, &args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    wait_claimed(id);
    let agents: Vec<Child> = (0..10)
        .map(|u| {
            let u = u.to_string();
            pair.columba_in(
                &pair.agents,
                &["agent", "--transport", "zenoh", "--connect", &listen, "--run", id, "--uav", &u],
            )
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
        })
        .collect();
    let out = host.wait_with_output().unwrap();
    for (u, a) in agents.into_iter().enumerate() {
        let o = a.wait_with_output().unwrap();
        assert!(o.status.success(), "agent {u}: {}", String::from_utf8_lossy(&o.stderr));
    }
    json(&out)
}

#[test]
fn a_host_and_its_agents_in_two_network_namespaces() {
    let _g = serial();
    let pair = match Pair::new(&std::process::id().to_string()) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("skipped: no network namespaces here ({e}); this test needs root and `ip netns`");
            return;
        }
    };
    // The agents' namespace reaches the host only over the veth pair.
    assert!(
        pair.columba_in(&pair.agents, &["--version"]).status().unwrap().success(),
        "the binary runs in the namespace"
    );
    let dir = tempfile::tempdir().unwrap();
    let scn = short_paper(dir.path(), 40.0);

    let id = run_id("nsl");
    let v = fly(&pair, &id, &scn, &[]);
    assert_eq!(v["transport"], "zenoh");
    assert_eq!(v["trajectory_hash"].as_str().unwrap(), sim_hash(&scn), "lockstep across the namespaces = sim");
    assert!(v["faults"]["losses"].as_array().unwrap().is_empty(), "{}", v["faults"]);
    assert_nothing_left(&id);

    let id = run_id("nsr");
    let v = fly(&pair, &id, &scn, &["--mode", "realtime", "--realtime-factor", "4"]);
    assert_eq!(v["mode"], "realtime");
    assert!(v["faults"]["losses"].as_array().unwrap().is_empty(), "{}", v["faults"]);
    let rt = &v["latency"]["round_trip"];
    assert!(rt["count"].as_u64().unwrap() > 1000, "{rt}");
    assert_nothing_left(&id);
}
