//! The agent side of the iceoryx2 transport: opens its UAVs' view and command services and its
//! wake/done events, receives views in shared memory and writes commands in place.
use super::wake::{AgentEvents, AgentGate};
use crate::doubles::{self, Misbehave};
use crate::gate::Gate;
use crate::ipc::{HOST_NODE, RunSpace, Svc, node_liveness};
use crate::link::{AgentConfig, AgentLink, PortsTaken, Served, stamped};
use crate::wake::AgentWake;
use anyhow::{Context, Result, bail};
use columba_model::wire::STOP_TICK;
use columba_model::wire::{Command, View};
use columba_os::mono_ns;
use iceoryx2::port::listener::ListenerCreateError;
use iceoryx2::port::notifier::NotifierCreateError;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// The node check costs at most 1/NODE_CHECK_DUTY of an idle agent's time.
const NODE_CHECK_DUTY: u32 = 20;

struct Port {
    uav: usize,
    view: Subscriber<Svc, View, ()>,
    cmd: Publisher<Svc, Command, ()>,
}

pub struct IoxAgent {
    ports: Vec<Port>,
    /// The run's tick gate, when the host made one (it spawned us); else the event services.
    wake: Box<dyn AgentWake>,
    icfg: Config,
    ppid: u32,
    space: RunSpace,
    misbehave: Option<Misbehave>,
    foreign: Option<(u32, Publisher<Svc, Command, ()>)>,
    tried_foreign: bool,
    /// The tick being answered and for how many of our UAVs so far.
    answering: (u64, usize),
    spawned: bool,
    /// Agents started by hand: the next time the host's node may be looked up.
    next_node_check: Instant,
    // Dropped last: the ports belong to it.
    node: Node<Svc>,
}

impl IoxAgent {
    /// Opens every service of the agent's UAVs and sends the hello.
    pub fn open(cfg: &AgentConfig) -> Result<IoxAgent> {
        // iceoryx2 logs warnings (e.g. harmless config notes while many nodes exit at once) to stderr.
        set_log_level_from_env_or(LogLevel::Error);
        let deadline = Instant::now() + cfg.open_timeout;
        // The host creates the run's root (`RunSpace::claim`): an agent started first waits for
        // it rather than have iceoryx2 create it, which would make the host refuse the run.
        while !cfg.space.claimed() {
            if Instant::now() >= deadline {
                bail!(
                    "no host has started run {} (its root {} does not exist)",
                    cfg.space.run_id,
                    cfg.space.root.display()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let icfg = cfg.space.config();
        cfg.space.check_global_mgmt().map_err(anyhow::Error::msg)?;
        let node = NodeBuilder::new()
            .name(&NodeName::new(&RunSpace::agent_node(cfg.agent))?)
            .config(&icfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .context("creating the agent node")?;
        if doubles::is(cfg.misbehave, Misbehave::CrashAtStart) {
            std::process::exit(1);
        }
        if doubles::is(cfg.misbehave, Misbehave::DieAfterNode) {
            columba_os::kill(std::process::id(), columba_os::SIGKILL);
        }
        if doubles::is(cfg.misbehave, Misbehave::IgnoreSigterm) {
            columba_os::ignore_sigterm();
        }
        let name = |s: String| ServiceName::new(&s).map_err(|e| anyhow::anyhow!("service name {s}: {e:?}"));
        let mut ports = Vec::with_capacity(cfg.uavs.len());
        for &i in &cfg.uavs {
            let vn = name(cfg.space.view_service(i))?;
            let cn = name(cfg.space.cmd_service(i))?;
            let view = retry_open(deadline, || node.service_builder(&vn).publish_subscribe::<View>().open())
                .with_context(|| format!("opening the view service of UAV {i} of run {}", cfg.space.run_id))?;
            let cmd = retry_open(deadline, || node.service_builder(&cn).publish_subscribe::<Command>().open())
                .with_context(|| format!("opening the command service of UAV {i}"))?;
            let taken = |port: &str| PortsTaken { port: format!("the {port} of UAV {i}") };
            let sub = squat(cfg, deadline, || {
                view.subscriber_builder().create().map_err(|e| match e {
                    SubscriberCreateError::ExceedsMaxSupportedSubscribers => {
                        anyhow::Error::new(taken("view subscriber"))
                    }
                    e => anyhow::anyhow!("view subscriber of UAV {i}: {e:?}"),
                })
            })?;
            let publisher = squat(cfg, deadline, || {
                cmd.publisher_builder().create().map_err(|e| match e {
                    PublisherCreateError::ExceedsMaxSupportedPublishers => {
                        anyhow::Error::new(taken("command publisher"))
                    }
                    e => anyhow::anyhow!("command publisher of UAV {i}: {e:?}"),
                })
            })?;
            ports.push(Port { uav: i, view: sub, cmd: publisher });
        }
        let wn = name(cfg.space.wake_service(cfg.agent))?;
        let dn = name(cfg.space.done_service(cfg.agent))?;
        let wake =
            retry_open(deadline, || node.service_builder(&wn).event().open()).context("opening the wake-up service")?;
        let done =
            retry_open(deadline, || node.service_builder(&dn).event().open()).context("opening the done service")?;
        let taken = |port: &str| PortsTaken { port: format!("the {port} of agent {}", cfg.agent) };
        let listener = squat(cfg, deadline, || {
            wake.listener_builder().create().map_err(|e| match e {
                ListenerCreateError::ExceedsMaxSupportedListeners => anyhow::Error::new(taken("wake-up listener")),
                e => anyhow::anyhow!("wake-up listener: {e:?}"),
            })
        })?;
        let notifier = squat(cfg, deadline, || {
            done.notifier_builder().create().map_err(|e| match e {
                NotifierCreateError::ExceedsMaxSupportedNotifiers => anyhow::Error::new(taken("done notifier")),
                e => anyhow::anyhow!("done notifier: {e:?}"),
            })
        })?;
        // Hello: one per UAV, so the host knows every subscriber exists before tick 0.
        for p in &ports {
            send_cmd(&p.cmd, |c| *c = Command::hello(p.uav as u32, cfg.incarnation, &cfg.secret))?;
        }
        notifier.notify()?;
        let events = AgentEvents { listener, notifier };
        // Only an agent its host spawned was handed a gate.
        let gate = if cfg.spawned { Gate::inherited(cfg.agent)? } else { None };
        let wake: Box<dyn AgentWake> = match gate {
            Some(g) => Box::new(AgentGate::new(g, cfg.agent)),
            None => Box::new(events),
        };
        Ok(IoxAgent {
            wake,
            answering: (STOP_TICK, 0),
            spawned: cfg.spawned,
            next_node_check: Instant::now(),
            ports,
            icfg,
            // SAFETY: getppid has no preconditions.
            ppid: columba_os::parent_pid(),
            space: cfg.space.clone(),
            misbehave: cfg.misbehave,
            foreign: None,
            tried_foreign: false,
            node,
        })
    }
}

/// Creates a port with `create`; the squatter test double retries while another process holds
/// it (until `deadline`), every other agent fails at once.
fn squat<T>(cfg: &AgentConfig, deadline: Instant, mut create: impl FnMut() -> Result<T>) -> Result<T> {
    loop {
        match create() {
            Err(e)
                if doubles::is(cfg.misbehave, Misbehave::Squat)
                    && e.is::<PortsTaken>()
                    && Instant::now() < deadline =>
            {
                std::thread::sleep(Duration::from_micros(200));
            }
            r => return r,
        }
    }
}

impl AgentLink for IoxAgent {
    fn serve_ready(&mut self, f: &mut dyn FnMut(&View, &mut Command)) -> Result<Served> {
        let mut n = 0;
        self.wake.before_pass();
        for k in 0..self.ports.len() {
            while let Some(sample) = self.ports[k].view.receive()? {
                let recv = mono_ns();
                let view: &View = sample.payload();
                if view.tick == STOP_TICK {
                    return Ok(Served::Stop);
                }
                send_cmd(&self.ports[k].cmd, |c| stamped(recv, c, view, f))?;
                n += 1;
                if self.answering.0 != view.tick {
                    self.answering = (view.tick, 0);
                }
                self.answering.1 += 1;
                if self.answering.1 == self.ports.len() {
                    self.wake.answered(view.tick);
                }
                // Misbehaviour: grab the next UAV's command service too (after the first view, when
                // every agent of the run is up), if it lets us.
                if doubles::is(self.misbehave, Misbehave::OtherUavService) && !self.tried_foreign {
                    self.tried_foreign = true;
                    self.foreign = grab_command_service(&self.node, &self.space, self.ports[k].uav + 1);
                }
                if let Some((j, fp)) = &self.foreign {
                    send_cmd(fp, |c| {
                        f(view, c);
                        c.uav = *j;
                        c.v_c = view.own_params.v_min;
                    })?;
                }
            }
        }
        Ok(Served::Views(n))
    }

    fn notify_done(&mut self) -> Result<()> {
        self.wake.notify_done()
    }

    fn has_views(&mut self) -> bool {
        self.ports.iter().any(|p| p.view.has_samples().unwrap_or(false))
    }

    /// A command is written in place into a chunk of its UAV's own command service, fresh
    /// shared memory (zeros) that only `send_cmd` writes.
    fn own_command_buffers(&self) -> bool {
        true
    }

    fn block_covers_last_pass(&self) -> bool {
        self.wake.block_covers_last_pass()
    }

    fn block(&mut self, timeout: Duration) -> Result<()> {
        self.wake.block(timeout)
    }

    /// Gone when our parent changed (we were reparented) or, for an agent started by hand, no
    /// live host node exists. Listing nodes reads a file per node of the run (about 0.2 ms
    /// each): it is spaced to at most 1/NODE_CHECK_DUTY of the agent's time, or 200 idle agents
    /// waiting for each other would list 200 nodes four times a second each.
    fn host_gone(&mut self) -> bool {
        // SAFETY: getppid has no preconditions.
        if columba_os::parent_pid() != self.ppid {
            return true;
        }
        if self.spawned || Instant::now() < self.next_node_check {
            return false;
        }
        let t0 = Instant::now();
        let alive = node_liveness(&self.icfg, HOST_NODE).0 > 0;
        self.next_node_check = Instant::now() + t0.elapsed() * NODE_CHECK_DUTY;
        !alive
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

/// Loans a command sample, zeroes it, lets `fill` write it, sends it.
fn send_cmd(p: &Publisher<Svc, Command, ()>, fill: impl FnOnce(&mut Command)) -> Result<()> {
    let mut sample = p.loan_uninit()?;
    let ptr: *mut Command = sample.payload_mut().as_mut_ptr();
    // SAFETY: every byte of the chunk is initialised: the data segment is this publisher's own,
    // fresh shared memory zero-filled by the kernel, and only ever holds Commands (plain
    // numbers, no invalid bit patterns) written by this function. `fill` writes every field
    // (`control_own` leaves an uninformed UAV's state tail as it is: zero). Not zeroing the
    // chunk first spares touching the 1,280 bytes of that tail.
    let sample = unsafe {
        fill(&mut *ptr);
        sample.assume_init()
    };
    sample.send()?;
    Ok(())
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
