//! The host's side of a transport. The control loop (`host.rs`) only talks to this trait, so the
//! same run goes over iceoryx2 shared memory, Unix domain sockets or in-process channels.
use anyhow::Result;
use columba_model::wire::{Command, View};
use std::time::Duration;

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
    /// Agents the transport knows to be dead (iceoryx2: dead nodes; uds: closed sockets), each
    /// with the instant the observation began (an agent restarted since is not the dead one).
    fn dead_agents(&mut self, dead: &mut Vec<(usize, std::time::Instant)>);
    /// The loss path reported for [`HostLink::dead_agents`].
    fn dead_path(&self) -> &'static str {
        "node-dead"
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
    fn exit_of(&self, _a: usize) -> String {
        "thread".into()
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
