//! The agent side of the iceoryx2 transport: opens its UAVs' view and command services and its
//! wake/done events, receives views in shared memory and writes commands in place.
use super::wake::{AgentEvents, AgentGate};
use crate::doubles::{self, Misbehave};
use crate::gate::Gate;
use crate::ipc::{HOST_NODE, RunSpace, Svc, node_liveness};
use crate::link::{AgentConfig, AgentLink, Answer, PortsTaken, Served};
use crate::wake::AgentWake;
use anyhow::{Context, Result, bail};
use columba_model::batch::{self, CommandBatch, CommandWord, ViewBatchReader, ViewWord, command_batch_words};
use columba_model::wire::{Command, READY_TICK, WIRE_VERSION};
use columba_os::mono_ns;
use iceoryx2::port::listener::ListenerCreateError;
use iceoryx2::port::notifier::NotifierCreateError;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use std::time::{Duration, Instant};

/// The node check costs at most 1/NODE_CHECK_DUTY of an idle agent's time.
const NODE_CHECK_DUTY: u32 = 20;

type CmdPub = Publisher<Svc, [CommandWord], ()>;

pub struct IoxAgent {
    agent: usize,
    /// The incarnation it said hello as.
    incarnation: u32,
    uavs: Vec<usize>,
    view: Subscriber<Svc, [ViewWord], ()>,
    cmd: CmdPub,
    /// The run's tick gate, when the host made one (it spawned us); else the event services.
    wake: Box<dyn AgentWake>,
    icfg: Config,
    ppid: u32,
    space: RunSpace,
    misbehave: Option<Misbehave>,
    foreign: Option<(u32, CmdPub)>,
    tried_foreign: bool,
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
        let node_name = match doubles::is(cfg.misbehave, Misbehave::OddNodeName) {
            true => format!("columba-odd-{}", cfg.agent),
            false => RunSpace::agent_node(cfg.agent),
        };
        let node = NodeBuilder::new()
            .name(&NodeName::new(&node_name)?)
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
        let a = cfg.agent;
        let (vn, cn) = (name(cfg.space.view_service(a))?, name(cfg.space.cmd_service(a))?);
        let view = retry_open(deadline, || {
            of_this_release(node.service_builder(&vn).publish_subscribe::<[ViewWord]>().open())
        })
        .with_context(|| format!("opening the view service of agent {a} of run {}", cfg.space.run_id))?;
        let cmd = retry_open(deadline, || {
            of_this_release(node.service_builder(&cn).publish_subscribe::<[CommandWord]>().open())
        })
        .with_context(|| format!("opening the command service of agent {a}"))?;
        let taken = |port: &str| PortsTaken { port: format!("the {port} of agent {a}") };
        let sub = squat(cfg, deadline, || {
            view.subscriber_builder().create().map_err(|e| match e {
                SubscriberCreateError::ExceedsMaxSupportedSubscribers => anyhow::Error::new(taken("view subscriber")),
                e => anyhow::anyhow!("view subscriber of agent {a}: {e:?}"),
            })
        })?;
        let k = cfg.uavs.len();
        let publisher = squat(cfg, deadline, || {
            cmd.publisher_builder().initial_max_slice_len(command_batch_words(k)).create().map_err(|e| match e {
                PublisherCreateError::ExceedsMaxSupportedPublishers => anyhow::Error::new(taken("command publisher")),
                e => anyhow::anyhow!("command publisher of agent {a}: {e:?}"),
            })
        })?;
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
        // Started by hand: the run's info says what the host expects, and its verdict on the hello.
        let mut told = None;
        let mut incarnation = cfg.incarnation;
        // (The squatter double only holds ports: it never asks.)
        if !cfg.spawned && !doubles::is(cfg.misbehave, Misbehave::Squat) {
            let mut info = retry_open(deadline, || super::info::InfoReader::open(&node, &cfg.space))?;
            let me = info.check(a, &cfg.uavs, deadline)?;
            if cfg.incarnation_from_host {
                incarnation = super::info::expected(&me)?;
            }
            told = Some((info, me.verdict_seq));
        }
        // Hello: one per UAV in one batch, once the subscriber exists, before tick 0.
        send_batch(&publisher, k, |head, cmds| {
            (head.version, head.agent, head.tick, head.incarnation) = (WIRE_VERSION, a as u32, READY_TICK, incarnation);
            for (c, &u) in cmds.iter_mut().zip(&cfg.uavs) {
                *c = Command::hello(u as u32, incarnation, &cfg.secret);
            }
            k
        })?;
        notifier.notify()?;
        if let Some((mut info, seq)) = told {
            info.wait_verdict(a, seq, incarnation, deadline)?;
        }
        let events = AgentEvents { listener, notifier };
        // Only an agent its host spawned was handed a gate.
        let gate = if cfg.spawned { Gate::inherited(cfg.agent)? } else { None };
        let wake: Box<dyn AgentWake> = match gate {
            Some(g) => Box::new(AgentGate::new(g, cfg.agent)),
            None => Box::new(events),
        };
        Ok(IoxAgent {
            agent: a,
            incarnation,
            uavs: cfg.uavs.clone(),
            view: sub,
            cmd: publisher,
            wake,
            spawned: cfg.spawned,
            next_node_check: Instant::now(),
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

impl IoxAgent {
    /// The incarnation its hello said.
    pub fn incarnation(&self) -> u32 {
        self.incarnation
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
    fn serve_ready(&mut self, answer: &mut dyn Answer) -> Result<Served> {
        let mut n = 0;
        self.wake.before_pass();
        while let Some(sample) = self.view.receive()? {
            let recv = mono_ns();
            let mut views = ViewBatchReader::new(batch::words(sample.payload())).context("a view batch")?;
            let head = *views.header();
            if crate::link::batch_is_stop(&head)? {
                return Ok(Served::Stop);
            }
            let k = self.uavs.len();
            let mut result = Ok(0);
            let mut last = None;
            let sent = send_batch(&self.cmd, k, |out, cmds| {
                (out.version, out.agent, out.tick, out.incarnation) =
                    (WIRE_VERSION, self.agent as u32, head.tick, head.incarnation);
                result = answer.answer(&mut views, cmds, recv);
                let m = *result.as_ref().unwrap_or(&0);
                // (Kept only for the misbehaviour below: a command is 1.4 kB.)
                if doubles::is(self.misbehave, Misbehave::OtherUavService) {
                    last = m.checked_sub(1).map(|l| cmds[l]);
                }
                m
            })?;
            if let Err(e) = result {
                bail!("a view batch of tick {}: {e}", head.tick);
            }
            n += sent;
            self.wake.answered(head.tick);
            // Misbehaviour: grab the next agent's command service too (after the first batch,
            // when every agent of the run is up), if it lets us, and command its first UAV.
            if doubles::is(self.misbehave, Misbehave::OtherUavService) && !self.tried_foreign {
                self.tried_foreign = true;
                self.foreign = grab_command_service(&self.node, &self.space, self.agent + 1, k);
            }
            if let (Some((j, fp)), Some(c)) = (&self.foreign, last) {
                send_batch(fp, 1, |out, cmds| {
                    (out.version, out.tick, out.incarnation) = (WIRE_VERSION, head.tick, head.incarnation);
                    cmds[0] = c;
                    cmds[0].uav = *j;
                    1
                })?;
            }
        }
        Ok(Served::Views(n))
    }

    fn notify_done(&mut self) -> Result<()> {
        self.wake.notify_done()
    }

    fn has_views(&mut self) -> bool {
        self.view.has_samples().unwrap_or(false)
    }

    /// A command is written in place into its slot of a chunk of the agent's command service,
    /// fresh shared memory (zeros) that only `send_batch` writes, the k-th view's command always
    /// in slot k (a live agent gets a view for each of its UAVs, in order).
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

/// Misbehaviour: opens agent `b`'s command service and tries to become its publisher (to command
/// its first UAV, `b·k`).
fn grab_command_service(node: &Node<Svc>, space: &RunSpace, b: usize, k: usize) -> Option<(u32, CmdPub)> {
    let name = ServiceName::new(&space.cmd_service(b)).ok()?;
    let svc = node.service_builder(&name).publish_subscribe::<[CommandWord]>().open().ok()?;
    match svc.publisher_builder().initial_max_slice_len(command_batch_words(1)).create() {
        Ok(p) => Some(((b * k) as u32, p)),
        Err(e) => {
            eprintln!("columba agent (misbehaving): agent {b}'s command service refused us: {e:?}");
            None
        }
    }
}

/// Loans a command batch of up to `k` commands, lets `fill` write its header and commands
/// (returning how many), sends it; returns that count.
fn send_batch(p: &CmdPub, k: usize, fill: impl FnOnce(&mut CommandBatch, &mut [Command]) -> usize) -> Result<usize> {
    let mut sample = p.loan_slice_uninit(command_batch_words(k))?;
    let payload = sample.payload_mut();
    // SAFETY: every byte of the chunk is initialised: the data segment is this publisher's own,
    // fresh shared memory zero-filled by the kernel, and only ever holds command batches (plain
    // numbers, no invalid bit patterns) written by this function; CommandWord is a #[repr(C)]
    // u64. `fill` writes every field of the commands it counts (`control_own` leaves an
    // uninformed UAV's state tail as it is: zero), so not zeroing the slots first spares
    // touching the 1,280 bytes of that tail.
    let words = unsafe { std::slice::from_raw_parts_mut(payload.as_mut_ptr().cast::<u64>(), payload.len()) };
    let (head, cmds) = batch::commands_mut(words, k);
    let n = fill(head, cmds).min(k);
    head.n_commands = n as u32;
    // SAFETY: as above.
    let sample = unsafe { sample.assume_init() };
    sample.send()?;
    Ok(n)
}

/// A service of another payload type is a host of another protocol: no retry makes it ours.
#[derive(Debug, thiserror::Error)]
#[error(
    "the service's payload is not this agent's ({}, {}): the host speaks another protocol than this agent's {WIRE_VERSION}; run an agent of the host's columba release",
    batch_type_name::<ViewWord>(),
    batch_type_name::<CommandWord>()
)]
struct OtherProtocol;

fn batch_type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: type_name only reads the name the derive pinned.
    unsafe { <T as ZeroCopySend>::type_name() }
}

/// `r` with the payload mismatch of a service made by a host of another release as
/// [`OtherProtocol`].
fn of_this_release<T>(r: Result<T, PublishSubscribeOpenError>) -> Result<T, anyhow::Error> {
    r.map_err(|e| match e {
        PublishSubscribeOpenError::IncompatibleTypes => anyhow::Error::new(OtherProtocol),
        e => anyhow::anyhow!("{e:?}"),
    })
}

/// A service of another payload type for this long is another protocol's (not one being created).
const OTHER_PROTOCOL_AFTER: Duration = Duration::from_millis(500);

fn retry_open<T, E: Into<anyhow::Error>>(deadline: Instant, mut f: impl FnMut() -> Result<T, E>) -> Result<T> {
    let mut other_since = None;
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) => {
                let e: anyhow::Error = e.into();
                let now = Instant::now();
                let other = e.is::<OtherProtocol>();
                let since = *other_since.get_or_insert(now);
                if !other {
                    other_since = None;
                }
                if (other && now - since >= OTHER_PROTOCOL_AFTER) || now >= deadline {
                    return Err(e);
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A host of another protocol made agent 0's view service with another payload type (here
    /// the View itself): the agent says so at once instead of retrying until its open timeout.
    #[test]
    fn an_agent_refuses_a_host_of_another_protocol_at_once() {
        let space = RunSpace::new(&format!("proto-{}", std::process::id())).unwrap();
        let claim = space.claim().unwrap();
        let node = NodeBuilder::new().config(&space.config()).create::<Svc>().unwrap();
        let name = ServiceName::new(&space.view_service(0)).unwrap();
        let _old = node.service_builder(&name).publish_subscribe::<columba_model::wire::View>().create().unwrap();
        let cfg = AgentConfig {
            space: space.clone(),
            agent: 0,
            uavs: vec![0],
            wait: crate::Wait::Block,
            incarnation: 0,
            incarnation_from_host: false,
            open_timeout: Duration::from_secs(20),
            watchdog: Duration::from_secs(1),
            misbehave: None,
            spawned: false,
            secret: *claim.secret(),
            threads: 1,
        };
        let t0 = Instant::now();
        let e = IoxAgent::open(&cfg).err().expect("another protocol's service is refused");
        assert!(t0.elapsed() < Duration::from_secs(5), "refused at once, not after the open timeout");
        let msg = format!("{e:#}");
        assert!(msg.contains("another protocol") && msg.contains("columba.ViewBatch.v2"), "{msg}");
        drop((_old, node, claim));
        space.remove_files();
    }
}
