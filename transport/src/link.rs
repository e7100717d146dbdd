//! A transport as each side sees it: [`HostLink`] for the host's control loop, [`AgentLink`] for
//! the agent's loop, so the same run goes over iceoryx2 shared memory, Unix domain sockets or
//! in-process channels.
use crate::Wait;
use crate::doubles::Misbehave;
use crate::ipc::RunSpace;
use anyhow::Result;
use columba_model::wire::{Command, View};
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
        }
    }
}

impl std::fmt::Display for LossPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How an agent ended (`agents[].exit`): `running`, `exit C`, `signal S`, or for a thread
/// `thread`, `thread killed`, `thread failed`, `thread panicked`, `thread running`.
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

/// Stamps a command around `fill`: receive time (when the view was read) and send time.
pub(crate) fn stamped(recv_ns: u64, c: &mut Command, view: &View, f: &mut dyn FnMut(&View, &mut Command)) {
    f(view, c);
    c.recv_stamp_ns = recv_ns;
    c.send_stamp_ns = mono_ns();
}

/// One host thread's share of a transport a sharded host runs on (see `sim-host/src/shard.rs`):
/// the ports of a range of UAVs and the wake-ups of their agents, used on the thread that opened
/// them only.
pub trait LaneLink {
    /// The UAVs of the lane.
    fn uavs(&self) -> std::ops::Range<usize>;
    /// [`HostLink::publish`] for a UAV of the lane.
    fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()>;
    /// [`HostLink::drain`] for a UAV of the lane.
    fn drain(&mut self, i: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()>;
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
    /// Writes UAV `i`'s view (`fill` writes every field) and sends it.
    fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()>;
    /// Whether the buffer `publish` hands to `fill` for UAV `i` holds only UAV `i`'s views, all
    /// written by `fill`, starting from zeros (then the host writes no state tail of uninformed
    /// UAVs: `World::fill_own_view`).
    fn own_view_buffers(&self) -> bool {
        false
    }
    /// Before a tick's views: `live` agents will be woken and must answer `tick`.
    fn begin_tick(&mut self, _tick: u64, _live: u32) {}
    /// How agents are woken (`gate`, `events`, `socket`, `channel`).
    fn wake_name(&self) -> &'static str;
    /// Wakes agent `a` after its views of the tick are out (a transport may hold the wake-up
    /// back until [`HostLink::flush_wakes`]).
    fn wake(&mut self, a: usize) -> Result<()>;
    /// Sends every wake-up held back.
    fn flush_wakes(&mut self) {}
    /// Calls `f(command, publisher id)` with every command waiting for UAV `i`.
    fn drain(&mut self, i: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()>;
    /// Whether a command is waiting for UAV `i`.
    fn has_command(&mut self, i: usize) -> bool;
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
    /// The loss path reported for [`HostLink::dead_agents`].
    fn dead_path(&self) -> LossPath {
        LossPath::NodeDead
    }
    /// Frees what dead agents left (before a restart reopens their ports).
    fn cleanup_dead(&mut self) {}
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
    /// A descriptor every agent process the host spawns inherits, and the environment variable
    /// that tells the agent its number (iceoryx2: the tick gate's memory).
    fn inherited_fd(&self) -> Option<(i32, &'static str)> {
        None
    }
    /// Tells every agent to exit.
    fn stop_all(&mut self, n_uavs: usize, n_agents: usize) {
        for i in 0..n_uavs {
            let _ = self.publish(i, &mut |v| {
                v.uav = i as u32;
                v.tick = columba_model::wire::STOP_TICK;
            });
        }
        for a in 0..n_agents {
            let _ = self.wake(a);
        }
        self.flush_wakes();
    }
}

/// Sets `woken` to the agents that have a command already read into an inbox (by a drain for
/// another UAV of theirs): a transport's wait reports them before it blocks.
pub(crate) fn agents_with_inbox<T>(
    inbox: &[std::collections::VecDeque<T>],
    uav_agent: &[usize],
    woken: &mut Vec<usize>,
) {
    woken.clear();
    for (q, &a) in inbox.iter().zip(uav_agent) {
        if !q.is_empty() && !woken.contains(&a) {
            woken.push(a);
        }
    }
}
