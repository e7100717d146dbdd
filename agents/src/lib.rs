//! The agent process (`columba agent`): opens only its own UAVs' services, reads each view from
//! shared memory, runs the pigeon controller and writes the command back in place. It knows
//! nothing global; everything it needs is in its views.
pub mod misbehave;

use anyhow::{Context, Result, bail};
use columba_core::ipc::{HOST_NODE, READY_TICK, RunSpace, STOP_TICK, Svc, Wait, mono_ns, node_liveness};
use columba_core::model::control;
use columba_core::wire::{Command, View, WIRE_VERSION};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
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
}

/// Why the agent stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AgentExit {
    /// The host said stop.
    Stopped,
    /// The host is gone (its node is dead or missing, or our parent died).
    HostGone,
}

struct Port {
    uav: usize,
    view: Subscriber<Svc, View, ()>,
    cmd: Publisher<Svc, Command, ()>,
}

/// Runs the agent until the host says stop or disappears.
pub fn run(cfg: &AgentConfig) -> Result<AgentExit> {
    // iceoryx2 logs warnings (e.g. harmless config notes while many nodes exit at once) to stderr.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let icfg = cfg.space.config();
    let node = NodeBuilder::new()
        .name(&NodeName::new(&RunSpace::agent_node(cfg.agent))?)
        .config(&icfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .context("creating the agent node")?;
    let bad = cfg.misbehave;
    if bad == Some(Misbehave::CrashAtStart) {
        std::process::exit(1);
    }
    if bad == Some(Misbehave::IgnoreSigterm) {
        // SAFETY: setting a signal disposition to SIG_IGN.
        unsafe { libc::signal(libc::SIGTERM, libc::SIG_IGN) };
    }
    let deadline = Instant::now() + cfg.open_timeout;
    let mut ports = Vec::with_capacity(cfg.uavs.len());
    let name = |s: String| ServiceName::new(&s).map_err(|e| anyhow::anyhow!("service name {s}: {e:?}"));
    for &i in &cfg.uavs {
        let vn = name(cfg.space.view_service(i))?;
        let cn = name(cfg.space.cmd_service(i))?;
        let view = retry_open(deadline, || node.service_builder(&vn).publish_subscribe::<View>().open())
            .with_context(|| format!("opening the view service of UAV {i} of run {}", cfg.space.run_id))?;
        let cmd = retry_open(deadline, || node.service_builder(&cn).publish_subscribe::<Command>().open())
            .with_context(|| format!("opening the command service of UAV {i}"))?;
        ports.push(Port {
            uav: i,
            view: view.subscriber_builder().create().context("view subscriber")?,
            cmd: cmd.publisher_builder().create().context("command publisher (is another agent running this UAV?)")?,
        });
    }
    let wn = name(cfg.space.wake_service(cfg.agent))?;
    let dn = name(cfg.space.done_service(cfg.agent))?;
    let wake =
        retry_open(deadline, || node.service_builder(&wn).event().open()).context("opening the wake-up service")?;
    let done = retry_open(deadline, || node.service_builder(&dn).event().open()).context("opening the done service")?;
    let listener: Listener<Svc> = wake.listener_builder().create().context("wake-up listener")?;
    let notifier: Notifier<Svc> = done.notifier_builder().create().context("done notifier")?;

    // Hello: one READY per UAV, so the host knows every subscriber exists before tick 0.
    for p in &ports {
        send_cmd(&p.cmd, |c| {
            *c = Command::zeroed();
            c.version = WIRE_VERSION;
            c.uav = p.uav as u32;
            c.tick = READY_TICK;
            c.incarnation = cfg.incarnation;
            c.send_stamp_ns = mono_ns();
        })?;
    }
    notifier.notify()?;
    // Misbehaviour: grab the next UAV's command service too (after the first view, when every
    // agent of the run is up), if it lets us.
    let mut foreign: Option<(u32, Publisher<Svc, Command, ()>)> = None;
    let mut tried_foreign = false;
    let mut served_ticks = 0u64;

    let ppid = unsafe { libc::getppid() };
    let waitset = WaitSetBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<Svc>()?;
    let guard = waitset.attach_notification(&listener)?;
    let mut last_activity = Instant::now();
    loop {
        // Serve every view that is there.
        let mut served = false;
        for p in &ports {
            while let Some(sample) = p.view.receive()? {
                let recv = mono_ns();
                let view: &View = sample.payload();
                if view.tick == STOP_TICK {
                    if bad == Some(Misbehave::IgnoreSigterm) {
                        loop {
                            std::thread::sleep(Duration::from_secs(1));
                        }
                    }
                    return Ok(AgentExit::Stopped);
                }
                if bad == Some(Misbehave::HangAfterFirstTick) && served_ticks >= 1 {
                    loop {
                        std::thread::sleep(Duration::from_secs(1));
                    }
                }
                if bad == Some(Misbehave::Late) {
                    std::thread::sleep(Duration::from_millis(2500));
                }
                send_cmd(&p.cmd, |c| {
                    control(view, c);
                    c.incarnation = cfg.incarnation;
                    c.recv_stamp_ns = recv;
                    match bad {
                        Some(Misbehave::Nan) => c.v_c = f64::NAN,
                        Some(Misbehave::OutOfLimits) => c.v_c = 2.0 * view.own_params.v_max,
                        Some(Misbehave::WrongTick) => c.tick = view.tick + 5,
                        _ => {}
                    }
                    c.send_stamp_ns = mono_ns();
                })?;
                if bad == Some(Misbehave::OtherUavService) && !tried_foreign {
                    tried_foreign = true;
                    foreign = grab_command_service(&node, &cfg.space, p.uav + 1);
                }
                if let Some((j, fp)) = &foreign {
                    send_cmd(fp, |c| {
                        control(view, c);
                        c.uav = *j;
                        c.v_c = view.own_params.v_min;
                    })?;
                }
                served_ticks += 1;
                served = true;
            }
        }
        if served {
            if cfg.wait.notifies() {
                notifier.notify()?;
            }
            last_activity = Instant::now();
            continue;
        }
        if last_activity.elapsed() >= cfg.watchdog {
            if host_gone(&icfg, ppid) {
                return Ok(AgentExit::HostGone);
            }
            last_activity = Instant::now();
        }
        // Nothing to do: wait as configured.
        let spin_until = cfg.wait.spin_budget().map(|b| Instant::now() + b);
        let mut woke = false;
        while spin_until.is_none_or(|t| Instant::now() < t) {
            if ports.iter().any(|p| p.view.has_samples().unwrap_or(false)) {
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
        waitset.wait_and_process_once_with_timeout(
            |id| {
                if id.has_event_from(&guard) {
                    // Drain the listener, or the WaitSet wakes again at once.
                    let _ = listener.try_wait(|_| {});
                }
                CallbackProgression::Continue
            },
            cfg.watchdog,
        )?;
    }
}

/// Misbehaviour: opens another UAV's command service and tries to become its publisher.
fn grab_command_service(node: &Node<Svc>, space: &RunSpace, j: usize) -> Option<(u32, Publisher<Svc, Command, ()>)> {
    let name = ServiceName::new(&space.cmd_service(j)).ok()?;
    let svc = node.service_builder(&name).publish_subscribe::<Command>().open().ok()?;
    match svc.publisher_builder().create() {
        Ok(p) => Some((j as u32, p)),
        Err(e) => {
            eprintln!("columba agent (misbehaving): UAV {j}'s command service refused us: {e:?}");
            None
        }
    }
}

fn send_cmd(p: &Publisher<Svc, Command, ()>, fill: impl FnOnce(&mut Command)) -> Result<()> {
    let mut sample = p.loan_uninit()?;
    let ptr: *mut Command = sample.payload_mut().as_mut_ptr();
    // SAFETY: the command is plain numbers; zeroing makes every byte initialised before we
    // take a reference, and `fill` then writes the fields.
    let sample = unsafe {
        ptr.write_bytes(0, 1);
        fill(&mut *ptr);
        sample.assume_init()
    };
    sample.send()?;
    Ok(())
}

/// The host is gone when our parent changed (we were reparented) or no live host node exists.
fn host_gone(icfg: &Config, ppid: libc::pid_t) -> bool {
    let now = unsafe { libc::getppid() };
    if now != ppid {
        return true;
    }
    let (alive, _) = node_liveness(icfg, HOST_NODE);
    alive == 0
}

fn retry_open<T, E: std::fmt::Debug>(deadline: Instant, mut f: impl FnMut() -> Result<T, E>) -> Result<T> {
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) => {
                if Instant::now() >= deadline {
                    bail!("{e:?}");
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
}
