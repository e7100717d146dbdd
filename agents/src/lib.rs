//! The agent (`columba agent`): runs the pigeon controller of its own UAVs. It reads each view,
//! runs the controller and writes the command back; it knows nothing global, everything it needs
//! is in its views. The loop ([`serve`]) is the same over every transport
//! ([`columba_transport::link::AgentLink`]): iceoryx2 shared memory, Unix domain sockets or
//! in-process channels.
use anyhow::Result;
use columba_model::wire::{Command, View};
use columba_model::{control, control_own};
use columba_transport::Wait;
use columba_transport::doubles::{self as misbehave, Misbehave};
use columba_transport::inproc::agent::{InprocAgent, Killed};
pub use columba_transport::link::{AgentConfig, AgentLink, Served, ThreadEnd};
use std::time::{Duration, Instant};

/// Why the agent stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AgentExit {
    /// The host said stop.
    Stopped,
    /// The host is gone (its node is dead or missing, its socket closed, or our parent died).
    HostGone,
}

/// The agent loop: serve views as they come, wait as configured, watch the host.
pub fn serve(link: &mut dyn AgentLink, cfg: &AgentConfig) -> Result<AgentExit> {
    let bad = cfg.misbehave;
    let mut served_ticks = 0u64;
    let mut last_activity = Instant::now();
    let own_buffers = link.own_command_buffers();
    let mut answer = |view: &View, c: &mut Command| {
        if misbehave::is(bad, Misbehave::HangAfterFirstTick) && served_ticks >= 1 {
            hang();
        }
        if misbehave::is(bad, Misbehave::Late) {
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
                if misbehave::is(bad, Misbehave::IgnoreSigterm) {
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

/// Runs the agent over iceoryx2 until the host says stop or disappears.
pub fn run(cfg: &AgentConfig) -> Result<AgentExit> {
    let mut link = columba_transport::iox::agent::IoxAgent::open(cfg)?;
    serve(&mut link, cfg)
}

/// Runs the agent over the Unix-socket baseline until the host says stop or disappears.
pub fn run_uds(cfg: &AgentConfig) -> Result<AgentExit> {
    let mut link = columba_transport::uds::agent::UdsAgent::connect(cfg)?;
    serve(&mut link, cfg)
}

/// Runs an in-process agent's thread: hello, then serve until stopped or killed. `crash-at-start`
/// ends the thread before its hello; `ignore-sigterm` (no signal reaches a thread) ignores the
/// host's stop, so only the kill switch ends it.
fn run_inproc(mut link: InprocAgent, cfg: &AgentConfig) -> Result<AgentExit> {
    if misbehave::is(cfg.misbehave, Misbehave::CrashAtStart) {
        anyhow::bail!("crashed at start (test double)");
    }
    link.hello(cfg);
    serve(&mut link, cfg)
}

/// The body of an in-process agent's thread ([`columba_transport::inproc::host::AgentThreadFn`]):
/// how it ended, as the host reports it (`agents[].exit`).
pub fn inproc_thread(
    link: InprocAgent,
    cfg: &AgentConfig,
    kill: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> ThreadEnd {
    columba_transport::inproc::agent::set_kill_switch(kill);
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_inproc(link, cfg)));
    match r {
        Ok(Ok(_)) => ThreadEnd::Returned,
        Ok(Err(e)) if e.is::<Killed>() => ThreadEnd::Killed,
        Ok(Err(e)) => {
            eprintln!("columba agent {} (in process): {e:#}", cfg.agent);
            ThreadEnd::Failed
        }
        Err(p) if p.is::<Killed>() => ThreadEnd::Killed,
        Err(_) => ThreadEnd::Panicked,
    }
}
