//! The agent (`columba agent`): runs the pigeon controller of its own UAVs. It reads each view,
//! runs the controller and writes the command back; it knows nothing global, everything it needs
//! is in its views. The loop is the same over every transport ([`AgentLink`]): iceoryx2 shared
//! memory ([`iox`]), Unix domain sockets ([`uds`]) or in-process channels ([`inproc`]).
pub mod inproc;
pub mod iox;
pub mod misbehave;
pub mod uds;

use anyhow::Result;
use columba_model::wire::{Command, View};
use columba_model::{control, control_own};
use columba_os::mono_ns;
use columba_transport::Wait;
use columba_transport::ipc::RunSpace;
pub use misbehave::Misbehave;
use std::time::{Duration, Instant};

/// What an agent runs.
#[derive(Debug, Clone)]
pub struct AgentConfig {
    pub space: RunSpace,
    /// Agent index (its wake-up services).
    pub agent: usize,
    /// The UAV ids whose controllers this agent runs.
    pub uavs: Vec<usize>,
    pub wait: Wait,
    pub incarnation: u32,
    /// How long to wait for the host's services to appear at start.
    pub open_timeout: Duration,
    /// Idle time after which the agent checks that its host is still alive.
    pub watchdog: Duration,
    /// A test double's failure mode (never set in real runs).
    pub misbehave: Option<Misbehave>,
    /// Started by the host (`--spawned`): the host is our parent, so its death is seen by the
    /// parent-death signal and the parent id, without listing the run's nodes.
    pub spawned: bool,
}

/// Why the agent stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AgentExit {
    /// The host said stop.
    Stopped,
    /// The host is gone (its node is dead or missing, its socket closed, or our parent died).
    HostGone,
}

/// What [`AgentLink::serve_ready`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Served {
    /// This many views were answered.
    Views(usize),
    /// The host said stop.
    Stop,
}

/// One transport as the agent sees it.
pub trait AgentLink {
    /// For every view available now: `f(view, command)` fills the command, which the link stamps
    /// (receive and send times) and sends.
    fn serve_ready(&mut self, f: &mut dyn FnMut(&View, &mut Command)) -> Result<Served>;
    /// Tells the host this agent's commands are out (a wake-up; skipped when spinning).
    fn notify_done(&mut self) -> Result<()>;
    /// Whether a view is waiting (for spinning).
    fn has_views(&mut self) -> bool;
    /// Blocks until a view may be waiting or `timeout` passed.
    fn block(&mut self, timeout: Duration) -> Result<()>;
    /// Whether the host is gone.
    fn host_gone(&mut self) -> bool;
    /// Whether [`AgentLink::block`] right after a pass that served views cannot miss a view
    /// that came during the pass (so the agent need not look again before blocking).
    fn block_covers_last_pass(&self) -> bool {
        false
    }
    /// Whether each command buffer handed to `serve_ready`'s callback holds only its UAV's
    /// commands, all written by that callback, starting from zeros (then the controller skips
    /// the state tail that uninformed UAVs never use: `model::control_own`).
    fn own_command_buffers(&self) -> bool {
        false
    }
}

/// The agent loop: serve views as they come, wait as configured, watch the host.
pub fn serve(link: &mut dyn AgentLink, cfg: &AgentConfig) -> Result<AgentExit> {
    let bad = cfg.misbehave;
    let mut served_ticks = 0u64;
    let mut last_activity = Instant::now();
    let own_buffers = link.own_command_buffers();
    let mut answer = |view: &View, c: &mut Command| {
        if crate::misbehave::is(bad, Misbehave::HangAfterFirstTick) && served_ticks >= 1 {
            hang();
        }
        if crate::misbehave::is(bad, Misbehave::Late) {
            std::thread::sleep(Duration::from_millis(2500));
        }
        if own_buffers {
            control_own(view, c);
        } else {
            control(view, c);
        }
        c.incarnation = cfg.incarnation;
        if misbehave::BUILT_IN {
            match bad {
                Some(Misbehave::Nan) => c.v_c = f64::NAN,
                Some(Misbehave::OutOfLimits) => c.v_c = 2.0 * view.own_params.v_max,
                Some(Misbehave::WrongTick) => c.tick = view.tick + 5,
                _ => {}
            }
        }
        served_ticks += 1;
    };
    loop {
        match link.serve_ready(&mut answer)? {
            Served::Stop => {
                if crate::misbehave::is(bad, Misbehave::IgnoreSigterm) {
                    hang();
                }
                return Ok(AgentExit::Stopped);
            }
            Served::Views(n) if n > 0 => {
                if cfg.wait.notifies() {
                    link.notify_done()?;
                }
                // Blocking on the tick gate: the next tick's wake-up is all there is to wait for.
                // No clock read on this path, once per tick: a block that ends without views
                // (the watchdog passed) reaches the idle branch below with `last_activity` old,
                // which asks whether the host is gone.
                if cfg.wait == Wait::Block && link.block_covers_last_pass() {
                    link.block(cfg.watchdog)?;
                } else {
                    last_activity = Instant::now();
                }
                continue;
            }
            Served::Views(_) => {}
        }
        if last_activity.elapsed() >= cfg.watchdog {
            if link.host_gone() {
                return Ok(AgentExit::HostGone);
            }
            last_activity = Instant::now();
        }
        // Nothing to do: wait as configured.
        let spin_until = cfg.wait.spin_budget().map(|b| Instant::now() + b);
        let mut woke = false;
        while spin_until.is_none_or(|t| Instant::now() < t) {
            if link.has_views() {
                woke = true;
                break;
            }
            std::thread::yield_now();
            if spin_until.is_none() && last_activity.elapsed() >= cfg.watchdog {
                break;
            }
        }
        if woke || spin_until.is_none() {
            continue;
        }
        link.block(cfg.watchdog)?;
    }
}

fn hang() -> ! {
    misbehave::hang()
}

/// Stamps a command around `fill`: receive time (when the view was read) and send time.
pub(crate) fn stamped(recv_ns: u64, c: &mut Command, view: &View, f: &mut dyn FnMut(&View, &mut Command)) {
    f(view, c);
    c.recv_stamp_ns = recv_ns;
    c.send_stamp_ns = mono_ns();
}

/// Runs the agent over iceoryx2 until the host says stop or disappears.
pub fn run(cfg: &AgentConfig) -> Result<AgentExit> {
    let mut link = iox::IoxAgent::open(cfg)?;
    serve(&mut link, cfg)
}
