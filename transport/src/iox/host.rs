//! The host side of the iceoryx2 transport: it creates every service with limits sized for the
//! run; views are written in place in shared memory.
use super::wake::{HostEvents, HostGate};
use crate::gate::Gate;
use crate::ipc::{RunSpace, Svc};
use crate::link::Packing;
use crate::link::{DeadAgent, LaneLink, LaneOpener};
use crate::wake::HostWake;
use anyhow::{Context, Result};
use columba_model::batch::{self, CommandWord, ViewBatchWriter, ViewWord, view_batch_words};
use columba_model::wire::{Command, READY_TICK, STOP_TICK, View};
use columba_os::{EventFd, mono_ns};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::collections::HashMap;
use std::mem::MaybeUninit;
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

/// Nodes per service: the host, a host thread's own node (a sharded host, see `shard.rs`), the
/// agent, and a dead predecessor not yet cleaned up.
const NODES_PER_SERVICE: usize = 4;
/// Event id a listener receives when a notifier's node is found dead and cleaned up.
pub const DEAD_NOTIFIER_EVENT: usize = 15;

type ViewPub = Publisher<Svc, [ViewWord], ()>;
type CmdSub = Subscriber<Svc, [CommandWord], ()>;
type ViewLoan = SampleMutUninit<Svc, [MaybeUninit<ViewWord>], ()>;
/// The node of each publisher that said a hello (publisher id → node id), shared by every
/// thread that drains commands: the host watches the liveness of the node that said the hello,
/// whatever its name.
pub type HelloNodes = Arc<Mutex<HashMap<u128, u128>>>;

struct AgentServices {
    _view_svc: PubSubFactory<Svc, [ViewWord], ()>,
    _cmd_svc: PubSubFactory<Svc, [CommandWord], ()>,
}

/// An agent's data ports on the host's side, and its view batch of the tick being written.
struct AgentData {
    view: ViewPub,
    cmd: CmdSub,
    batch: Option<(ViewLoan, ViewBatchWriter)>,
}

/// The view publishers and command subscribers of a range of agents, all on one node and so used
/// by one thread: the host's own, or (a sharded host) a host thread's with its own node.
pub struct PortSet {
    agents: std::ops::Range<usize>,
    packing: Packing,
    ports: Vec<AgentData>,
    /// Each view is written here, then into its agent's batch (only what it holds).
    scratch: Box<View>,
    hello_nodes: HelloNodes,
    // Dropped last: the ports above belong to it (None: they belong to the host's node).
    _node: Option<Node<Svc>>,
}

fn service_name(s: String) -> Result<ServiceName> {
    ServiceName::new(&s).map_err(|e| anyhow::anyhow!("service name {s}: {e:?}"))
}

fn view_publisher(svc: &PubSubFactory<Svc, [ViewWord], ()>, k: usize) -> Result<ViewPub> {
    svc.publisher_builder().initial_max_slice_len(view_batch_words(k)).create().context("view publisher")
}

impl PortSet {
    /// Opens the services of `agents` (the host created them) on a node of the calling thread,
    /// `columba-host-shard-K`, and creates their host-side ports.
    pub fn open(
        space: &RunSpace,
        packing: Packing,
        agents: std::ops::Range<usize>,
        shard: usize,
        hello_nodes: HelloNodes,
    ) -> Result<PortSet> {
        let node = NodeBuilder::new()
            .name(&NodeName::new(&format!("{}-shard-{shard}", crate::ipc::HOST_NODE))?)
            .config(&space.config())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .context("creating a host thread's node")?;
        let mut ports = Vec::with_capacity(agents.len());
        for a in agents.clone() {
            let view = node
                .service_builder(&service_name(space.view_service(a))?)
                .publish_subscribe::<[ViewWord]>()
                .open()
                .with_context(|| format!("opening the view service of agent {a}"))?;
            let cmd = node
                .service_builder(&service_name(space.cmd_service(a))?)
                .publish_subscribe::<[CommandWord]>()
                .open()
                .with_context(|| format!("opening the command service of agent {a}"))?;
            ports.push(AgentData {
                view: view_publisher(&view, packing.uavs(a).len())?,
                cmd: cmd.subscriber_builder().create().context("command subscriber")?,
                batch: None,
            });
        }
        Ok(PortSet { agents, packing, ports, scratch: View::boxed(), hello_nodes, _node: Some(node) })
    }

    /// The agents whose ports these are.
    pub fn agents(&self) -> std::ops::Range<usize> {
        self.agents.clone()
    }

    fn port(&mut self, a: usize) -> Result<&mut AgentData> {
        if !self.agents.contains(&a) {
            anyhow::bail!("agent {a}'s ports are not in this set ({:?})", self.agents);
        }
        Ok(&mut self.ports[a - self.agents.start])
    }

    /// Adds UAV `i`'s view to its agent's batch of the tick (loaned in shared memory at the
    /// agent's first view): `fill` writes it into a scratch view, and only what it holds goes
    /// into the batch.
    pub fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
        let a = self.packing.agent_of(i);
        fill(&mut self.scratch);
        let scratch = &*self.scratch;
        let port = &mut self.ports[a
            .checked_sub(self.agents.start)
            .filter(|&k| k < self.agents.len())
            .ok_or_else(|| anyhow::anyhow!("UAV {i}'s agent {a} is not in this set ({:?})", self.agents))?];
        if port.batch.is_none() {
            let loan = port
                .view
                .loan_slice_uninit(port.view.initial_max_slice_len())
                .map_err(|e| anyhow::anyhow!("loan the view batch of agent {a}: {e:?}"))?;
            port.batch = Some((loan, ViewBatchWriter::new(a as u32)));
        }
        let (loan, writer) = port.batch.as_mut().expect("loaned above");
        writer.push(loan_words(loan), scratch).map_err(|e| anyhow::anyhow!("view batch of agent {a}: {e}"))
    }

    /// Sends agent `a`'s view batch of the tick, if any view was added.
    pub fn send(&mut self, a: usize) -> Result<()> {
        let port = self.port(a)?;
        let Some((mut loan, writer)) = port.batch.take() else { return Ok(()) };
        writer.finish(loan_words(&mut loan), mono_ns(), STOP_TICK);
        send_loan(loan, a)
    }

    /// Sends agent `a` a batch of no view at tick [`STOP_TICK`]: exit.
    pub fn send_stop(&mut self, a: usize) -> Result<()> {
        let port = self.port(a)?;
        port.batch = None;
        let mut loan =
            port.view.loan_slice_uninit(BATCH_HEAD_WORDS).map_err(|e| anyhow::anyhow!("loan a stop: {e:?}"))?;
        ViewBatchWriter::new(a as u32).finish(loan_words(&mut loan), mono_ns(), STOP_TICK);
        send_loan(loan, a)
    }

    /// Calls `f(command, publisher id)` with every command waiting from agent `a`.
    pub fn drain(&mut self, a: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()> {
        let k = self.packing.uavs(a).len();
        self.port(a)?;
        let (port, hello_nodes) = (&mut self.ports[a - self.agents.start], &self.hello_nodes);
        while let Some(s) = port.cmd.receive().map_err(|e| anyhow::anyhow!("receive commands: {e:?}"))? {
            let publisher = s.header().publisher_id().value();
            match batch::commands(batch::words(s.payload()), k) {
                Ok((head, cmds)) => {
                    if head.tick == READY_TICK {
                        let node = s.header().node_id().value();
                        hello_nodes.lock().unwrap_or_else(|e| e.into_inner()).insert(publisher, node);
                    }
                    cmds.iter().for_each(|c| f(c, publisher))
                }
                Err(e) => eprintln!("columba host: a command batch of agent {a} refused: {e}"),
            }
        }
        Ok(())
    }

    /// Whether commands are waiting from agent `a`.
    pub fn has_command(&mut self, a: usize) -> bool {
        self.port(a).is_ok_and(|p| p.cmd.has_samples().unwrap_or(false))
    }
}

/// Words of the smallest view batch (a header).
const BATCH_HEAD_WORDS: usize = std::mem::size_of::<batch::ViewBatch>() / 8;

/// A loaned batch's words, to write.
fn loan_words(loan: &mut ViewLoan) -> &mut [u64] {
    let p: &mut [MaybeUninit<ViewWord>] = loan.payload_mut();
    // SAFETY: every byte of the chunk is initialised: the data segment is fresh shared memory,
    // zero-filled by the kernel, and only ever holds view batches (plain numbers, no invalid bit
    // patterns) written by `ViewBatchWriter`; ViewWord is a #[repr(C)] u64.
    unsafe { std::slice::from_raw_parts_mut(p.as_mut_ptr().cast::<u64>(), p.len()) }
}

fn send_loan(loan: ViewLoan, a: usize) -> Result<()> {
    // SAFETY: see `loan_words`.
    let sample = unsafe { loan.assume_init() };
    sample.send().map_err(|e| anyhow::anyhow!("send the view batch of agent {a}: {e:?}"))?;
    Ok(())
}

struct AgentPorts {
    _wake_svc: EventFactory<Svc>,
    _done_svc: EventFactory<Svc>,
    wake: Notifier<Svc>,
    done: Listener<Svc>,
}

/// Every service of a run, owned by the host node, and the wake-up ports of its agents.
pub struct IoxHost {
    _data: Vec<AgentServices>,
    agents: Vec<AgentPorts>,
    /// The run's info blackboard.
    info: super::info::InfoBoard,
    // Dropped last: the ports above belong to it.
    _node: Node<Svc>,
}

impl IoxHost {
    /// Creates the host node and every service of the agents of `packing`, and the host-side
    /// data ports of the agents `own`.
    pub fn create(space: &RunSpace, packing: Packing, own: std::ops::Range<usize>) -> Result<(IoxHost, PortSet)> {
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
        let n_agents = packing.agents();
        let mut data = Vec::with_capacity(n_agents);
        let mut ports = Vec::with_capacity(own.len());
        let mut agents = Vec::with_capacity(n_agents);
        for a in 0..n_agents {
            let view_svc = node
                .service_builder(&name(space.view_service(a))?)
                .publish_subscribe::<[ViewWord]>()
                .max_publishers(1)
                .max_subscribers(1)
                .max_nodes(NODES_PER_SERVICE)
                .history_size(0)
                .subscriber_max_buffer_size(1)
                .subscriber_max_borrowed_samples(1)
                .enable_safe_overflow(true)
                .create()
                .with_context(|| format!("creating the view service of agent {a}"))?;
            let cmd_svc = node
                .service_builder(&name(space.cmd_service(a))?)
                .publish_subscribe::<[CommandWord]>()
                .max_publishers(1)
                .max_subscribers(1)
                .max_nodes(NODES_PER_SERVICE)
                .history_size(0)
                .subscriber_max_buffer_size(2)
                .subscriber_max_borrowed_samples(1)
                .enable_safe_overflow(true)
                .create()
                .with_context(|| format!("creating the command service of agent {a}"))?;
            if own.contains(&a) {
                let view = view_publisher(&view_svc, packing.uavs(a).len())?;
                let cmd = cmd_svc.subscriber_builder().create().context("command subscriber")?;
                ports.push(AgentData { view, cmd, batch: None });
            }
            data.push(AgentServices { _view_svc: view_svc, _cmd_svc: cmd_svc });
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
        let info = super::info::InfoBoard::create(&node, space, n_agents)?;
        let set = PortSet {
            agents: own,
            packing,
            ports,
            scratch: View::boxed(),
            hello_nodes: HelloNodes::default(),
            _node: None,
        };
        Ok((IoxHost { _data: data, agents, info, _node: node }, set))
    }

    /// Wakes agent `a`.
    pub fn wake(&self, a: usize) -> Result<()> {
        self.agents[a].wake.notify().map_err(|e| anyhow::anyhow!("notify agent {a}: {e:?}"))?;
        Ok(())
    }

    /// Drops any pending wake-ups of agent `a` (used while spinning).
    pub fn drain_done(&self, a: usize) {
        let _ = self.agents[a].done.try_wait(|_| {});
    }
}

/// An [`EventFd`] as a WaitSet sees it: the host's threads outside iceoryx2 (another
/// transport's callbacks) signal it to end the host's wait.
#[derive(Debug)]
pub struct NudgeFd {
    ev: Arc<EventFd>,
    fd: FileDescriptor,
}

impl NudgeFd {
    pub fn new(ev: Arc<EventFd>) -> Result<NudgeFd> {
        let fd = FileDescriptor::non_owning_new(ev.raw()).ok_or_else(|| anyhow::anyhow!("the nudge descriptor"))?;
        Ok(NudgeFd { ev, fd })
    }
}

impl FileDescriptorBased for NudgeFd {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for NudgeFd {}

/// Blocks the host until agents signal that their commands are sent (or a nudge).
pub struct DoneWaiter<'a> {
    waitset: &'a WaitSet<Svc>,
    host: &'a IoxHost,
    _guards: Vec<WaitSetGuard<'a, 'a, Svc>>,
    by_attachment: HashMap<WaitSetAttachmentId<Svc>, usize>,
    nudge: Option<(&'a NudgeFd, WaitSetAttachmentId<Svc>)>,
}

impl<'a> DoneWaiter<'a> {
    pub fn new(waitset: &'a WaitSet<Svc>, host: &'a IoxHost, nudge: Option<&'a NudgeFd>) -> Result<DoneWaiter<'a>> {
        let mut guards = Vec::with_capacity(host.agents.len() + 1);
        let mut by_attachment = HashMap::new();
        for (a, ports) in host.agents.iter().enumerate() {
            let g = waitset.attach_notification(&ports.done).map_err(|e| anyhow::anyhow!("waitset attach: {e:?}"))?;
            by_attachment.insert(WaitSetAttachmentId::from_guard(&g), a);
            guards.push(g);
        }
        let nudge = match nudge {
            Some(n) => {
                let g = waitset.attach_notification(n).map_err(|e| anyhow::anyhow!("waitset attach: {e:?}"))?;
                let id = WaitSetAttachmentId::from_guard(&g);
                guards.push(g);
                Some((n, id))
            }
            None => None,
        };
        Ok(DoneWaiter { waitset, host, _guards: guards, by_attachment, nudge })
    }

    /// Blocks until some agent signalled done, a nudge, or `timeout` passed; `woken` gets those
    /// agents.
    pub fn wait(&self, timeout: Duration, woken: &mut Vec<usize>) -> Result<()> {
        woken.clear();
        self.waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    if let Some(&a) = self.by_attachment.get(&id) {
                        // Drain, or the WaitSet wakes again at once.
                        let _ = self.host.agents[a].done.try_wait(|_| {});
                        woken.push(a);
                    } else if let Some((n, nid)) = &self.nudge
                        && *nid == id
                    {
                        n.ev.drain();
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
    /// The data ports of the agents the host's main thread serves.
    pub ports: PortSet,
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
    pub fn new(
        host: &'a IoxHost,
        ports: PortSet,
        wake: Box<dyn HostWake + 'a>,
        config: iceoryx2::config::Config,
    ) -> Result<Self> {
        let watch = NodeWatch::start(config.clone())?;
        Ok(IoxLink { host, ports, wake, config, watch, lanes: None, gate: None })
    }
}

/// The tick gate a run wants: `group` agents per wake word, the host woken every `step` answers,
/// lanes starting at the agents `lanes` (see [`Gate::create_lanes`]).
#[derive(Debug, Clone)]
pub struct GateSpec {
    pub group: usize,
    pub step: u32,
    pub lanes: Vec<usize>,
}

/// What opens the lanes of a sharded run.
struct LaneSpec {
    gate: Arc<Gate>,
    hello_nodes: HelloNodes,
    /// Each lane's agents.
    agents: Vec<std::ops::Range<usize>>,
    packing: Packing,
    space: RunSpace,
}

/// The agents of each lane that starts at the agents `starts`.
fn lane_agents(starts: &[usize], n_agents: usize) -> Vec<std::ops::Range<usize>> {
    (0..starts.len()).map(|l| starts[l]..starts.get(l + 1).copied().unwrap_or(n_agents)).collect()
}

/// A host thread's lane of a sharded run: the ports of its agents on a node of its own, and its
/// lane of the tick gate.
struct IoxLane {
    ports: PortSet,
    wake: HostGate<'static>,
}

/// [`LaneLink`] by delegation to a lane's `ports` (a [`PortSet`]) and its wake-ups (`$wake` of
/// `$s`, the lane).
macro_rules! lane_over_ports {
    ($t:ty, |$s:ident| $wake:expr) => {
        impl LaneLink for $t {
            fn agents(&self) -> std::ops::Range<usize> {
                self.ports.agents()
            }
            fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
                self.ports.publish(i, fill)
            }
            fn send(&mut self, a: usize) -> Result<()> {
                self.ports.send(a)
            }
            fn send_stop(&mut self, a: usize) -> Result<()> {
                self.ports.send_stop(a)
            }
            fn drain(&mut self, a: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()> {
                self.ports.drain(a, f)
            }
            fn wake(&mut self) -> &mut dyn HostWake {
                let $s = self;
                $wake
            }
        }
    };
}

lane_over_ports!(IoxLane, |s| &mut s.wake);
// The host's own lane, the last (its main thread's).
lane_over_ports!(IoxLink<'_>, |s| &mut *s.wake);

/// Creates the run's iceoryx2 services (the host's own ports: the last lane's agents, or all), a
/// WaitSet on the agents' `done` events (and on `nudge`, which ends the host's waits when other
/// threads signal it), and then, when `gate` asks for one, the tick gate (after the services, so
/// no live run owns the namespace); runs `f` with the link.
pub fn with_link<R>(
    space: &RunSpace,
    packing: Packing,
    gate: Option<GateSpec>,
    nudge: Option<Arc<EventFd>>,
    f: impl FnOnce(&mut IoxLink<'_>) -> Result<R>,
) -> Result<R> {
    let n_agents = packing.agents();
    let own = gate.as_ref().map_or(0..n_agents, |g| lane_agents(&g.lanes, n_agents).pop().unwrap_or(0..n_agents));
    let (iox, ports) = IoxHost::create(space, packing, own)?;
    let nudge = nudge.map(NudgeFd::new).transpose()?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
    let events = HostEvents { host: &iox, waiter: DoneWaiter::new(&waitset, &iox, nudge.as_ref())? };
    let mut lanes = None;
    let mut made = None;
    let wake: Box<dyn HostWake> = match gate {
        Some(g) => {
            let gate = Arc::new(Gate::create_lanes(n_agents, g.group, g.step, &g.lanes)?);
            made = Some(gate.clone());
            if g.lanes.len() > 1 {
                let agents = lane_agents(&g.lanes, n_agents);
                lanes = Some(LaneSpec {
                    gate: gate.clone(),
                    hello_nodes: ports.hello_nodes.clone(),
                    agents,
                    packing,
                    space: space.clone(),
                });
            }
            Box::new(HostGate::new(gate, g.lanes.len() - 1, Some(events)))
        }
        None => Box::new(events),
    };
    let mut link = IoxLink::new(&iox, ports, wake, space.config())?;
    link.lanes = lanes;
    link.gate = made;
    f(&mut link)
}

/// Agent nodes of the run that iceoryx2 reports dead, each with the instant the listing began
/// and the pid of the node's creator. An agent bound to the node that said its hello (`bound`) is
/// dead when that node is, whatever its name; an agent not bound yet by a dead node named
/// `columba-agent-A`, unless a live node has the same name (an earlier incarnation, or a node of
/// a process that is not the agent).
pub fn dead_agent_nodes(config: &iceoryx2::config::Config, bound: &HashMap<usize, u128>, dead: &mut Vec<DeadAgent>) {
    use iceoryx2::node::NodeView;
    let at = Instant::now();
    let by_node: HashMap<u128, usize> = bound.iter().map(|(&a, &n)| (n, a)).collect();
    let agent_of = |d: &Option<iceoryx2::node::NodeDetails>| {
        d.as_ref()
            .and_then(|d| d.name().as_str().strip_prefix("columba-agent-").and_then(|s| s.parse::<usize>().ok()))
            .filter(|a| !bound.contains_key(a))
    };
    let (mut found, mut alive) = (Vec::new(), Vec::new());
    let _ = Node::<Svc>::list(config, |st| {
        match &st {
            NodeState::Dead(v) => {
                let pid = v.id().pid::<Svc>().ok().map(|p| p.value() as u32);
                if let Some(&agent) = by_node.get(&v.id().value()) {
                    dead.push(DeadAgent { agent, seen_at: at, pid });
                } else if let Some(agent) = agent_of(v.details()) {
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
    /// Agent → the node that said its hello.
    bound: Arc<Mutex<HashMap<usize, u128>>>,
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
        let bound = Arc::new(Mutex::new(HashMap::new()));
        let (stop, stopped) = mpsc::channel::<()>();
        let (f, b) = (found.clone(), bound.clone());
        let thread = std::thread::Builder::new()
            .name("node-watch".into())
            .spawn(move || {
                columba_os::set_thread_idle();
                let mut dead = Vec::new();
                loop {
                    let t0 = Instant::now();
                    let bound = b.lock().unwrap_or_else(|e| e.into_inner()).clone();
                    dead_agent_nodes(&config, &bound, &mut dead);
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
        Ok(NodeWatch { found, bound, stop: Some(stop), thread: Some(thread) })
    }

    /// From now on agent `a` is dead when node `node` is.
    pub fn bind(&self, a: usize, node: u128) {
        self.bound.lock().unwrap_or_else(|e| e.into_inner()).insert(a, node);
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

impl IoxLink<'_> {
    /// The run's tick gate, if it has one.
    pub fn gate(&self) -> Option<Arc<Gate>> {
        self.gate.clone()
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
        self.ports.publish(i, fill)
    }
    fn send(&mut self, a: usize) -> Result<()> {
        self.ports.send(a)
    }
    fn send_stop(&mut self, a: usize) -> Result<()> {
        self.ports.send_stop(a)
    }
    fn wake_name(&self) -> &'static str {
        self.wake.name()
    }
    fn begin_tick(&mut self, tick: u64, live: &[bool]) {
        self.wake.begin_tick(tick, live.iter().filter(|&&l| l).count() as u32);
    }
    fn wake(&mut self, a: usize) -> Result<()> {
        self.wake.wake(a)
    }
    fn flush_wakes(&mut self) {
        self.wake.flush();
    }
    fn drain(&mut self, a: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()> {
        self.ports.drain(a, f)
    }
    fn has_command(&mut self, a: usize) -> bool {
        self.ports.has_command(a)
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
    fn inherited_fd(&self, _a: usize) -> Option<(i32, &'static str)> {
        self.gate.as_ref().map(|g| (g.fd(), crate::gate::GATE_FD_ENV))
    }
    /// Lane `l`'s agents on a node of the calling thread's, `columba-host-shard-{l + 1}`.
    fn lane_opener(&self) -> Option<LaneOpener> {
        let LaneSpec { gate, hello_nodes, agents, packing, space } = self.lanes.as_ref()?;
        let (gate, agents, packing, space) = (gate.clone(), agents.clone(), *packing, space.clone());
        let hello_nodes = hello_nodes.clone();
        Some(Arc::new(move |l| {
            let range = agents.get(l).cloned().ok_or_else(|| anyhow::anyhow!("no lane {l}"))?;
            let ports = PortSet::open(&space, packing, range, l + 1, hello_nodes.clone())?;
            let lane = IoxLane { ports, wake: HostGate::new(gate.clone(), l, None) };
            Ok(Box::new(lane) as Box<dyn LaneLink>)
        }))
    }
    fn own_lane(&mut self) -> Option<&mut dyn LaneLink> {
        self.lanes.is_some().then_some(self as &mut dyn LaneLink)
    }
    fn cleanup_dead(&mut self) {
        crate::ipc::cleanup_dead_nodes(&self.config);
    }
    fn bind(&mut self, a: usize, publisher: u128) {
        let node = self.ports.hello_nodes.lock().unwrap_or_else(|e| e.into_inner()).get(&publisher).copied();
        if let Some(node) = node {
            self.watch.bind(a, node);
        }
    }
    fn announce_run(&mut self, info: &columba_model::info::RunInfo) {
        self.host.info.set_run(info);
    }
    fn announce(&mut self, a: usize, info: &columba_model::info::AgentInfo) {
        self.host.info.set_agent(a, info);
    }
}
