//! The host's tick loop: publish views and wake agents, collect until every live UAV answered
//! or the deadline, apply and step; and the sharded form of a tick over the host threads.
use super::*;

impl Host<'_> {
    pub(super) fn fly(
        &mut self,
        stop: &AtomicBool,
        t_start: Instant,
        on_tick: &mut impl FnMut(&World),
    ) -> Result<HostReport> {
        let _pin = self.start(stop)?;
        let dt_ctrl = self.cfg.scenario.params.dt_ctrl;
        let period = match self.cfg.mode {
            Mode::Lockstep => None,
            Mode::Realtime { factor } => Some(Duration::from_secs_f64(dt_ctrl / factor)),
        };
        let mut loop_start = Instant::now();
        let mut next_tick_at = loop_start;
        let mut interrupted = false;
        let own_buffers = self.link.own_view_buffers();
        while self.world.outcome().is_none() {
            if stop.load(Ordering::Relaxed) {
                interrupted = true;
                break;
            }
            let tick = self.world.tick();
            if tick == self.cfg.warmup_ticks && tick > 0 {
                loop_start = Instant::now();
                self.lat = Latencies::default();
                self.phase_ns = [0; PHASES];
                self.phase_ticks = 0;
                self.last_batch_sum = 0;
            }
            let mut phase = [0u64; PHASES + 1];
            phase[0] = mono_ns();
            self.inject_faults();
            // The snapshot now; each UAV's neighbourhood just before its view goes out, so the
            // first agents compute while the host still prepares the others.
            self.world.prepare_snapshot();
            let first_pub = mono_ns();
            phase[1] = first_pub;
            self.last_cmd_ns = first_pub;
            self.pending = 0;
            if self.shard.is_some() {
                let deadline = Instant::now() + self.cfg.tick_timeout;
                self.sharded_tick(tick, deadline)?;
                phase[2] = self.shard.as_ref().map_or(first_pub, |s| s.published_ns);
                phase[3] = mono_ns();
                self.finish_tick(tick, None, first_pub, &mut phase, on_tick);
                continue;
            }
            if self.cfg.wait.notifies() {
                let live = self.agents.iter().filter(|a| a.status == Status::Live).count();
                self.link.begin_tick(tick, live as u32);
            }
            // Agent by agent: its UAVs' neighbourhoods and views, then its wake-up, so the first agents
            // compute while the host still works for the others.
            let mut since_look = 0;
            for a in 0..self.agents.len() {
                for i in self.agents[a].uavs.clone() {
                    // Every UAV, published or not: the dynamics checks read every UAV's lists.
                    self.world.prepare_uav(i);
                    self.uavs[i].answered = false;
                    self.uavs[i].viewed = self.uavs[i].live;
                    if !self.uavs[i].live {
                        continue;
                    }
                    self.pending += 1;
                    let stamp = mono_ns();
                    self.uavs[i].sent_ns = stamp;
                    let inc = self.agents[a].incarnation;
                    let world = &self.world;
                    self.link.publish(i, &mut |v| {
                        if own_buffers {
                            world.fill_own_view(i, v);
                        } else {
                            world.fill_view(i, v);
                        }
                        v.send_stamp_ns = stamp;
                        v.incarnation = inc;
                    })?;
                }
                if self.cfg.wait.notifies() && self.agents[a].status == Status::Live {
                    self.link.wake(a)?;
                }
                // Every GATE_WAKE_UAVS views, the answers already in (agents woken first are done
                // before the last views are out): fewer left to collect after the last answer.
                since_look += self.agents[a].uavs.len();
                if since_look >= GATE_WAKE_UAVS {
                    since_look = 0;
                    self.collect_early(tick)?;
                }
            }
            self.link.flush_wakes();
            phase[2] = mono_ns();
            let deadline = match period {
                None => Instant::now() + self.cfg.tick_timeout,
                Some(p) => {
                    next_tick_at += p;
                    next_tick_at
                }
            };
            let spin_until = self.cfg.wait.spin_budget().map(|b| Instant::now() + b);
            loop {
                if self.pending == 0 && period.is_none() {
                    break;
                }
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                if spin_until.is_none_or(|t| now < t) || !self.cfg.wait.notifies() {
                    for i in 0..self.uavs.len() {
                        if !self.uavs[i].answered && self.link.has_command(i) {
                            self.poll_uav(i, tick)?;
                        }
                    }
                    std::thread::yield_now();
                } else {
                    let left = deadline - now;
                    let timeout = if self.pending == 0 { left } else { left.min(Duration::from_millis(20)) };
                    self.link.wait(timeout, &mut self.woken)?;
                    let before = self.pending;
                    self.poll_woken(tick)?;
                    if self.pending == 0 {
                        self.last_batch_sum += before as u64;
                    }
                }
                self.supervise()?;
            }
            phase[3] = mono_ns();
            self.finish_tick(tick, period, first_pub, &mut phase, on_tick);
            if let Some(p) = period
                && Instant::now() > next_tick_at + p / 2
            {
                self.rt.overruns += 1;
            }
        }
        let loop_s = loop_start.elapsed().as_secs_f64();
        self.stop_agents();
        Ok(self.report(t_start, loop_s, period.is_some(), interrupted))
    }

    /// The end of a tick: losses past the deadline, the tick latency, apply, step, phases.
    pub(super) fn finish_tick(
        &mut self,
        tick: u64,
        period: Option<Duration>,
        first_pub: u64,
        phase: &mut [u64; PHASES + 1],
        on_tick: &mut impl FnMut(&World),
    ) {
        // Lockstep: silent past the deadline = lost. Realtime: silent for two periods = lost.
        for a in 0..self.agents.len() {
            if self.agents[a].status != Status::Live {
                continue;
            }
            let silent = self.agents[a].uavs.clone().any(|i| {
                let u = &self.uavs[i];
                u.live
                    && u.viewed
                    && !u.answered
                    && match period {
                        None => true,
                        Some(_) => {
                            let last = u.last_tick.map_or(u.since_tick, |t| t.max(u.since_tick));
                            tick.saturating_sub(last) >= REALTIME_MISSED_PERIODS
                        }
                    }
            });
            if silent {
                self.lose(a, LossPath::Deadline);
            }
        }
        self.lat.tick.record_ns(self.last_cmd_ns.saturating_sub(first_pub));
        for i in 0..self.uavs.len() {
            if !self.uavs[i].live {
                continue;
            }
            if period.is_some() {
                if !self.uavs[i].answered {
                    self.rt.deadline_misses += 1;
                }
                let Some(t) = self.uavs[i].last_tick else { continue };
                let age = tick.saturating_sub(t);
                self.age_sum += age;
                self.age_count += 1;
                self.rt.command_age_max_ticks = self.rt.command_age_max_ticks.max(age);
            }
            if self.uavs[i].last_tick.is_some() {
                self.world.apply_command(i, &self.cmds[i]);
            }
        }
        phase[4] = mono_ns();
        self.world.step();
        on_tick(&self.world);
        phase[5] = mono_ns();
        for (k, ns) in self.phase_ns.iter_mut().enumerate() {
            *ns += phase[k + 1].saturating_sub(phase[k]);
        }
        self.phase_ticks += 1;
    }

    /// A sharded tick (`shard.rs`): every host thread publishes to and collects from its agents;
    /// then this thread takes what they collected, supervises, and has them collect again until
    /// every live UAV answered or the deadline passed.
    pub(super) fn sharded_tick(&mut self, tick: u64, deadline: Instant) -> Result<()> {
        self.pending = 0;
        for i in 0..self.uavs.len() {
            let u = &mut self.uavs[i];
            u.answered = false;
            u.viewed = u.live;
            self.pending += u.live as usize;
        }
        self.sync_shards();
        self.run_lanes(Pass::Publish, tick, deadline)?;
        loop {
            self.take_collected(tick);
            self.supervise()?;
            if self.pending == 0 || Instant::now() >= deadline {
                return Ok(());
            }
            self.sync_shards();
            self.run_lanes(Pass::Collect, tick, deadline)?;
        }
    }

    /// What the host threads must know of agents and UAVs for their next pass.
    pub(super) fn sync_shards(&mut self) {
        let Some(sh) = self.shard.as_mut() else { return };
        for (a, t) in sh.agent_ticks.iter_mut().enumerate() {
            *t = AgentTick { live: self.agents[a].status == Status::Live, incarnation: self.agents[a].incarnation };
        }
        for (i, t) in sh.uav_ticks.iter_mut().enumerate() {
            let u = &self.uavs[i];
            t.live = u.live;
            t.publisher = u.publisher;
            t.answered = u.answered;
            t.z = self.world.uav_state(i).pos[2];
            t.tail = self.world.is_informed(i);
        }
    }

    /// One pass of every host thread over its lane, the main thread's own on this thread.
    pub(super) fn run_lanes(&mut self, pass: Pass, tick: u64, deadline: Instant) -> Result<()> {
        let sh = self.shard.as_mut().expect("a sharded host");
        let (frozen, lists) = if pass == Pass::Publish {
            let (f, l) = self.world.split(&sh.cuts);
            (Some(f), l.into_iter().map(Some).collect())
        } else {
            (None, (0..sh.lane_uavs.len()).map(|_| None).collect::<Vec<_>>())
        };
        let mut passes = Vec::with_capacity(sh.lane_uavs.len());
        let mut rest = &mut sh.uav_ticks[..];
        for ((l, lists), taken) in lists.into_iter().enumerate().zip(sh.taken.iter_mut()) {
            let (uavs, r) = std::mem::take(&mut rest).split_at_mut(sh.lane_uavs[l].len());
            rest = r;
            let agents = sh.lane_agents[l].clone();
            passes.push(ShardPass {
                pass,
                tick,
                deadline,
                frozen: frozen.as_ref(),
                lists,
                first_agent: agents.start,
                agents: &sh.agent_ticks[agents.clone()],
                agent_uavs: &sh.agent_uavs[agents],
                first_uav: sh.lane_uavs[l].start,
                uavs,
                own: &self.own,
                t_h: self.cfg.scenario.params.t_h,
                interrupt: &self.reaped,
                gate: &sh.gate,
                lane: l,
                taken,
                published_ns: 0,
                error: None,
            });
        }
        run_lanes(&mut sh.workers, &mut passes, sh.ports)?;
        if let Some(p) = passes.last()
            && pass == Pass::Publish
        {
            sh.published_ns = p.published_ns;
        }
        for p in &mut passes {
            if let Some(e) = p.error.take() {
                return Err(e.context(format!("host thread of lane {}", p.lane)));
            }
        }
        Ok(())
    }

    /// Takes every command the host threads collected, UAV by UAV, in the order they came.
    pub(super) fn take_collected(&mut self, tick: u64) {
        for i in 0..self.uavs.len() {
            let Some(sh) = self.shard.as_mut() else { return };
            let t = &mut sh.uav_ticks[i];
            if t.n_inbox == 0 {
                continue;
            }
            let n = std::mem::take(&mut t.n_inbox);
            let inbox = std::mem::take(&mut t.inbox);
            if t.viewed {
                self.uavs[i].sent_ns = t.sent_ns;
            }
            for (c, publisher, recv_ns) in &inbox[..n] {
                self.take_command(i, tick, c, *publisher, *recv_ns);
            }
            if let Some(sh) = self.shard.as_mut() {
                sh.uav_ticks[i].inbox = inbox;
            }
        }
    }
}

/// Runs `passes[k]` on `workers[k]` and the last pass on this thread, all at once.
fn run_lanes(workers: &mut [Worker], passes: &mut [ShardPass], ports: &PortSet) -> Result<()> {
    match (workers.split_first_mut(), passes.split_first_mut()) {
        (Some((w, ws)), Some((p, ps))) => {
            let mut job = |ports: &PortSet| p.run(ports);
            w.alongside(&mut job, || run_lanes(ws, ps, ports))?
        }
        (None, Some((p, _))) => {
            p.run(ports);
            Ok(())
        }
        _ => Ok(()),
    }
}
