//! An intruder: a process of the run's user without the run's secret doing what it can to a
//! live run, for `bench soak --intruder`. In passes until stopped, it opens every agent's
//! iceoryx2 services and tries to take their ports (an agent's view subscriber and command
//! publisher admit one each), notifies every agent's wake-up and the host's done service (spurious
//! wake-ups), and, through `/proc`, maps the host's tick gate and wakes every agent's word. A
//! run must fly on unchanged: every port it gets is let go at once, so what it proves is that
//! noise of a process that is not an agent changes nothing.
use columba_model::batch::{CommandWord, ViewWord};
use columba_transport::gate::Gate;
use columba_transport::ipc::{RunSpace, Svc};
use iceoryx2::prelude::*;
use serde::Serialize;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// What an intruder did.
#[derive(Debug, Default, Clone, Copy, Serialize)]
pub struct IntruderCounts {
    pub passes: u64,
    /// Ports it tried and the service refused (held by the run).
    pub ports_refused: u64,
    /// Ports it got (an agent's, between two of its incarnations), let go at once.
    pub ports_taken: u64,
    pub notifies: u64,
    /// Agents' gate words it bumped and woke.
    pub gate_wakes: u64,
}

impl std::ops::AddAssign for IntruderCounts {
    fn add_assign(&mut self, o: Self) {
        self.passes += o.passes;
        self.ports_refused += o.ports_refused;
        self.ports_taken += o.ports_taken;
        self.notifies += o.notifies;
        self.gate_wakes += o.gate_wakes;
    }
}

/// A running intruder (a thread of the benchmark's process, which is not the run's).
pub struct Intruder {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<IntruderCounts>>,
}

impl Intruder {
    /// Starts pestering run `space` of host process `host_pid`, with `n_agents` agents, once every agent is up (a port taken while an agent starts would keep that agent
    /// out: that is a squatter, which the identity tests cover, not noise).
    pub fn start(space: RunSpace, host_pid: u32, n_agents: usize) -> Intruder {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut c = IntruderCounts::default();
            set_log_level_from_env_or(LogLevel::Error);
            let cfg = space.config();
            while !s.load(Ordering::Relaxed) && (!space.claimed() || live_agents(&cfg) < n_agents) {
                std::thread::sleep(Duration::from_millis(5));
            }
            let Ok(node) = NodeBuilder::new()
                .name(&NodeName::new("intruder").expect("a valid name"))
                .config(&cfg)
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<Svc>()
            else {
                return c;
            };
            let mut gate = None;
            // Until the host removed the run's files (an open after that would make the run's
            // directories again).
            while !s.load(Ordering::Relaxed) && space.claimed() {
                c.passes += 1;
                pass(&node, &space, n_agents, &mut c);
                if gate.is_none() {
                    gate = host_gate(host_pid);
                }
                if let Some(g) = &gate {
                    for a in 0..n_agents {
                        g.wake(a);
                        c.gate_wakes += 1;
                    }
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            c
        });
        Intruder { stop, thread: Some(thread) }
    }

    /// Stops it; what it did.
    pub fn stop(mut self) -> IntruderCounts {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().and_then(|t| t.join().ok()).unwrap_or_default()
    }
}

impl Drop for Intruder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One pass over the run's services.
fn pass(node: &Node<Svc>, space: &RunSpace, n_agents: usize, c: &mut IntruderCounts) {
    let mut tally = |ok: bool| {
        if ok {
            c.ports_taken += 1;
        } else {
            c.ports_refused += 1;
        }
    };
    for a in 0..n_agents {
        if !space.claimed() {
            return;
        }
        if let Ok(name) = ServiceName::new(&space.view_service(a))
            && let Ok(svc) = node.service_builder(&name).publish_subscribe::<[ViewWord]>().open()
        {
            tally(svc.subscriber_builder().create().is_ok());
        }
        if let Ok(name) = ServiceName::new(&space.cmd_service(a))
            && let Ok(svc) = node.service_builder(&name).publish_subscribe::<[CommandWord]>().open()
        {
            tally(svc.publisher_builder().create().is_ok());
        }
    }
    for a in 0..n_agents {
        if !space.claimed() {
            return;
        }
        for s in [space.wake_service(a), space.done_service(a)] {
            if let Ok(name) = ServiceName::new(&s)
                && let Ok(svc) = node.service_builder(&name).event().open()
            {
                tally(svc.listener_builder().create().is_ok());
                if let Ok(n) = svc.notifier_builder().create()
                    && n.notify().is_ok()
                {
                    c.notifies += 1;
                }
            }
        }
    }
}

/// The host's tick gate, opened through `/proc/PID/fd` as any process of its user can.
fn host_gate(pid: u32) -> Option<Gate> {
    for e in std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.flatten() {
        if std::fs::read_link(e.path()).is_ok_and(|l| l.to_string_lossy().contains("memfd:columba-gate"))
            && let Ok(f) = std::fs::OpenOptions::new().read(true).write(true).open(e.path())
        {
            return Gate::open(f, 0).ok();
        }
    }
    None
}

/// How many of the run's agent nodes are alive.
fn live_agents(cfg: &iceoryx2::config::Config) -> usize {
    use iceoryx2::node::NodeView;
    let mut n = 0;
    let _ = Node::<Svc>::list(cfg, |st| {
        if let NodeState::Alive(v) = &st
            && v.details().as_ref().is_some_and(|d| d.name().as_str().starts_with("columba-agent-"))
        {
            n += 1;
        }
        CallbackProgression::Continue
    });
    n
}
