//! A mixed run: the agents on the host's machine over iceoryx2 shared memory, the remote ones over
//! Zenoh, behind one [`HostLink`] so the host's tick treats them alike. Each agent is served by
//! one of the two links; a wait blocks on the local one, whose wait Zenoh's callbacks end (a
//! nudge: the tick gate's host word, or a descriptor in the iceoryx2 WaitSet).
use crate::link::{DeadAgent, HostLink, LossPath, Packing};
use crate::zenoh::host::ZenohHost;
use anyhow::Result;
use columba_model::wire::{Command, View};
use std::time::Duration;

pub struct MixedLink<'a> {
    local: &'a mut dyn HostLink,
    remote: ZenohHost,
    packing: Packing,
    /// Per agent: served over Zenoh.
    is_remote: Vec<bool>,
    /// The tick's live agents among the local ones (what the local link arms).
    local_live: Vec<bool>,
    fresh: Vec<usize>,
}

impl<'a> MixedLink<'a> {
    /// `remote` serves the agents `a` with `is_remote[a]`, `local` the others.
    pub fn new(
        local: &'a mut dyn HostLink,
        remote: ZenohHost,
        packing: Packing,
        is_remote: Vec<bool>,
    ) -> MixedLink<'a> {
        let n = packing.agents();
        MixedLink { local, remote, packing, is_remote, local_live: vec![false; n], fresh: Vec::new() }
    }

    fn remote(&self, a: usize) -> bool {
        self.is_remote.get(a).copied().unwrap_or(false)
    }

    /// Keeps the local agents of `woken`, then adds the remote ones whose commands came since
    /// the last look (and those of `self.fresh`).
    fn merge(&mut self, woken: &mut Vec<usize>) {
        let remote = &self.is_remote;
        woken.retain(|&a| !remote.get(a).copied().unwrap_or(false));
        self.remote.take_fresh(&mut self.fresh);
        woken.append(&mut self.fresh);
    }
}

impl HostLink for MixedLink<'_> {
    fn name(&self) -> &'static str {
        "iceoryx2+zenoh"
    }
    fn processes(&self) -> bool {
        true
    }
    fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
        if self.remote(self.packing.agent_of(i)) { self.remote.publish(i, fill) } else { self.local.publish(i, fill) }
    }
    fn send(&mut self, a: usize) -> Result<()> {
        if self.remote(a) { self.remote.send(a) } else { self.local.send(a) }
    }
    fn send_stop(&mut self, a: usize) -> Result<()> {
        if self.remote(a) { self.remote.send_stop(a) } else { self.local.send_stop(a) }
    }
    fn begin_tick(&mut self, tick: u64, live: &[bool]) {
        for (a, l) in self.local_live.iter_mut().enumerate() {
            *l = live.get(a).copied().unwrap_or(false) && !self.is_remote[a];
        }
        self.local.begin_tick(tick, &self.local_live);
    }
    fn wake_name(&self) -> &'static str {
        match self.local.wake_name() {
            "gate" => "gate+zenoh",
            "events" => "events+zenoh",
            _ => "zenoh",
        }
    }
    fn wake(&mut self, a: usize) -> Result<()> {
        if self.remote(a) { Ok(()) } else { self.local.wake(a) }
    }
    fn flush_wakes(&mut self) {
        self.local.flush_wakes();
    }
    fn drain(&mut self, a: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()> {
        if self.remote(a) { self.remote.drain(a, f) } else { self.local.drain(a, f) }
    }
    fn has_command(&mut self, a: usize) -> bool {
        if self.remote(a) { self.remote.has_command(a) } else { self.local.has_command(a) }
    }
    fn wait(&mut self, timeout: Duration, woken: &mut Vec<usize>) -> Result<()> {
        // Commands already in from remote agents: report them with the local answers so far.
        // Else block on the local link; a remote command nudges it awake.
        self.remote.take_fresh(&mut self.fresh);
        if self.fresh.is_empty() {
            self.local.wait(timeout, woken)?;
        } else {
            self.local.answered_early(woken);
        }
        self.merge(woken);
        Ok(())
    }
    fn answered_early(&mut self, out: &mut Vec<usize>) {
        self.local.answered_early(out);
        self.merge(out);
    }
    fn poll_unanswered_only(&self) -> bool {
        // Remote agents are reported once per arrival, so they need no second look either.
        self.local.poll_unanswered_only()
    }
    fn dead_agents(&mut self, dead: &mut Vec<DeadAgent>) {
        let from = dead.len();
        self.local.dead_agents(dead);
        // A dead iceoryx2 node named after a remote agent is not that agent.
        let mut k = from;
        while k < dead.len() {
            if self.remote(dead[k].agent) {
                dead.swap_remove(k);
            } else {
                k += 1;
            }
        }
        self.remote.dead_agents(dead);
    }
    fn dead_path(&self, a: usize) -> LossPath {
        if self.remote(a) { self.remote.dead_path(a) } else { self.local.dead_path(a) }
    }
    fn cleanup_dead(&mut self) {
        self.local.cleanup_dead();
    }
    fn bind(&mut self, a: usize, publisher: u128) {
        if !self.remote(a) {
            self.local.bind(a, publisher);
        }
    }
    fn announce_run(&mut self, info: &columba_model::info::RunInfo) {
        self.local.announce_run(info);
    }
    fn announce(&mut self, a: usize, info: &columba_model::info::AgentInfo) {
        self.local.announce(a, info);
    }
    fn agent_transport(&self, a: usize) -> &'static str {
        if self.remote(a) { self.remote.name() } else { self.local.name() }
    }
    fn agent_args(&self, a: usize) -> Vec<String> {
        if self.remote(a) { self.remote.agent_args(a) } else { self.local.agent_args(a) }
    }
    fn inherited_fd(&self, a: usize) -> Option<(i32, &'static str)> {
        if self.remote(a) { None } else { self.local.inherited_fd(a) }
    }
    fn stop_all(&mut self, n_agents: usize) {
        for a in 0..n_agents {
            if self.remote(a) {
                continue;
            }
            let _ = self.local.send_stop(a);
            let _ = self.local.wake(a);
        }
        self.local.flush_wakes();
        // Sends the remote agents' stops and waits for their tokens to go.
        self.remote.stop_all(n_agents);
    }
}
