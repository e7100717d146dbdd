//! The host side of the iceoryx2 transport: it creates every service with limits sized for the
//! run; views are written in place in shared memory.
use super::wake::{HostEvents, HostGate};
use crate::gate::Gate;
use crate::ipc::{RunSpace, Svc};
use crate::link::{DeadAgent, LaneLink, LaneOpener};
use crate::wake::HostWake;
use anyhow::{Context, Result};
use columba_model::wire::{Command, View};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

/// Nodes per service: the host, a host thread's own node (a sharded host, see `shard.rs`), the
/// agent, and a dead predecessor not yet cleaned up.
const NODES_PER_SERVICE: usize = 4;
/// Event id a listener receives when a notifier's node is found dead and cleaned up.
pub const DEAD_NOTIFIER_EVENT: usize = 15;

struct UavServices {
    _view_svc: PubSubFactory<Svc, View, ()>,
    _cmd_svc: PubSubFactory<Svc, Command, ()>,
}

struct UavPorts {
    view: Publisher<Svc, View, ()>,
    cmd: Subscriber<Svc, Command, ()>,
}

/// The view publishers and command subscribers of a range of UAVs, all on one node and so used
/// by one thread: the host's own, or (a sharded host) a host thread's with its own node.
pub struct PortSet {
    uavs: std::ops::Range<usize>,
    ports: Vec<UavPorts>,
    // Dropped last: the ports above belong to it (None: they belong to the host's node).
    _node: Option<Node<Svc>>,
}

fn service_name(s: String) -> Result<ServiceName> {
    ServiceName::new(&s).map_err(|e| anyhow::anyhow!("service name {s}: {e:?}"))
}

impl PortSet {
    /// Opens the services of `uavs` (the host created them) on a node of the calling thread,
    /// `columba-host-shard-K`, and creates their host-side ports.
    pub fn open(space: &RunSpace, uavs: std::ops::Range<usize>, shard: usize) -> Result<PortSet> {
        let node = NodeBuilder::new()
            .name(&NodeName::new(&format!("{}-shard-{shard}", crate::ipc::HOST_NODE))?)
            .config(&space.config())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .context("creating a host thread's node")?;
        let mut ports = Vec::with_capacity(uavs.len());
        for i in uavs.clone() {
            let view = node
                .service_builder(&service_name(space.view_service(i))?)
                .publish_subscribe::<View>()
                .open()
                .with_context(|| format!("opening the view service of UAV {i}"))?;
            let cmd = node
                .service_builder(&service_name(space.cmd_service(i))?)
                .publish_subscribe::<Command>()
                .open()
                .with_context(|| format!("opening the command service of UAV {i}"))?;
            ports.push(UavPorts {
                view: view.publisher_builder().create().context("view publisher")?,
                cmd: cmd.subscriber_builder().create().context("command subscriber")?,
            });
        }
        Ok(PortSet { uavs, ports, _node: Some(node) })
    }

    /// The UAVs whose ports these are.
    pub fn uavs(&self) -> std::ops::Range<usize> {
        self.uavs.clone()
    }

    fn port(&self, i: usize) -> Result<&UavPorts> {
        if !self.uavs.contains(&i) {
            anyhow::bail!("UAV {i}'s ports are not in this set ({:?})", self.uavs);
        }
        Ok(&self.ports[i - self.uavs.start])
    }

    /// Writes UAV `i`'s view in place in shared memory and publishes it. Only the parts `fill`
    /// writes are touched (a view is 13 kB, a typical one uses under 2 kB of it).
    pub fn publish(&self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
        let mut sample = self.port(i)?.view.loan_uninit().map_err(|e| anyhow::anyhow!("loan view: {e:?}"))?;
        let ptr: *mut View = sample.payload_mut().as_mut_ptr();
        // SAFETY: every byte of the chunk is initialised: the data segment is fresh shared
        // memory, zero-filled by the kernel, and only ever holds Views (plain numbers, no
        // invalid bit patterns) written by this function. `fill` writes every header field and
        // the used entries of the arrays (`World::fill_own_view` leaves an uninformed UAV's
        // state tail as it is: zero); the agent reads no entry past the counts.
        let sample = unsafe {
            fill(&mut *ptr);
            sample.assume_init()
        };
        sample.send().map_err(|e| anyhow::anyhow!("send view: {e:?}"))?;
        Ok(())
    }

    /// Calls `f(command, publisher id)` with every command waiting for UAV `i`.
    pub fn drain(&self, i: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()> {
        while let Some(s) = self.port(i)?.cmd.receive().map_err(|e| anyhow::anyhow!("receive command: {e:?}"))? {
            f(s.payload(), s.header().publisher_id().value());
        }
        Ok(())
    }

    /// Whether a command is waiting for UAV `i`.
    pub fn has_command(&self, i: usize) -> bool {
        self.port(i).is_ok_and(|p| p.cmd.has_samples().unwrap_or(false))
    }
}

struct AgentPorts {
    _wake_svc: EventFactory<Svc>,
    _done_svc: EventFactory<Svc>,
    wake: Notifier<Svc>,
    done: Listener<Svc>,
}

/// Every service of a run, owned by the host node, and the ports of the UAVs the host's main
/// thread serves (all of them, unless the host is sharded).
pub struct IoxHost {
    pub ports: PortSet,
    _uavs: Vec<UavServices>,
    agents: Vec<AgentPorts>,
    // Dropped last: the ports above belong to it.
    _node: Node<Svc>,
}

impl IoxHost {
    /// Creates the host node and every service of `n_uavs` UAVs and `n_agents` agents, and the
    /// host-side ports of the UAVs `own`.
    pub fn create(space: &RunSpace, n_uavs: usize, n_agents: usize, own: std::ops::Range<usize>) -> Result<IoxHost> {
        // iceoryx2 logs warnings (e.g. harmless config notes while many nodes exit at once) to stderr.
        iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
        let cfg = space.config();
        space.check_global_mgmt().map_err(anyhow::Error::msg)?;
        let node = NodeBuilder::new()
            .name(&NodeName::new(crate::ipc::HOST_NODE)?)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .context("creating the host node")?;
        space.restrict_global_mgmt().map_err(anyhow::Error::msg)?;
        let name = service_name;
        let mut uavs = Vec::with_capacity(n_uavs);
        let mut ports = Vec::with_capacity(own.len());
        for i in 0..n_uavs {
            let view_svc = node
                .service_builder(&name(space.view_service(i))?)
                .publish_subscribe::<View>()
                .max_publishers(1)
                .max_subscribers(1)
                .max_nodes(NODES_PER_SERVICE)
                .history_size(0)
                .subscriber_max_buffer_size(1)
                .subscriber_max_borrowed_samples(1)
                .enable_safe_overflow(true)
                .create()
                .with_context(|| format!("creating the view service of UAV {i}"))?;
            let cmd_svc = node
                .service_builder(&name(space.cmd_service(i))?)
                .publish_subscribe::<Command>()
                .max_publishers(1)
                .max_subscribers(1)
                .max_nodes(NODES_PER_SERVICE)
                .history_size(0)
                .subscriber_max_buffer_size(2)
                .subscriber_max_borrowed_samples(1)
                .enable_safe_overflow(true)
                .create()
                .with_context(|| format!("creating the command service of UAV {i}"))?;
            if own.contains(&i) {
                let view = view_svc.publisher_builder().create().context("view publisher")?;
                let cmd = cmd_svc.subscriber_builder().create().context("command subscriber")?;
                ports.push(UavPorts { view, cmd });
            }
            uavs.push(UavServices { _view_svc: view_svc, _cmd_svc: cmd_svc });
        }
        let mut agents = Vec::with_capacity(n_agents);
        for a in 0..n_agents {
            let ev = |s: String| {
                node.service_builder(&name(s)?)
                    .event()
                    .max_notifiers(2)
                    .max_listeners(1)
                    .max_nodes(NODES_PER_SERVICE)
                    .event_id_max_value(DEAD_NOTIFIER_EVENT)
                    .notifier_dead_event(EventId::new(DEAD_NOTIFIER_EVENT))
                    .create()
                    .map_err(|e| anyhow::anyhow!("creating event service of agent {a}: {e:?}"))
            };
            let wake_svc = ev(space.wake_service(a))?;
            let done_svc = ev(space.done_service(a))?;
            let wake = wake_svc.notifier_builder().create().context("wake notifier")?;
            let done = done_svc.listener_builder().create().context("done listener")?;
            agents.push(AgentPorts { _wake_svc: wake_svc, _done_svc: done_svc, wake, done });
        }
        let host = IoxHost { ports: PortSet { uavs: own, ports, _node: None }, _uavs: uavs, agents, _node: node };
        Ok(host)
    }

    /// [`PortSet::publish`] on the host's own ports.
    pub fn publish(&self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
        self.ports.publish(i, fill)
    }

    /// Wakes agent `a`.
    pub fn wake(&self, a: usize) -> Result<()> {
        self.agents[a].wake.notify().map_err(|e| anyhow::anyhow!("notify agent {a}: {e:?}"))?;
        Ok(())
    }

    /// [`PortSet::drain`] on the host's own ports.
    pub fn drain(&self, i: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()> {
        self.ports.drain(i, f)
    }

    /// [`PortSet::has_command`] on the host's own ports.
    pub fn has_command(&self, i: usize) -> bool {
        self.ports.has_command(i)
    }

    /// Drops any pending wake-ups of agent `a` (used while spinning).
    pub fn drain_done(&self, a: usize) {
        let _ = self.agents[a].done.try_wait(|_| {});
    }
}

/// Blocks the host until agents signal that their commands are sent.
pub struct DoneWaiter<'a> {
    waitset: &'a WaitSet<Svc>,
    host: &'a IoxHost,
    _guards: Vec<WaitSetGuard<'a, 'a, Svc>>,
    by_attachment: HashMap<WaitSetAttachmentId<Svc>, usize>,
}

impl<'a> DoneWaiter<'a> {
    pub fn new(waitset: &'a WaitSet<Svc>, host: &'a IoxHost) -> Result<DoneWaiter<'a>> {
        let mut guards = Vec::with_capacity(host.agents.len());
        let mut by_attachment = HashMap::new();
        for (a, ports) in host.agents.iter().enumerate() {
            let g = waitset.attach_notification(&ports.done).map_err(|e| anyhow::anyhow!("waitset attach: {e:?}"))?;
            by_attachment.insert(WaitSetAttachmentId::from_guard(&g), a);
            guards.push(g);
        }
        Ok(DoneWaiter { waitset, host, _guards: guards, by_attachment })
    }

    /// Blocks until some agent signalled done or `timeout` passed; `woken` gets those agents.
    pub fn wait(&self, timeout: Duration, woken: &mut Vec<usize>) -> Result<()> {
        woken.clear();
        self.waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    if let Some(&a) = self.by_attachment.get(&id) {
                        // Drain, or the WaitSet wakes again at once.
                        let _ = self.host.agents[a].done.try_wait(|_| {});
                        woken.push(a);
                    }
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
        Ok(())
    }
}

/// The iceoryx2 transport behind [`crate::link::HostLink`]: data over the pub-sub services,
/// wake-ups over the tick gate when there is one, else over the event services
/// ([`super::wake`]).
pub struct IoxLink<'a> {
    pub host: &'a IoxHost,
    pub wake: Box<dyn HostWake + 'a>,
    pub config: iceoryx2::config::Config,
    pub watch: NodeWatch,
    /// A sharded run's lanes (every lane but the last is opened by a host thread).
    lanes: Option<LaneSpec>,
    /// The tick gate, whose memory the spawned agents inherit.
    gate: Option<Arc<Gate>>,
}

impl<'a> IoxLink<'a> {
    /// Also starts the dead-node watch (before the host pins itself: the watch may use any core).
    pub fn new(host: &'a IoxHost, wake: Box<dyn HostWake + 'a>, config: iceoryx2::config::Config) -> Result<Self> {
        let watch = NodeWatch::start(config.clone())?;
        Ok(IoxLink { host, wake, config, watch, lanes: None, gate: None })
    }
}

/// The tick gate a run wants: `group` agents per wake word, the host woken every `step` answers,
/// lanes starting at the agents `lanes` (see [`Gate::create_lanes`]), lane `l` with the UAVs
/// `uavs[l]`.
#[derive(Debug, Clone)]
pub struct GateSpec {
    pub group: usize,
    pub step: u32,
    pub lanes: Vec<usize>,
    pub uavs: Vec<std::ops::Range<usize>>,
}

/// What opens the lanes of a sharded run.
struct LaneSpec {
    gate: Arc<Gate>,
    uavs: Vec<std::ops::Range<usize>>,
    space: RunSpace,
}

/// A host thread's lane of a sharded run: the ports of its UAVs on a node of its own, and its
/// lane of the tick gate.
struct IoxLane {
    ports: PortSet,
    wake: HostGate<'static>,
}

impl LaneLink for IoxLane {
    fn uavs(&self) -> std::ops::Range<usize> {
        self.ports.uavs()
    }
    fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
        self.ports.publish(i, fill)
    }
    fn drain(&mut self, i: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()> {
        self.ports.drain(i, f)
    }
    fn wake(&mut self) -> &mut dyn HostWake {
        &mut self.wake
    }
}

/// The host's own lane, the last (its main thread's).
impl LaneLink for IoxLink<'_> {
    fn uavs(&self) -> std::ops::Range<usize> {
        self.host.ports.uavs()
    }
    fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
        self.host.publish(i, fill)
    }
    fn drain(&mut self, i: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()> {
        self.host.drain(i, f)
    }
    fn wake(&mut self) -> &mut dyn HostWake {
        &mut *self.wake
    }
}

/// Creates the run's iceoryx2 services (the host's own ports: the last lane's UAVs, or all), a
/// WaitSet on the agents' `done` events, and then, when `gate` asks for one, the tick gate (after
/// the services, so no live run owns the namespace); runs `f` with the link.
pub fn with_link<R>(
    space: &RunSpace,
    n_uavs: usize,
    n_agents: usize,
    gate: Option<GateSpec>,
    f: impl FnOnce(&mut IoxLink<'_>) -> Result<R>,
) -> Result<R> {
    let own_uavs = gate.as_ref().and_then(|g| g.uavs.last().cloned()).unwrap_or(0..n_uavs);
    let iox = IoxHost::create(space, n_uavs, n_agents, own_uavs)?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
    let events = HostEvents { host: &iox, waiter: DoneWaiter::new(&waitset, &iox)? };
    let mut lanes = None;
    let mut made = None;
    let wake: Box<dyn HostWake> = match gate {
        Some(g) => {
            let gate = Arc::new(Gate::create_lanes(n_agents, g.group, g.step, &g.lanes)?);
            made = Some(gate.clone());
            if g.lanes.len() > 1 {
                lanes = Some(LaneSpec { gate: gate.clone(), uavs: g.uavs, space: space.clone() });
            }
            Box::new(HostGate::new(gate, g.lanes.len() - 1, Some(events)))
        }
        None => Box::new(events),
    };
    let mut link = IoxLink::new(&iox, wake, space.config())?;
    link.lanes = lanes;
    link.gate = made;
    f(&mut link)
}

/// Agent nodes of the run that iceoryx2 reports dead, each with the instant the listing began
/// and the pid of the node's creator; a dead node whose agent has a live node of the same name
/// is not reported (an earlier incarnation, or a node of a process that is not the agent).
pub fn dead_agent_nodes(config: &iceoryx2::config::Config, dead: &mut Vec<DeadAgent>) {
    use iceoryx2::node::NodeView;
    let at = Instant::now();
    let agent_of = |d: &Option<iceoryx2::node::NodeDetails>| {
        d.as_ref().and_then(|d| d.name().as_str().strip_prefix("columba-agent-").and_then(|s| s.parse().ok()))
    };
    let (mut found, mut alive) = (Vec::new(), Vec::new());
    let _ = Node::<Svc>::list(config, |st| {
        match &st {
            NodeState::Dead(v) => {
                if let Some(agent) = agent_of(v.details()) {
                    let pid = v.id().pid::<Svc>().ok().map(|p| p.value() as u32);
                    found.push(DeadAgent { agent, seen_at: at, pid });
                }
            }
            NodeState::Alive(v) => alive.extend(agent_of(v.details())),
            _ => {}
        }
        CallbackProgression::Continue
    });
    dead.extend(found.into_iter().filter(|d| !alive.contains(&d.agent)));
}

/// The dead-node check on a thread of its own. Listing the run's nodes reads and parses a file per
/// node: 10–18 ms at 100 agents on the VM of BENCHMARKS.md, which in the host's loop stalled the
/// tick in flight (about 5% of the ticks' time at N = 100). The thread lists them, pauses
/// NODE_CHECK_DUTY times as long as the listing took (at least NODE_CHECK) and runs SCHED_IDLE,
/// so it uses time the cores would idle (when they are never idle, the loss of a spawned agent
/// is still seen by its exit, and any agent's by the tick deadline); the host only takes what it
/// found.
pub struct NodeWatch {
    found: Arc<Mutex<Vec<DeadAgent>>>,
    /// Dropping it ends the thread's pause, and the thread.
    stop: Option<mpsc::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// The watch's least pause between two listings.
const NODE_CHECK: Duration = Duration::from_millis(100);
/// The watch pauses at least this many times its last listing's duration.
const NODE_CHECK_DUTY: u32 = 20;

impl NodeWatch {
    pub fn start(config: iceoryx2::config::Config) -> Result<NodeWatch> {
        let found = Arc::new(Mutex::new(Vec::new()));
        let (stop, stopped) = mpsc::channel::<()>();
        let f = found.clone();
        let thread = std::thread::Builder::new()
            .name("node-watch".into())
            .spawn(move || {
                columba_os::set_thread_idle();
                let mut dead = Vec::new();
                loop {
                    let t0 = Instant::now();
                    dead_agent_nodes(&config, &mut dead);
                    if !dead.is_empty() {
                        f.lock().unwrap_or_else(|e| e.into_inner()).append(&mut dead);
                    }
                    let pause = NODE_CHECK.max(t0.elapsed() * NODE_CHECK_DUTY);
                    if !matches!(stopped.recv_timeout(pause), Err(mpsc::RecvTimeoutError::Timeout)) {
                        return;
                    }
                }
            })
            .context("starting the dead-node watch")?;
        Ok(NodeWatch { found, stop: Some(stop), thread: Some(thread) })
    }

    /// Moves what the watch found since the last call onto `dead`.
    pub fn take(&self, dead: &mut Vec<DeadAgent>) {
        dead.append(&mut self.found.lock().unwrap_or_else(|e| e.into_inner()));
    }
}

impl Drop for NodeWatch {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl crate::link::HostLink for IoxLink<'_> {
    fn name(&self) -> &'static str {
        "iceoryx2"
    }
    fn processes(&self) -> bool {
        true
    }
    fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
        self.host.publish(i, fill)
    }
    /// A view is written in place into a chunk of its UAV's own view service (see `publish`).
    fn own_view_buffers(&self) -> bool {
        true
    }
    fn wake_name(&self) -> &'static str {
        self.wake.name()
    }
    fn begin_tick(&mut self, tick: u64, live: u32) {
        self.wake.begin_tick(tick, live);
    }
    fn wake(&mut self, a: usize) -> Result<()> {
        self.wake.wake(a)
    }
    fn flush_wakes(&mut self) {
        self.wake.flush();
    }
    fn drain(&mut self, i: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()> {
        self.host.drain(i, f)
    }
    fn has_command(&mut self, i: usize) -> bool {
        self.host.has_command(i)
    }
    fn wait(&mut self, timeout: Duration, woken: &mut Vec<usize>) -> Result<()> {
        self.wake.wait(timeout, woken)
    }
    fn poll_unanswered_only(&self) -> bool {
        self.wake.poll_unanswered_only()
    }
    fn answered_early(&mut self, out: &mut Vec<usize>) {
        self.wake.answered_early(out);
    }
    fn dead_agents(&mut self, dead: &mut Vec<DeadAgent>) {
        self.watch.take(dead);
    }
    fn inherited_fd(&self) -> Option<(i32, &'static str)> {
        self.gate.as_ref().map(|g| (g.fd(), crate::gate::GATE_FD_ENV))
    }
    /// Lane `l`'s UAVs on a node of the calling thread's, `columba-host-shard-{l + 1}`.
    fn lane_opener(&self) -> Option<LaneOpener> {
        let LaneSpec { gate, uavs, space } = self.lanes.as_ref()?;
        let (gate, uavs, space) = (gate.clone(), uavs.clone(), space.clone());
        Some(Arc::new(move |l| {
            let range = uavs.get(l).cloned().ok_or_else(|| anyhow::anyhow!("no lane {l}"))?;
            let lane =
                IoxLane { ports: PortSet::open(&space, range, l + 1)?, wake: HostGate::new(gate.clone(), l, None) };
            Ok(Box::new(lane) as Box<dyn LaneLink>)
        }))
    }
    fn own_lane(&mut self) -> Option<&mut dyn LaneLink> {
        self.lanes.is_some().then_some(self as &mut dyn LaneLink)
    }
    fn cleanup_dead(&mut self) {
        crate::ipc::cleanup_dead_nodes(&self.config);
    }
}
