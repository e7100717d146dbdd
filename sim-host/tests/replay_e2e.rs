//! Runs with faults, over real agent processes and iceoryx2, replay in process bit for bit from
//! the host's control log (`HostReport::control_log`, `columba_world::replay::run_logged`): the
//! same trajectory hash and, after every tick, the same bits of every UAV.
//!
//! The host spawns its agents as this test binary (`TEST agent ARGS`, the arguments the host gives
//! `columba agent`): host and agents are this tree's code, and nothing else must be built first.
//! A plain `main` (no test harness) runs the tests one after the other, or those whose name
//! contains an argument.
use columba_host::faults::{Kill, Restart, RestartPolicy};
use columba_host::{Agents, HostConfig, HostReport, Mode, Transport, UavFate, Wake};
use columba_transport::Wait;
use columba_transport::ipc::RunSpace;
use columba_world::replay::{ControlEvent, ControlLog, LostFlag, run_logged, uav_fingerprint};
use columba_world::{Variant, World};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("agent") {
        std::process::exit(agent(&args[2..]));
    }
    let filters: Vec<&String> = args[1..].iter().filter(|a| !a.starts_with('-')).collect();
    let tests: [(&str, fn()); 3] = [
        ("a_killed_agent_restarted_replays_bit_for_bit", a_killed_agent_restarted_replays_bit_for_bit),
        ("a_killed_agent_lost_for_good_replays_bit_for_bit", a_killed_agent_lost_for_good_replays_bit_for_bit),
        ("a_realtime_run_replays_bit_for_bit", a_realtime_run_replays_bit_for_bit),
    ];
    if args.iter().any(|a| a == "--list") {
        for (name, _) in tests {
            println!("{name}: test");
        }
        return;
    }
    let mut ran = 0;
    for (name, test) in tests {
        if !filters.is_empty() && !filters.iter().any(|f| name.contains(f.as_str())) {
            continue;
        }
        println!("test {name} ...");
        test();
        println!("test {name} ... ok");
        ran += 1;
    }
    println!("test result: ok. {ran} passed");
}

/// `columba agent` as the host spawns it, over iceoryx2.
fn agent(args: &[String]) -> i32 {
    let get = |flag: &str| args.iter().position(|a| a == flag).and_then(|k| args.get(k + 1)).cloned();
    let run = get("--run").expect("--run");
    let agent: usize = get("--agent").expect("--agent").parse().unwrap();
    let (lo, hi) = get("--uavs").expect("--uavs").split_once('-').map(|(a, b)| (a.to_string(), b.to_string())).unwrap();
    let (lo, hi): (usize, usize) = (lo.parse().unwrap(), hi.parse().unwrap());
    assert_eq!(get("--transport").as_deref(), Some("iceoryx2"), "only iceoryx2 agents here");
    assert_eq!(get("--wait").as_deref(), Some("block"), "only blocking agents here");
    let hex = std::env::var(columba_transport::ipc::SECRET_ENV).expect("the run's secret");
    let cfg = columba_agent::AgentConfig {
        space: RunSpace::new(&run).unwrap(),
        agent,
        uavs: (lo..=hi).collect(),
        wait: Wait::Block,
        incarnation: get("--incarnation").map_or(0, |s| s.parse().unwrap()),
        incarnation_from_host: false,
        open_timeout: Duration::from_secs(10),
        watchdog: Duration::from_millis(250),
        misbehave: None,
        spawned: args.iter().any(|a| a == "--spawned"),
        secret: columba_transport::ipc::parse_secret(&hex).expect("a run secret"),
        threads: get("--threads").map_or(1, |s| s.parse().unwrap()),
    };
    match columba_agent::run(&cfg) {
        Ok(_) => 0,
        Err(e) if e.is::<columba_transport::link::PortsTaken>() => columba_transport::link::EXIT_PORTS_TAKEN,
        Err(e) => {
            eprintln!("test agent {agent}: {e:#}");
            1
        }
    }
}

/// `paper` for `t_max` s over iceoryx2, one process per UAV, agent 3 killed at t = 20 s.
fn config(t_max: f64, mode: Mode, restart: RestartPolicy) -> HostConfig {
    let mut scenario = columba_world::scenario::load("paper").unwrap();
    scenario.mission.t_max = t_max;
    HostConfig {
        scenario,
        seed: 1,
        variant: Variant::Pigeon,
        mode,
        wait: Wait::Block,
        transport: Transport::Iceoryx2,
        wake: Wake::Gate,
        uavs_per_agent: 1,
        agents: Agents::Spawn { exe: std::env::current_exe().unwrap() },
        space: RunSpace::generate(),
        tick_timeout: Duration::from_millis(2000),
        ready_timeout: Duration::from_secs(20),
        warmup_ticks: 0,
        kills: vec![Kill { uav: 3, t: 20.0 }],
        chaos: None,
        restart: Restart { policy: restart, max_restarts: 3, backoff: Duration::ZERO },
        misbehave: vec![],
        placement: columba_host::placement::PlacementPolicy::None,
        host_threads: 1,
        agent_threads: 1,
        zenoh: Default::default(),
        remote_agents: Vec::new(),
        spawn_remote: false,
        zenoh_launcher: Vec::new(),
        external_agents: Vec::new(),
    }
}

/// Every UAV's fingerprint after every tick.
type Ticks = Vec<Vec<u64>>;

fn fingerprints(w: &World) -> Vec<u64> {
    (0..w.n_uavs()).map(|i| uav_fingerprint(w, i)).collect()
}

/// Flies `cfg` (each tick `slow(world)` long longer in wall time, which changes no bit), with
/// every tick's fingerprints.
fn fly(cfg: &HostConfig, slow: impl Fn(&World) -> Duration) -> (HostReport, Ticks) {
    let mut seen = Vec::new();
    let r = columba_host::run(cfg, Arc::new(AtomicBool::new(false)), |w| {
        seen.push(fingerprints(w));
        std::thread::sleep(slow(w));
    })
    .unwrap();
    assert!(cfg.space.leftovers().is_empty(), "files left: {:?}", cfg.space.leftovers());
    (r, seen)
}

/// `run_logged` with the report's control log flies the host's bits, tick by tick, UAV by UAV;
/// the run without the log does not (the faults changed the flight).
fn replays(cfg: &HostConfig, r: &HostReport, host: &Ticks) {
    let log = &r.control_log;
    let mut tick = 0;
    let mut first = None;
    let stop = AtomicBool::new(false);
    let s = run_logged(&cfg.scenario, cfg.seed, cfg.variant, log, &stop, |w| {
        let now = fingerprints(w);
        if first.is_none() {
            match host.get(tick).map(|h| now.iter().zip(h).position(|(a, b)| a != b)) {
                Some(None) => {}
                Some(Some(i)) => {
                    let related: Vec<u32> = w.neighbours(i).map(|j| j as u32).collect();
                    first = Some(format!("tick {tick}, UAV {i}: {}", log.blame(tick as u64, i as u32, &related)));
                }
                None => first = Some(format!("tick {tick}: beyond the host's {} ticks", host.len())),
            }
        }
        tick += 1;
    })
    .unwrap();
    assert_eq!(first, None, "the replay differs; log: {log:#?}");
    assert_eq!(tick, host.len(), "ticks replayed");
    assert_eq!(s.trajectory_hash, r.summary.trajectory_hash);
    assert_eq!(s.ticks, r.summary.ticks);
    let plain = columba_world::sim::run(&cfg.scenario, cfg.seed, cfg.variant, 1, &[], |_| {}).unwrap();
    assert_ne!(plain.trajectory_hash, r.summary.trajectory_hash, "the faults changed nothing");
}

/// The log's lost flags of `uav`: (tick, lost).
fn flags(log: &ControlLog, uav: u32) -> Vec<(u64, bool)> {
    log.events
        .iter()
        .filter_map(|e| match e {
            ControlEvent::LostFlag(LostFlag { tick, uav: u, lost, .. }) if *u == uav => Some((*tick, *lost)),
            _ => None,
        })
        .collect()
}

fn a_killed_agent_restarted_replays_bit_for_bit() {
    let cfg = config(30.0, Mode::Lockstep, RestartPolicy::OnFailure);
    // While UAV 3 is lost, slower ticks: its agent is back before the end.
    let (r, host) = fly(&cfg, |w| if w.is_lost(3) { Duration::from_millis(5) } else { Duration::ZERO });
    assert_eq!((r.faults.losses.len(), r.faults.restarts.len()), (1, 1), "{:?}", r.faults);
    assert_eq!(r.faults.outcomes[0].state, UavFate::Restarted);
    let f = flags(&r.control_log, 3);
    assert!(f.len() == 2 && f[0].0 >= 200 && f[0].1 && f[1].0 > f[0].0 && !f[1].1, "{:#?}", r.control_log);
    assert!(r.control_log.events.iter().all(|e| e.uav() == 3), "{:#?}", r.control_log);
    eprintln!("  control log: {} events: {:?}", r.control_log.len(), summary(&r.control_log));
    replays(&cfg, &r, &host);
}

fn a_killed_agent_lost_for_good_replays_bit_for_bit() {
    let cfg = config(30.0, Mode::Lockstep, RestartPolicy::Never);
    let (r, host) = fly(&cfg, |_| Duration::ZERO);
    assert_eq!((r.faults.losses.len(), r.faults.restarts.len()), (1, 0), "{:?}", r.faults);
    // Flagged lost once, at or after tick 200, and nothing else.
    let f = flags(&r.control_log, 3);
    assert!(f.len() == 1 && f[0].0 >= 200 && f[0].1, "{:#?}", r.control_log);
    assert_eq!(r.control_log.len(), 1, "{:#?}", r.control_log);
    replays(&cfg, &r, &host);
}

fn a_realtime_run_replays_bit_for_bit() {
    // 20 simulated seconds per wall second: a 5 ms control period, late commands likely on two
    // cores; the kill and restart as above.
    let cfg = config(30.0, Mode::Realtime { factor: 20.0 }, RestartPolicy::OnFailure);
    let (r, host) = fly(&cfg, |_| Duration::ZERO);
    assert!(!r.faults.losses.is_empty(), "{:?}", r.faults);
    eprintln!(
        "  control log: {} events: {:?}; realtime: {:?}",
        r.control_log.len(),
        summary(&r.control_log),
        r.realtime
    );
    replays(&cfg, &r, &host);
}

/// How many events of each kind (lost flags, skipped runs, substituted runs).
fn summary(log: &ControlLog) -> [usize; 3] {
    let mut n = [0; 3];
    for e in &log.events {
        n[e.kind() as usize] += 1;
    }
    n
}
