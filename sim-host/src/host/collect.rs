//! Taking commands in: draining the transport, hellos, and each command's bookkeeping after its
//! validation (`validate.rs`): answers, latency, rejects, faulty agents.
use super::*;

impl Host<'_> {
    /// Polls the UAVs of the agents in `self.woken` (those not yet answered, if the link says so).
    pub(super) fn poll_woken(&mut self, tick: u64) -> Result<()> {
        let woken = std::mem::take(&mut self.woken);
        let all = !self.link.poll_unanswered_only();
        for &a in &woken {
            for i in self.agents[a].uavs.clone() {
                if all || !self.uavs[i].answered {
                    self.poll_uav(i, tick)?;
                }
            }
        }
        self.woken = woken;
        Ok(())
    }

    /// Polls the agents the link says answered already, without waiting.
    pub(super) fn collect_early(&mut self, tick: u64) -> Result<()> {
        self.link.answered_early(&mut self.woken);
        self.poll_woken(tick)
    }

    /// Drains every UAV (hello phase).
    pub(super) fn poll_all(&mut self, tick: u64) -> Result<()> {
        if self.shard.is_some() {
            self.sync_shards();
            self.run_lanes(Pass::Drain, tick, Instant::now())?;
            self.take_collected(tick);
            return Ok(());
        }
        for i in 0..self.uavs.len() {
            self.poll_uav(i, tick)?;
        }
        Ok(())
    }

    /// Drains UAV `i`'s commands: hellos, this tick's answer, and everything to reject.
    pub(super) fn poll_uav(&mut self, i: usize, tick: u64) -> Result<()> {
        let recv_ns = mono_ns();
        let mut inbox = std::mem::take(&mut self.inbox);
        // An uninformed UAV's state tail is zero the whole run and not kept (World::apply_command):
        // its 1,280 bytes are not copied out of shared memory either.
        let tail = self.world.is_informed(i);
        let mut n = 0;
        self.link.drain(i, &mut |c, p| {
            // The subscriber buffers at most 2; keep the newest few.
            if n == INBOX {
                inbox.rotate_left(1);
                n -= 1;
            }
            inbox[n].0.copy_from(c, tail);
            inbox[n].1 = p;
            n += 1;
        })?;
        // By reference: a command is 1.5 kB.
        for (c, publisher) in &inbox[..n] {
            self.take_command(i, tick, c, *publisher, recv_ns);
        }
        self.inbox = inbox;
        Ok(())
    }

    /// Takes one command for UAV `i` received at `recv_ns`: a hello, this tick's answer, or
    /// something to reject.
    pub(super) fn take_command(&mut self, i: usize, tick: u64, c: &Command, publisher: u128, recv_ns: u64) {
        let a = self.uavs[i].agent;
        let realtime = matches!(self.cfg.mode, Mode::Realtime { .. });
        let tail = self.world.is_informed(i);
        let agent = &mut self.agents[a];
        if c.tick == READY_TICK {
            if c.incarnation == agent.incarnation && c.uav as usize == i && agent.status == Status::Starting {
                self.uavs[i].publisher = Some(publisher);
                agent.hello_missing = agent.hello_missing.saturating_sub(1);
                agent.last_seen = Instant::now();
                if agent.hello_missing == 0 {
                    self.agent_ready(a);
                }
            } else {
                self.faults.count_rejected(Reject::StrayHello);
            }
            return;
        }
        if !self.uavs[i].live {
            self.faults.count_rejected(Reject::NotLive);
            return;
        }
        let own = self.own[i];
        let z = self.world.uav_state(i).pos[2];
        let reason = reject(
            c,
            i,
            tick,
            agent.incarnation,
            publisher,
            self.uavs[i].publisher,
            &own,
            z,
            self.cfg.scenario.params.t_h,
        );
        let late = c.tick < tick && reason == Some(Reject::WrongTick);
        let newer = self.uavs[i].last_tick.is_none_or(|t| c.tick > t);
        match reason {
            None => {
                agent.invalid_streak = 0;
                agent.last_seen = Instant::now();
                if !self.uavs[i].answered {
                    self.uavs[i].answered = true;
                    self.pending = self.pending.saturating_sub(1);
                    self.lat.record_command(self.uavs[i].sent_ns, c.recv_stamp_ns, c.send_stamp_ns, recv_ns);
                    self.last_cmd_ns = self.last_cmd_ns.max(recv_ns);
                }
                self.uavs[i].last_tick = Some(c.tick);
                self.cmds[i].copy_from(c, tail);
            }
            Some(_) if late && realtime && newer && c.incarnation == agent.incarnation => {
                // Realtime: a late command applies at the next tick.
                agent.last_seen = Instant::now();
                self.uavs[i].last_tick = Some(c.tick);
                self.cmds[i].copy_from(c, tail);
            }
            Some(r) => {
                self.faults.count_rejected(if late { Reject::Late } else { r });
                if !self.uavs[i].answered && counts_as_answer(c, reason, tick) {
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
            }
        }
    }

    pub(super) fn agent_ready(&mut self, a: usize) {
        let agent = &mut self.agents[a];
        let restarted = agent.incarnation > 0;
        agent.status = Status::Live;
        let tick = self.world.tick();
        for i in agent.uavs.clone() {
            self.uavs[i].live = true;
            self.uavs[i].since_tick = tick;
            self.world.set_lost(i, false);
        }
        if restarted {
            self.faults.restarts.push(RestartEvent {
                agent: a,
                uavs: self.agents[a].uavs.clone().collect(),
                incarnation: self.agents[a].incarnation,
                t_s: self.world.time(),
            });
        }
    }
}
