//! How a tick's wake-ups travel between the host and its agents, apart from the data: the host
//! wakes each agent when its views are out and is woken by their answers. Two mechanisms
//! implement both sides over iceoryx2 ([`crate::iox::wake`]): the event services (a notifier and
//! a listener per agent and direction), and the tick gate ([`crate::gate`]: futex words in one
//! shared file, several agents per `FUTEX_WAKE`, the host woken every few answers). The other
//! transports wake through their own data channel (a socket, a channel).
use anyhow::Result;
use std::time::Duration;

/// The host's side.
pub trait HostWake {
    /// `gate` or `events`.
    fn name(&self) -> &'static str;
    /// Before a tick's views: `live` agents will be woken and must answer `tick`.
    fn begin_tick(&mut self, _tick: u64, _live: u32) {}
    /// Wakes agent `a` after its views are out (it may be held back until [`HostWake::flush`]).
    fn wake(&mut self, a: usize) -> Result<()>;
    /// Sends every wake-up held back.
    fn flush(&mut self) {}
    /// Blocks until some agent signalled (or `timeout`); `woken` gets those agents.
    fn wait(&mut self, timeout: Duration, woken: &mut Vec<usize>) -> Result<()>;
    /// Without blocking: the agents that said they answered the tick since the last call or wait.
    fn answered_early(&mut self, out: &mut Vec<usize>) {
        out.clear();
    }
    /// Whether the host polls only the UAVs not yet answered of the agents reported.
    fn poll_unanswered_only(&self) -> bool {
        false
    }
}

/// The agent's side.
pub trait AgentWake {
    /// Before a pass looks for views.
    fn before_pass(&mut self) {}
    /// Every UAV of the agent answered `tick` in the pass.
    fn answered(&mut self, _tick: u64) {}
    /// Tells the host the agent's commands are out.
    fn notify_done(&mut self) -> Result<()>;
    /// Blocks until a view may be waiting or `timeout` passed.
    fn block(&mut self, timeout: Duration) -> Result<()>;
    /// Whether [`AgentWake::block`] right after a pass cannot miss a view that came during it.
    fn block_covers_last_pass(&self) -> bool {
        false
    }
}
