//! A transport as each side sees it: [`HostLink`] for the host's control loop, [`AgentLink`] for
//! the agent's loop, so the same run goes over iceoryx2 shared memory, Unix domain sockets or
//! in-process channels.
use crate::Wait;
use crate::doubles::Misbehave;
use crate::ipc::RunSpace;
use anyhow::Result;
use columba_model::batch::{BatchError, ViewBatch, ViewBatchReader, ViewBatchWriter, view_batch_words};
use columba_model::wire::{Command, STOP_TICK, View, WIRE_VERSION};
use columba_os::mono_ns;
use serde::Serialize;
use std::time::Duration;

/// How the host found an agent lost (`faults.losses[].path`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum LossPath {
    /// It did not answer a tick in time (lockstep), or for two control periods (realtime).
    Deadline,
    /// Its process exited (the host reaped it).
    Exit,
    /// iceoryx2 reported its node dead (agents started by hand).
    NodeDead,
    /// Its socket closed (uds).
    Disconnected,
    /// Its thread ended (inproc).
    ThreadExit,
    /// It sent invalid commands several times in a row.
    Faulty,
    /// It exited at start because another process held its ports ([`PortsTaken`]).
    PortsTaken,
    /// Its Zenoh liveliness token went away: its session closed or its link died (zenoh).
    Liveliness,
    /// An agent started by hand said the hello of its next incarnation (its supervisor restarted
    /// it) before any transport reported the one before lost.
    Replaced,
}

/// An agent's exit status when another process holds one of its ports (an iceoryx2 service
/// admits one agent per UAV): it cannot serve, and says which port.
pub const EXIT_PORTS_TAKEN: i32 = 4;

/// The error an agent ends with when another process holds one of its ports.
#[derive(Debug, thiserror::Error)]
#[error("{port} is held by another process (a second agent of this UAV, or a process that is not the run's)")]
pub struct PortsTaken {
    pub port: String,
}

/// An agent's exit status when the host refused its hello ([`HelloRefused`]).
pub const EXIT_HELLO_REFUSED: i32 = 5;

/// The error an agent ends with when the host refused its hello (the run's info said why).
#[derive(Debug, thiserror::Error)]
#[error("the host refused the hello ({reason}): {text}")]
pub struct HelloRefused {
    pub reason: String,
    pub text: String,
}

impl LossPath {
    pub fn name(self) -> &'static str {
        match self {
            LossPath::Deadline => "deadline",
            LossPath::Exit => "exit",
            LossPath::NodeDead => "node-dead",
            LossPath::Disconnected => "disconnected",
            LossPath::ThreadExit => "thread-exit",
            LossPath::Faulty => "faulty",
            LossPath::PortsTaken => "ports-taken",
            LossPath::Liveliness => "liveliness",
            LossPath::Replaced => "replaced",
        }
    }
}

impl std::fmt::Display for LossPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How an agent ended (`agents[].exit`): `running`, `exit C`, `signal S`, for a thread
/// `thread`, `thread killed`, `thread failed`, `thread panicked`, `thread running`, and
/// `external` for an agent started by hand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AgentEnd {
    /// Its process is still running.
    Running,
    /// Its process exited with this status.
    Exited(i32),
    /// Its process was ended by this signal.
    Signalled(i32),
    /// How its thread ended (in-process agents).
    Thread(ThreadEnd),
    /// Started by hand: the host does not see its process.
    External,
}

/// How an in-process agent's thread ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ThreadEnd {
    /// It returned: the host said stop.
    Returned,
    /// The host threw its kill switch.
    Killed,
    /// It returned an error.
    Failed,
    Panicked,
    /// It did not end (left detached).
    Running,
}

impl AgentEnd {
    /// How a process ended.
    pub fn of(e: std::process::ExitStatus) -> AgentEnd {
        use std::os::unix::process::ExitStatusExt;
        match (e.code(), e.signal()) {
            (Some(c), _) => AgentEnd::Exited(c),
            (None, Some(s)) => AgentEnd::Signalled(s),
            _ => AgentEnd::Exited(-1),
        }
    }
}

impl std::fmt::Display for AgentEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AgentEnd::Running => f.write_str("running"),
            AgentEnd::Exited(c) => write!(f, "exit {c}"),
            AgentEnd::Signalled(s) => write!(f, "signal {s}"),
            AgentEnd::Thread(ThreadEnd::Returned) => f.write_str("thread"),
            AgentEnd::Thread(ThreadEnd::Killed) => f.write_str("thread killed"),
            AgentEnd::Thread(ThreadEnd::Failed) => f.write_str("thread failed"),
            AgentEnd::Thread(ThreadEnd::Panicked) => f.write_str("thread panicked"),
            AgentEnd::Thread(ThreadEnd::Running) => f.write_str("thread running"),
            AgentEnd::External => f.write_str("external"),
        }
    }
}

impl Serialize for AgentEnd {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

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
    /// Started by hand: say the incarnation the host expects (iceoryx2: the run's info) instead of
    /// `incarnation`.
    pub incarnation_from_host: bool,
    /// How long to wait for the host's services to appear at start.
    pub open_timeout: Duration,
    /// Idle time after which the agent checks that its host is still alive.
    pub watchdog: Duration,
    /// A test double's failure mode (never set in real runs).
    pub misbehave: Option<Misbehave>,
    /// Started by the host (`--spawned`): the host is our parent, so its death is seen by the
    /// parent-death signal and the parent id, without listing the run's nodes.
    pub spawned: bool,
    /// The run's secret, said in every hello.
    pub secret: crate::ipc::Secret,
    /// Threads that run this agent's controllers (`--agent-threads`; 1: the agent's own thread).
    pub threads: usize,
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
    /// For every batch of views available now: `answer` writes each view's command into its
    /// slot of the batch's commands, which the link sends.
    fn serve_ready(&mut self, answer: &mut dyn Answer) -> Result<Served>;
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

/// What an agent does with a batch of its views ([`AgentLink::serve_ready`]).
pub trait Answer {
    /// Reads every view left in `views`, in order, and writes the command of the m-th into
    /// `cmds[m]`, stamped ([`stamp`]) with `recv_ns`, when the batch was read; returns how many. A
    /// batch of more views than `cmds` holds is refused.
    fn answer(
        &mut self,
        views: &mut ViewBatchReader<'_>,
        cmds: &mut [Command],
        recv_ns: u64,
    ) -> Result<usize, BatchError>;
}

/// Stamps a command just written: received at `recv_ns`, sent now.
pub fn stamp(c: &mut Command, recv_ns: u64) {
    c.recv_stamp_ns = recv_ns;
    c.send_stamp_ns = mono_ns();
}

/// How a run's UAVs are packed into agents: agent `a` flies UAVs `a·k .. min((a + 1)·k, n)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Packing {
    pub n_uavs: usize,
    /// k: UAVs per agent (the last agent may have fewer).
    pub per_agent: usize,
}

impl Packing {
    pub fn new(n_uavs: usize, per_agent: usize) -> Packing {
        Packing { n_uavs, per_agent: per_agent.clamp(1, n_uavs.max(1)) }
    }
    pub fn agents(&self) -> usize {
        self.n_uavs.div_ceil(self.per_agent)
    }
    pub fn agent_of(&self, i: usize) -> usize {
        i / self.per_agent
    }
    pub fn uavs(&self, a: usize) -> std::ops::Range<usize> {
        (a * self.per_agent).min(self.n_uavs)..((a + 1) * self.per_agent).min(self.n_uavs)
    }
}

/// One host thread's share of a transport a sharded host runs on (see `sim-host/src/shard.rs`):
/// the ports of a range of agents and their wake-ups, used on the thread that opened them only.
pub trait LaneLink {
    /// The lane's agents.
    fn agents(&self) -> std::ops::Range<usize>;
    /// [`HostLink::publish`] for a UAV of the lane.
    fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()>;
    /// [`HostLink::send`] for an agent of the lane.
    fn send(&mut self, a: usize) -> Result<()>;
    /// [`HostLink::send_stop`] for an agent of the lane.
    fn send_stop(&mut self, a: usize) -> Result<()>;
    /// [`HostLink::drain`] for an agent of the lane.
    fn drain(&mut self, a: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()>;
    /// How the lane's agents are woken, and wake it.
    fn wake(&mut self) -> &mut dyn crate::wake::HostWake;
}

/// An agent a transport found dead.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeadAgent {
    pub agent: usize,
    /// When the observation began (an agent restarted since is not the dead one).
    pub seen_at: std::time::Instant,
    /// The process that was the agent, when the transport knows it (iceoryx2: the dead node's
    /// creator): a host checks it against the process it spawned before it believes the report.
    pub pid: Option<u32>,
}

/// Opens lane `l` of a sharded transport on the calling thread (a host thread's).
pub type LaneOpener = std::sync::Arc<dyn Fn(usize) -> Result<Box<dyn LaneLink>> + Send + Sync>;

pub trait HostLink {
    /// `iceoryx2`, `uds` or `inproc`.
    fn name(&self) -> &'static str;
    /// Whether agents are separate processes the host spawns (`columba agent --transport NAME`).
    fn processes(&self) -> bool;
    /// Adds UAV `i`'s view to its agent's batch of the tick (`model::batch`): `fill` writes
    /// every field, but the state tail of an uninformed UAV, which a batch does not carry
    /// (`World::fill_own_view`).
    fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()>;
    /// Sends agent `a`'s batch of the tick (nothing if no view was added).
    fn send(&mut self, a: usize) -> Result<()>;
    /// Sends agent `a` the batch that tells it to exit.
    fn send_stop(&mut self, a: usize) -> Result<()>;
    /// Before a tick's views: the agents `a` with `live[a]` will be woken and must answer `tick`.
    fn begin_tick(&mut self, _tick: u64, _live: &[bool]) {}
    /// How agents are woken (`gate`, `events`, `socket`, `channel`).
    fn wake_name(&self) -> &'static str;
    /// Wakes agent `a` after its views of the tick are out (a transport may hold the wake-up
    /// back until [`HostLink::flush_wakes`]).
    fn wake(&mut self, a: usize) -> Result<()>;
    /// Sends every wake-up held back.
    fn flush_wakes(&mut self) {}
    /// Calls `f(command, publisher id)` with every command waiting from agent `a` (each says
    /// its UAV: the host checks it is one of the agent's).
    fn drain(&mut self, a: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()>;
    /// Whether commands are waiting from agent `a`.
    fn has_command(&mut self, a: usize) -> bool;
    /// Blocks until some agent signalled (or `timeout`); `woken` gets those agents.
    fn wait(&mut self, timeout: Duration, woken: &mut Vec<usize>) -> Result<()>;
    /// Without blocking: sets `out` to agents that said they answered the tick since the last
    /// call or wait (a hint to collect their commands while the host still publishes; every
    /// command is still checked). Transports that cannot tell leave it empty.
    fn answered_early(&mut self, out: &mut Vec<usize>) {
        out.clear();
    }
    /// Whether the host polls only the UAVs not yet answered of the agents `wait` and
    /// `answered_early` report (else all their UAVs: a transport whose wait reports agents with
    /// commands already read needs them drained, answered or not).
    fn poll_unanswered_only(&self) -> bool {
        false
    }
    /// Agents the transport knows to be dead (iceoryx2: dead nodes; uds: closed sockets).
    fn dead_agents(&mut self, dead: &mut Vec<DeadAgent>);
    /// The loss path reported for [`HostLink::dead_agents`] of agent `a`.
    fn dead_path(&self, _a: usize) -> LossPath {
        LossPath::NodeDead
    }
    /// Frees what dead agents left (before a restart reopens their ports).
    fn cleanup_dead(&mut self) {}
    /// Writes the run's facts where agents read them before their hello (iceoryx2: the run's
    /// info blackboard; other transports carry none).
    /// Agent `a`'s hello (every UAV's) came from `publisher`: its liveness is that port's
    /// process's from now on (iceoryx2: the node that published the hello).
    fn bind(&mut self, _a: usize, _publisher: u128) {}
    fn announce_run(&mut self, _info: &columba_model::info::RunInfo) {}
    /// Writes agent `a`'s state (what a hello must carry, verdicts, the last rejection).
    fn announce(&mut self, _a: usize, _info: &columba_model::info::AgentInfo) {}
    /// Starts incarnation `incarnation` of agent `a` inside the host, for transports whose
    /// agents are threads (`processes()` false); the host spawns processes itself otherwise.
    fn start_agent(&mut self, _a: usize, _incarnation: u32) -> Result<()> {
        Ok(())
    }
    /// Kills agent `a` when the transport runs it (threads); whether it was running.
    fn kill(&mut self, _a: usize) -> bool {
        false
    }
    /// How agent `a`'s thread ended, for transports whose agents are threads.
    fn exit_of(&self, _a: usize) -> AgentEnd {
        AgentEnd::Thread(ThreadEnd::Returned)
    }
    /// For a sharded host: what opens lane `l` (every lane but the last) on a thread of its own
    /// (transports that cannot shard, or a run made without lanes: none).
    fn lane_opener(&self) -> Option<LaneOpener> {
        None
    }
    /// The link's own lane, the last, served by the host's main thread.
    fn own_lane(&mut self) -> Option<&mut dyn LaneLink> {
        None
    }
    /// The transport agent `a` is served over (`columba agent --transport NAME`; a mixed run
    /// serves some over another than [`HostLink::name`]).
    fn agent_transport(&self, _a: usize) -> &'static str {
        self.name()
    }
    /// Arguments agent process `a` gets besides the run's when the host spawns it (zenoh: where
    /// to connect).
    fn agent_args(&self, _a: usize) -> Vec<String> {
        Vec::new()
    }
    /// A descriptor agent process `a` inherits when the host spawns it, and the environment
    /// variable that tells the agent its number (iceoryx2: the tick gate's memory).
    fn inherited_fd(&self, _a: usize) -> Option<(i32, &'static str)> {
        None
    }
    /// Tells every agent to exit.
    fn stop_all(&mut self, n_agents: usize) {
        for a in 0..n_agents {
            let _ = self.send_stop(a);
            let _ = self.wake(a);
        }
        self.flush_wakes();
    }
}

/// Whether a view batch tells the agent to stop (tick [`STOP_TICK`]); a batch of another
/// protocol version is an error that says what to run.
pub(crate) fn batch_is_stop(head: &ViewBatch) -> Result<bool> {
    if head.tick == STOP_TICK {
        return Ok(true);
    }
    if head.version != WIRE_VERSION {
        anyhow::bail!(
            "the host speaks protocol version {} and this agent {WIRE_VERSION}: run an agent of the host's columba release",
            head.version
        );
    }
    Ok(false)
}

/// A host's view batch of the tick per agent, written into its own memory (the socket and Zenoh
/// transports, which then send the bytes): `fill` writes a scratch view, and only what it holds
/// goes into the batch.
pub(crate) struct OutBatches {
    scratch: Box<View>,
    batches: Vec<(Vec<u64>, Option<ViewBatchWriter>)>,
}

impl OutBatches {
    pub(crate) fn new(packing: Packing) -> OutBatches {
        let batches = (0..packing.agents()).map(|a| (vec![0; view_batch_words(packing.uavs(a).len())], None)).collect();
        OutBatches { scratch: View::boxed(), batches }
    }

    /// Adds UAV `i`'s view to agent `a`'s batch.
    pub(crate) fn publish(&mut self, a: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
        fill(&mut self.scratch);
        let (words, w) = &mut self.batches[a];
        w.get_or_insert_with(|| ViewBatchWriter::new(a as u32))
            .push(words, &self.scratch)
            .map_err(|e| anyhow::anyhow!("view batch of agent {a}: {e}"))
    }

    /// Agent `a`'s batch, finished and stamped now, if any view was added.
    pub(crate) fn finish(&mut self, a: usize) -> Option<&[u64]> {
        let w = self.batches[a].1.take()?;
        let n = w.finish(&mut self.batches[a].0, mono_ns(), STOP_TICK);
        Some(&self.batches[a].0[..n])
    }

    /// Drops agent `a`'s batch of the tick.
    pub(crate) fn clear(&mut self, a: usize) {
        self.batches[a].1 = None;
    }
}

/// Calls `f` with every command in `inbox`, oldest first, emptying it.
pub(crate) fn drain_inbox(inbox: &mut std::collections::VecDeque<(Command, u128)>, f: &mut dyn FnMut(&Command, u128)) {
    while let Some((c, from)) = inbox.pop_front() {
        f(&c, from);
    }
}

/// Sets `woken` to the agents that have a command already read into their inbox (a transport's
/// wait reports them before it blocks).
pub(crate) fn agents_with_inbox<T>(inbox: &[std::collections::VecDeque<T>], woken: &mut Vec<usize>) {
    woken.clear();
    woken.extend(inbox.iter().enumerate().filter(|(_, q)| !q.is_empty()).map(|(a, _)| a));
}
