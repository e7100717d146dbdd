//! The host's supervision, validation and restart logic over the in-process transport: agents
//! are threads, so a whole run with faults takes milliseconds, with the host's own code paths
//! (the process-level guarantees are the end-to-end tests' in `tests/`).
use crate::faults::{Kill, Restart, RestartPolicy};
use crate::{Agents, HostConfig, HostReport, LossPath, Mode, Transport, UavFate, Wake};
use columba_transport::Wait;
use columba_transport::ipc::RunSpace;
use columba_world::Variant;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

fn config(t_max: f64) -> HostConfig {
    let mut scenario = columba_world::scenario::load("paper").unwrap();
    scenario.mission.t_max = t_max;
    HostConfig {
        scenario,
        seed: 1,
        variant: Variant::Pigeon,
        mode: Mode::Lockstep,
        wait: Wait::Block,
        transport: Transport::Inproc,
        wake: Wake::Gate,
        uavs_per_agent: 1,
        agents: Agents::Spawn { exe: "unused-by-threads".into() },
        space: RunSpace::generate(),
        tick_timeout: Duration::from_millis(500),
        ready_timeout: Duration::from_secs(10),
        warmup_ticks: 0,
        kills: vec![],
        chaos: None,
        restart: Restart::default(),
        misbehave: vec![],
        placement: crate::placement::PlacementPolicy::None,
        host_threads: 1,
        agent_threads: 1,
        zenoh: Default::default(),
        remote_agents: Vec::new(),
        spawn_remote: false,
        zenoh_launcher: Vec::new(),
        external_agents: Vec::new(),
    }
}

fn fly(cfg: &HostConfig) -> HostReport {
    let r = crate::run(cfg, Arc::new(AtomicBool::new(false)), |_| {}).unwrap();
    assert!(cfg.space.leftovers().is_empty(), "files left: {:?}", cfg.space.leftovers());
    r
}

#[test]
fn a_lockstep_run_flies_the_bits_of_the_in_process_tick() {
    let cfg = config(5.0);
    let r = fly(&cfg);
    let sim = columba_world::sim::run(&cfg.scenario, 1, Variant::Pigeon, 1, &[], |_| {}).unwrap();
    assert_eq!(r.summary.trajectory_hash, sim.trajectory_hash);
    assert_eq!(r.summary.ticks, 50);
    assert!(r.faults.losses.is_empty() && r.faults.rejected.is_empty());
    assert!(r.control_log.is_empty(), "{:?}", r.control_log);
}

#[test]
fn a_run_with_a_killed_and_restarted_agent_replays_from_its_control_log() {
    let mut cfg = config(20.0);
    cfg.kills = vec![Kill { uav: 3, t: 2.0 }];
    cfg.restart = Restart { policy: RestartPolicy::OnFailure, max_restarts: 3, backoff: Duration::ZERO };
    let every = |w: &columba_world::World| -> Vec<u64> {
        (0..w.n_uavs()).map(|i| columba_world::replay::uav_fingerprint(w, i)).collect()
    };
    let mut host = Vec::new();
    let r = crate::run(&cfg, Arc::new(AtomicBool::new(false)), |w| host.push(every(w))).unwrap();
    assert_eq!(r.faults.restarts.len(), 1);
    assert!(r.control_log.len() >= 2, "{:?}", r.control_log);
    let mut replayed = Vec::new();
    let stop = AtomicBool::new(false);
    let s = columba_world::replay::run_logged(&cfg.scenario, 1, Variant::Pigeon, &r.control_log, &stop, |w| {
        replayed.push(every(w))
    })
    .unwrap();
    assert_eq!(s.trajectory_hash, r.summary.trajectory_hash);
    assert!(replayed == host, "the replay differs from the host's run");
}

#[test]
fn a_killed_agent_is_lost_by_its_thread_and_restarted_by_policy() {
    // (An in-process tick takes microseconds: no backoff, and time to say hello again.)
    let mut cfg = config(20.0);
    cfg.kills = vec![Kill { uav: 3, t: 2.0 }];
    cfg.restart = Restart { policy: RestartPolicy::OnFailure, max_restarts: 3, backoff: Duration::ZERO };
    let r = fly(&cfg);
    assert_eq!(r.faults.injected_kills, 1);
    assert_eq!(r.faults.losses.len(), 1);
    let loss = &r.faults.losses[0];
    assert_eq!((loss.uav, loss.path, loss.injected), (3, LossPath::ThreadExit, true));
    assert_eq!(r.faults.restarts.len(), 1);
    assert_eq!(r.faults.restarts[0].incarnation, 1);
    assert_eq!(r.faults.outcomes.len(), 1);
    assert_eq!(r.faults.outcomes[0].state, UavFate::Restarted);
    assert!(!r.summary.clean, "a run with a loss is never clean");
}

#[test]
fn without_a_restart_a_killed_agent_stays_lost() {
    let mut cfg = config(4.0);
    cfg.kills = vec![Kill { uav: 5, t: 1.0 }];
    let r = fly(&cfg);
    assert_eq!(r.faults.losses.len(), 1);
    assert!(r.faults.restarts.is_empty());
    assert_eq!(r.faults.outcomes[0].state, UavFate::Lost);
}

#[test]
fn invalid_commands_are_counted_by_reason_and_make_their_agent_faulty() {
    let mut cfg = config(4.0);
    cfg.misbehave = vec![(2, "nan".into()), (6, "out-of-limits".into())];
    let r = fly(&cfg);
    // (In the order their third invalid command came in.)
    let mut paths: Vec<(usize, LossPath)> = r.faults.losses.iter().map(|l| (l.uav, l.path)).collect();
    paths.sort_by_key(|p| p.0);
    assert_eq!(paths, [(2, LossPath::Faulty), (6, LossPath::Faulty)]);
    assert_eq!(r.faults.rejected.get("not-finite"), Some(&3));
    assert_eq!(r.faults.rejected.get("out-of-limits"), Some(&3));
}

#[test]
fn a_hung_agent_is_lost_by_the_deadline() {
    let mut cfg = config(3.0);
    cfg.misbehave = vec![(4, "hang-after-first-tick".into())];
    let r = fly(&cfg);
    let paths: Vec<(usize, LossPath)> = r.faults.losses.iter().map(|l| (l.uav, l.path)).collect();
    assert_eq!(paths, [(4, LossPath::Deadline)]);
    assert!(r.faults.losses[0].detection_ms >= 400.0, "{}", r.faults.losses[0].detection_ms);
}

#[test]
fn the_configuration_is_resolved_before_anything_starts() {
    let cfg = config(1.0);
    for factor in [0.0, -1.0, f64::NAN] {
        let cfg = HostConfig { mode: Mode::Realtime { factor }, ..cfg.clone() };
        let e = crate::run(&cfg, Arc::new(AtomicBool::new(false)), |_| {}).unwrap_err();
        assert!(format!("{e:#}").contains("realtime factor"), "{e:#}");
        assert!(cfg.space.leftovers().is_empty(), "files left: {:?}", cfg.space.leftovers());
    }
    let s =
        super::settings::Settings::resolve(&HostConfig { mode: Mode::Realtime { factor: 2.0 }, ..cfg.clone() }, 10, 1)
            .unwrap();
    assert_eq!(s.period, Some(Duration::from_secs_f64(cfg.scenario.params.dt_ctrl / 2.0)));
    assert!(!s.pins, "a realtime run is never pinned");
    assert!(super::settings::Settings::resolve(&cfg, 10, 1).unwrap().period.is_none());
}
