//! Taking commands in: draining the transport, hellos, and each command's bookkeeping after its
//! validation (`validate.rs`): answers, latency, rejects, faulty agents.
use super::*;

impl Host<'_> {
    /// Polls the agents in `self.woken` (those with a UAV not yet answered, if the link says so).
    pub(super) fn poll_woken(&mut self, tick: u64, cmds: &mut [Command]) -> Result<()> {
        let woken = std::mem::take(&mut self.woken);
        let all = !link!(self).poll_unanswered_only();
        for &a in &woken {
            if all || self.agents[a].uavs.clone().any(|i| !self.uavs[i].answered) {
                self.poll_agent(a, tick, cmds)?;
            }
        }
        self.woken = woken;
        Ok(())
    }

    /// Polls the agents the link says answered already, without waiting.
    pub(super) fn collect_early(&mut self, tick: u64, cmds: &mut [Command]) -> Result<()> {
        link!(self).answered_early(&mut self.woken);
        self.poll_woken(tick, cmds)
    }

    /// Drains every agent (hello phase).
    pub(super) fn poll_all(&mut self, tick: u64, ticker: &mut HostTicker) -> Result<()> {
        let (pool, cmds) = ticker.parts_mut();
        if self.shard.is_some() {
            self.sync_shards();
            self.deadline = Instant::now();
            self.run_pass(Pass::Drain, tick, pool, cmds)?;
            self.take_collected(tick);
            return Ok(());
        }
        for a in 0..self.agents.len() {
            self.poll_agent(a, tick, cmds)?;
        }
        Ok(())
    }

    /// Drains agent `a`'s commands: hellos, this tick's answers, and everything to reject; each
    /// taken as it comes, the one that applies copied once, from the transport into its UAV's slot.
    pub(super) fn poll_agent(&mut self, a: usize, tick: u64, cmds: &mut [Command]) -> Result<()> {
        let recv_ns = mono_ns();
        let link = self.link.take().expect("the link is in place");
        let r = link.drain(a, &mut |c, p| {
            let i = c.uav as usize;
            if self.agents[a].uavs.contains(&i) {
                self.take_command(i, tick, c, p, recv_ns, cmds);
            } else if c.tick == READY_TICK {
                self.refuse_hello(a, i, c.incarnation, info::Refusal::NotItsUav);
            } else {
                // Sent by agent `a` for a UAV that is not one of its own.
                self.faults.count_rejected(if i < self.uavs.len() { Reject::WrongPublisher } else { Reject::WrongUav });
            }
        });
        self.link = Some(link);
        self.end_lost_agents();
        self.flush_info();
        r
    }

    /// Takes one command for UAV `i` received at `recv_ns`: a hello, this tick's answer (into
    /// `cmds[i]`), or something to reject.
    pub(super) fn take_command(
        &mut self,
        i: usize,
        tick: u64,
        c: &Command,
        publisher: u128,
        recv_ns: u64,
        cmds: &mut [Command],
    ) {
        let m = Received::of(c, publisher, recv_ns);
        if self.screen(i, &m) {
            return;
        }
        let a = self.uavs[i].agent;
        let (inc, expected) = (self.agents[a].incarnation, self.uavs[i].publisher);
        let reason = reject(c, i, tick, inc, publisher, expected, &self.own[i], self.z[i], self.set.climb_horizon);
        if self.book(i, tick, &m, reason) {
            // An uninformed UAV's state tail is zero the whole run and not kept
            // (World::apply_command): its 1,280 bytes are not copied out of shared memory either.
            cmds[i].copy_from(c, self.informed[i]);
        }
    }

    /// A hello, or a command for a UAV that is not live: taken here (true), or else a command to
    /// judge (false).
    pub(super) fn screen(&mut self, i: usize, m: &Received) -> bool {
        let a = self.uavs[i].agent;
        let agent = &mut self.agents[a];
        if m.tick == READY_TICK {
            let inc = m.incarnation;
            if m.version != WIRE_VERSION {
                self.refuse_hello(a, i, inc, info::Refusal::Version);
            } else if !m.says_secret(&self.set.secret) {
                self.refuse_hello(a, i, inc, info::Refusal::WrongSecret);
            } else if m.uav as usize != i {
                self.refuse_hello(a, i, inc, info::Refusal::NotItsUav);
            } else if !self.set.spawns(a)
                && inc == agent.incarnation + 1
                && agent.restarts < self.set.restart.max_restarts
            {
                // An agent started by hand comes back as its next incarnation (its own
                // supervisor restarted it): it owes every hello again, this one the first. One
                // that is still live to the host was replaced before any transport said so.
                if matches!(agent.status, Status::Live | Status::Starting) {
                    self.lose(a, LossPath::Replaced);
                }
                let agent = &mut self.agents[a];
                agent.incarnation += 1;
                agent.restarts += 1;
                agent.status = Status::Starting;
                agent.started = Instant::now();
                agent.hello_missing = agent.uavs.len();
                self.touch(a);
                return self.screen(i, m);
            } else if inc == agent.incarnation && agent.status == Status::Starting {
                self.uavs[i].publisher = Some(m.publisher);
                agent.hello_missing = agent.hello_missing.saturating_sub(1);
                agent.last_seen = Instant::now();
                if agent.hello_missing == 0 {
                    self.agent_ready(a);
                }
            } else if inc == agent.incarnation && agent.status == Status::Live {
                self.refuse_hello(a, i, inc, info::Refusal::Taken);
            } else if !self.set.spawns(a) && inc == agent.incarnation + 1 {
                self.refuse_hello(a, i, inc, info::Refusal::RestartsExhausted);
            } else {
                self.refuse_hello(a, i, inc, info::Refusal::WrongIncarnation);
            }
            return true;
        }
        if !self.uavs[i].live {
            self.faults.count_rejected(Reject::NotLive);
            return true;
        }
        false
    }

    /// The bookkeeping of a judged command of a live UAV (`reason`: why it is rejected, if it
    /// is): answers, latency, rejects, faulty agents. Whether it applies (then the caller copies
    /// it into the UAV's command slot).
    pub(super) fn book(&mut self, i: usize, tick: u64, m: &Received, reason: Option<Reject>) -> bool {
        let a = self.uavs[i].agent;
        let realtime = self.set.period.is_some();
        let agent = &mut self.agents[a];
        let late = m.tick < tick && reason == Some(Reject::WrongTick);
        let newer = self.uavs[i].last_tick.is_none_or(|t| m.tick > t);
        match reason {
            None => {
                agent.invalid_streak = 0;
                agent.last_seen = Instant::now();
                if !self.uavs[i].answered {
                    self.uavs[i].answered = true;
                    self.pending = self.pending.saturating_sub(1);
                    self.lat.record_command(a, self.uavs[i].sent_ns, m.recv_stamp_ns, m.send_stamp_ns, m.recv_ns);
                    self.last_cmd_ns = self.last_cmd_ns.max(m.recv_ns);
                }
                self.uavs[i].last_tick = Some(m.tick);
                true
            }
            Some(_) if late && realtime && newer && m.incarnation == agent.incarnation => {
                // Realtime: a late command applies at the next tick.
                agent.last_seen = Instant::now();
                self.uavs[i].last_tick = Some(m.tick);
                true
            }
            Some(r) => {
                let r_named = if late { Reject::Late } else { r };
                self.faults.count_rejected(r_named);
                let d = crate::validate::detail(
                    m,
                    r_named,
                    i,
                    tick,
                    agent.incarnation,
                    &self.own[i],
                    self.z[i],
                    self.set.climb_horizon,
                );
                let d = crate::RejectDetail {
                    reason: r_named.name().into(),
                    uav: i,
                    agent: a,
                    tick,
                    field: d.field.into(),
                    value: d.value,
                    limit: d.limit,
                };
                // The log names the first rejection of each reason.
                if self.faults.rejected.get(d.reason.as_str()) == Some(&1) {
                    eprintln!("columba host: rejected a command of {d}");
                }
                self.tell_reject(a, &d);
                if self.faults.rejected_detail.len() < crate::MAX_REJECT_DETAIL {
                    self.faults.rejected_detail.push(d);
                }
                let agent = &mut self.agents[a];
                if !self.uavs[i].answered && counts_as_answer(m.tick, reason, tick) {
                    self.uavs[i].answered = true;
                    self.pending = self.pending.saturating_sub(1);
                }
                // Garbage from the UAV's own agent counts against it.
                if !late && r.is_garbage() {
                    agent.invalid_streak += 1;
                    if agent.invalid_streak >= FAULTY_STREAK {
                        self.lose(a, LossPath::Faulty);
                    }
                }
                false
            }
        }
    }

    pub(super) fn agent_ready(&mut self, a: usize) {
        let agent = &mut self.agents[a];
        let restarted = agent.incarnation > 0;
        agent.status = Status::Live;
        let tick = self.now.tick;
        for i in agent.uavs.clone() {
            self.uavs[i].live = true;
            // Ready in the middle of a tick: it was not sent this tick's views (an incarnation
            // before it may have been), so it owes no answer to it.
            self.uavs[i].viewed = false;
            self.uavs[i].since_tick = tick;
            self.lost_changes.push((i, false));
        }
        if restarted {
            self.faults.restarts.push(RestartEvent {
                agent: a,
                uavs: self.agents[a].uavs.clone().collect(),
                incarnation: self.agents[a].incarnation,
                t_s: self.now.t_s,
            });
        }
        let (first, inc) = (self.agents[a].uavs.start, self.agents[a].incarnation);
        // Its liveness is the hello's sender's from now on (bound once the link is back).
        if let Some(p) = self.uavs[first].publisher {
            self.binds.push((a, p));
        }
        let text = format!("agent {a} incarnation {inc}: every UAV said hello; the agent is live");
        self.verdict(a, first, inc, columba_model::info::VERDICT_ACCEPTED, "", &text);
    }
}
