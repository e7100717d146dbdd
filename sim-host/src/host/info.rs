//! What the host tells its agents outside the tick (the run's info blackboard, docs/wire.md "Run
//! info"): the run's facts once, and each agent's state whenever it changes: what a hello must
//! carry, the verdict on the last hello, the last rejected command.
use super::*;
use columba_model::info::{self as wi, put_text};

/// Why a hello was refused: the name an agent reads, and what it is told.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Refusal {
    Version,
    WrongSecret,
    WrongIncarnation,
    NotItsUav,
    Taken,
    RestartsExhausted,
}

impl Refusal {
    pub fn name(self) -> &'static str {
        match self {
            Refusal::Version => "version",
            Refusal::WrongSecret => "wrong-secret",
            Refusal::WrongIncarnation => "wrong-incarnation",
            Refusal::NotItsUav => "not-its-uav",
            Refusal::Taken => "taken",
            Refusal::RestartsExhausted => "restarts-exhausted",
        }
    }

    /// The count in `faults.rejected` it goes to.
    pub fn reject(self) -> Reject {
        match self {
            Refusal::Version => Reject::Version,
            Refusal::WrongSecret => Reject::WrongSecret,
            _ => Reject::StrayHello,
        }
    }
}

impl Host<'_> {
    /// The run's facts, for agents to read before their hello.
    pub(super) fn announce_run(&mut self, scenario: &str, tick_timeout: Duration) {
        let mut r = wi::RunInfo::zeroed();
        r.version = WIRE_VERSION;
        r.n_uavs = self.uavs.len() as u32;
        r.n_agents = self.agents.len() as u32;
        r.uavs_per_agent = self.agents.first().map_or(1, |a| a.uavs.len()) as u32;
        r.dt_ctrl = self.set.dt_ctrl;
        r.host_pid = std::process::id();
        r.mode = if self.set.period.is_some() { wi::MODE_REALTIME } else { wi::MODE_LOCKSTEP };
        r.tick_timeout_ms = tick_timeout.as_millis().min(u32::MAX as u128) as u32;
        r.ready_timeout_ms = self.set.ready_timeout.as_millis().min(u32::MAX as u128) as u32;
        put_text(&mut r.run_id, &self.set.space.run_id);
        put_text(&mut r.scenario, scenario);
        link!(self).announce_run(&r);
        for a in 0..self.agents.len() {
            self.touch(a);
        }
        self.flush_info();
    }

    /// Agent `a`'s state changed: it is written at the next [`Host::flush_info`].
    pub(super) fn touch(&mut self, a: usize) {
        if !self.agents[a].info_dirty {
            self.agents[a].info_dirty = true;
            self.info_dirty.push(a);
        }
    }

    /// Writes every changed agent's state (once the link is in place again).
    pub(super) fn flush_info(&mut self) {
        if self.link.is_none() {
            return;
        }
        while let Some((a, p)) = self.binds.pop() {
            link!(self).bind(a, p);
        }
        if self.info_dirty.is_empty() {
            return;
        }
        let dirty = std::mem::take(&mut self.info_dirty);
        for &a in &dirty {
            self.agents[a].info_dirty = false;
            let info = self.agent_info(a);
            link!(self).announce(a, &info);
        }
        self.info_dirty = dirty;
        self.info_dirty.clear();
    }

    /// Agent `a` as its entry says it.
    fn agent_info(&self, a: usize) -> wi::AgentInfo {
        let s = &self.agents[a];
        let mut info = s.told;
        info.agent = a as u32;
        info.first_uav = s.uavs.start as u32;
        info.n_uavs = s.uavs.len() as u32;
        info.incarnation = s.incarnation;
        info.spawned = self.set.spawns(a) as u32;
        info.transport =
            if self.set.remote.get(a).copied().unwrap_or(false) { wi::TRANSPORT_ZENOH } else { wi::TRANSPORT_ICEORYX2 };
        info.status = match s.status {
            _ if self.finished => wi::AGENT_FINISHED,
            Status::Starting => wi::AGENT_STARTING,
            Status::Live => wi::AGENT_LIVE,
            Status::Restarting(_) => wi::AGENT_RESTARTING,
            Status::Lost => wi::AGENT_LOST,
        };
        info.expect_incarnation = self.expected_incarnation(a).unwrap_or(wi::NO_INCARNATION);
        info
    }

    /// The incarnation a hello of agent `a` must carry now, if one is accepted.
    pub(super) fn expected_incarnation(&self, a: usize) -> Option<u32> {
        let s = &self.agents[a];
        match s.status {
            _ if self.finished => None,
            Status::Starting => Some(s.incarnation),
            // An agent started by hand comes back (or is replaced) as its next incarnation.
            Status::Live | Status::Lost if !self.set.spawns(a) && s.restarts < self.set.restart.max_restarts => {
                Some(s.incarnation + 1)
            }
            _ => None,
        }
    }

    /// Agent `a`'s hello for UAV `uav` of incarnation `inc` was refused for `why`: counted,
    /// written for the agent to read, and the first of each reason logged.
    pub(super) fn refuse_hello(&mut self, a: usize, uav: usize, inc: u32, why: Refusal) {
        self.faults.count_rejected(why.reject());
        let text = match why {
            Refusal::Version => format!("a hello of another protocol version: this host speaks {WIRE_VERSION}"),
            Refusal::WrongSecret => {
                format!(
                    "the hello does not carry the run's secret (the file /dev/shm/cb-{}/secret)",
                    self.set.space.run_id
                )
            }
            Refusal::NotItsUav => {
                let r = &self.agents[a].uavs;
                format!("UAV {uav} is not agent {a}'s: its UAVs are {}-{}", r.start, r.end - 1)
            }
            Refusal::Taken => format!(
                "agent {a} incarnation {inc} is live already (one process per agent; a replacement says incarnation {})",
                inc + 1
            ),
            Refusal::RestartsExhausted => {
                format!("agent {a} has used its {} restarts: no hello is accepted", self.set.restart.max_restarts)
            }
            Refusal::WrongIncarnation => match self.expected_incarnation(a) {
                Some(e) => format!("a hello of incarnation {inc}: the host expects incarnation {e} of agent {a}"),
                None if self.set.spawns(a) => {
                    format!("the host starts agent {a} itself and waits for no hello of it now")
                }
                None => format!("agent {a} accepts no hello now"),
            },
        };
        if !self.refusals_logged.contains(&why) {
            self.refusals_logged.push(why);
            eprintln!(
                "columba host: refused a hello of agent {a} for UAV {uav} (incarnation {inc}): {}: {text}",
                why.name()
            );
        }
        // A process without the secret cannot change what the run's agents read.
        if why == Refusal::WrongSecret {
            return;
        }
        self.verdict(a, uav, inc, wi::VERDICT_REFUSED, why.name(), &text);
    }

    /// Writes a hello verdict into agent `a`'s entry.
    pub(super) fn verdict(&mut self, a: usize, uav: usize, inc: u32, verdict: u32, reason: &str, text: &str) {
        let t = &mut self.agents[a].told;
        t.verdict_seq = t.verdict_seq.wrapping_add(1);
        t.verdict = verdict;
        t.verdict_uav = uav as u32;
        t.verdict_incarnation = inc;
        put_text(&mut t.verdict_reason, reason);
        put_text(&mut t.verdict_text, text);
        self.touch(a);
    }

    /// Agent `a`'s command was rejected as `d` says: into its entry.
    pub(super) fn tell_reject(&mut self, a: usize, d: &crate::RejectDetail) {
        let t = &mut self.agents[a].told;
        t.rejected += 1;
        t.reject_tick = d.tick;
        t.reject_uav = d.uav as u32;
        t.reject_value = d.value;
        t.reject_has_limit = d.limit.is_some() as u32;
        t.reject_limit = d.limit.unwrap_or([0.0; 2]);
        put_text(&mut t.reject_reason, &d.reason);
        put_text(&mut t.reject_field, &d.field);
        self.touch(a);
    }
}
