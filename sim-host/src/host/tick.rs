//! The host's tick loop, and its control stage for `world::tick`: each range's neighbourhoods and
//! views published and its agents woken (on the range's thread: the sharded host's lanes), then
//! the commands collected until every live UAV answered or the deadline.
use super::*;

impl Host<'_> {
    pub(super) fn fly(
        &mut self,
        world: &mut World,
        ticker: &mut HostTicker,
        stop: &AtomicBool,
        t_start: Instant,
        on_tick: &mut impl FnMut(&World),
    ) -> Result<HostReport> {
        let _pin = self.start(world, ticker, stop)?;
        let period = self.set.period;
        let mut loop_start = Instant::now();
        self.next_tick_at = loop_start;
        let mut interrupted = false;
        while world.outcome().is_none() {
            if stop.load(Ordering::Relaxed) {
                interrupted = true;
                break;
            }
            let tick = world.tick();
            if tick == self.set.warmup_ticks && tick > 0 {
                loop_start = Instant::now();
                self.lat = Latencies::new(self.agents.len());
                self.phase_ns = [0; PHASES];
                self.phase_ticks = 0;
                self.last_batch_sum = 0;
            }
            self.sync_world(world);
            self.inject_faults();
            let st = ticker.tick_with(world, self)?;
            let t = Instant::now();
            on_tick(world);
            self.record_phases(&st, t.elapsed());
            if let Some(p) = period
                && Instant::now() > self.next_tick_at + p / 2
            {
                self.rt.overruns += 1;
            }
        }
        let loop_s = loop_start.elapsed().as_secs_f64();
        self.stop_agents(ticker);
        Ok(self.report(world, t_start, loop_s, period.is_some(), interrupted))
    }

    /// Applies the losses and returns since the last call to `world`, logging each change of a
    /// flag at the tick's `phase`.
    fn apply_lost(&mut self, world: &mut World, phase: Phase) {
        let tick = world.tick();
        for (i, lost) in self.lost_changes.drain(..) {
            if world.is_lost(i) != lost {
                self.control_log.lost_flag(tick, i, phase, lost);
                world.set_lost(i, lost);
            }
        }
    }

    /// Logs how each UAV's command of `tick` applies ([`Control::applies`]) against the
    /// in-process tick, after the gather's flags: the command of the tick's own view when the
    /// world does not flag the UAV lost.
    fn log_applied(&mut self, world: &World, tick: u64, cmds: &[Command]) {
        for (i, cmd) in cmds.iter().enumerate() {
            let applies = Control::<Box<dyn LaneLink>>::applies(self, world, i);
            let in_process = !world.is_lost(i);
            let how = match (applies, in_process) {
                (false, true) => Applied::Skipped,
                (false, false) => Applied::AsInProcess,
                (true, true) if cmd.tick == tick => Applied::AsInProcess,
                (true, _) => Applied::Substituted(cmd),
            };
            self.control_log.applied(tick, i, how);
        }
    }

    /// [`Host::apply_lost`] before the tick's views, then reads what the host needs of the world
    /// while a tick borrows it.
    pub(super) fn sync_world(&mut self, world: &mut World) {
        self.apply_lost(world, Phase::BeforeViews);
        self.now = Now { tick: world.tick(), t_s: world.time() };
        for (i, z) in self.z.iter_mut().enumerate() {
            *z = world.uav_state(i).pos[2];
        }
    }

    /// The tick's phases (`HostPhases`) from its stages; `after` is what ran after the step.
    fn record_phases(&mut self, st: &columba_world::tick::Stages, after: Duration) {
        let ns = |s: f64| (s * 1e9) as u64;
        let publish = self.published_ns.saturating_sub(self.first_pub).min(ns(st.lanes));
        let phases = [ns(st.prepare), publish, ns(st.lanes) - publish + ns(st.gather), ns(st.apply), ns(st.step)];
        for (sum, p) in self.phase_ns.iter_mut().zip(phases) {
            *sum += p;
        }
        self.phase_ns[PHASES - 1] += after.as_nanos() as u64;
        self.phase_ticks += 1;
    }

    /// Agent by agent: its UAVs' neighbourhoods and views, then its wake-up, so the first agents
    /// compute while the host still works for the others; every few agents, the answers already in.
    fn publish_all(&mut self, f: &Frozen, lists: &mut Lists, cmds: &mut [Command], tick: u64) -> Result<()> {
        if self.set.notifies {
            for (l, a) in self.live_agents.iter_mut().zip(&self.agents) {
                *l = a.status == Status::Live;
            }
            link!(self).begin_tick(tick, &self.live_agents);
        }
        let mut since_look = 0;
        for a in 0..self.agents.len() {
            for i in self.agents[a].uavs.clone() {
                // Every UAV, published or not: the dynamics checks read every UAV's lists.
                lists.prepare_uav(f, i);
                self.uavs[i].answered = false;
                self.uavs[i].viewed = self.uavs[i].live;
                if !self.uavs[i].live {
                    continue;
                }
                self.pending += 1;
                let stamp = mono_ns();
                self.uavs[i].sent_ns = stamp;
                let inc = self.agents[a].incarnation;
                let lists = &*lists;
                link!(self).publish(i, &mut |v| {
                    lists.fill_own_view(f, i, v);
                    v.incarnation = inc;
                })?;
            }
            link!(self).send(a)?;
            if self.set.notifies && self.agents[a].status == Status::Live {
                link!(self).wake(a)?;
            }
            // Every GATE_WAKE_UAVS views, the answers already in (agents woken first are done
            // before the last views are out): fewer left to collect after the last answer.
            since_look += self.agents[a].uavs.len();
            if since_look >= GATE_WAKE_UAVS {
                since_look = 0;
                self.collect_early(tick, cmds)?;
            }
        }
        link!(self).flush_wakes();
        self.published_ns = mono_ns();
        Ok(())
    }

    /// Collects until every live UAV answered or the deadline (realtime: the period's end).
    fn wait_answers(&mut self, tick: u64, cmds: &mut [Command]) -> Result<()> {
        let realtime = self.set.period.is_some();
        let spin_until = self.set.spin.map(|b| Instant::now() + b);
        loop {
            if self.pending == 0 && !realtime {
                return Ok(());
            }
            let now = Instant::now();
            if now >= self.deadline {
                return Ok(());
            }
            if spin_until.is_none_or(|t| now < t) || !self.set.notifies {
                for a in 0..self.agents.len() {
                    let waiting = self.agents[a].uavs.clone().any(|i| !self.uavs[i].answered);
                    if waiting && link!(self).has_command(a) {
                        self.poll_agent(a, tick, cmds)?;
                    }
                }
                std::thread::yield_now();
            } else {
                let left = self.deadline - now;
                let timeout = if self.pending == 0 { left } else { left.min(Duration::from_millis(20)) };
                link!(self).wait(timeout, &mut self.woken)?;
                let before = self.pending;
                self.poll_woken(tick, cmds)?;
                if self.pending == 0 {
                    self.last_batch_sum += before as u64;
                }
            }
            self.supervise()?;
        }
    }

    /// The end of a tick's collection: losses past the deadline, the tick latency, command ages.
    fn end_tick(&mut self, tick: u64) {
        let realtime = self.set.period.is_some();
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
                    && (!realtime || {
                        let last = u.last_tick.map_or(u.since_tick, |t| t.max(u.since_tick));
                        tick.saturating_sub(last) >= REALTIME_MISSED_PERIODS
                    })
            });
            if silent {
                self.lose(a, LossPath::Deadline);
            }
        }
        self.lat.tick.record_ns(self.last_cmd_ns.saturating_sub(self.first_pub));
        if !realtime {
            return;
        }
        for u in &self.uavs {
            if !u.live {
                continue;
            }
            if !u.answered {
                self.rt.deadline_misses += 1;
            }
            let Some(t) = u.last_tick else { continue };
            let age = tick.saturating_sub(t);
            self.age_sum += age;
            self.age_count += 1;
            self.rt.command_age_max_ticks = self.rt.command_age_max_ticks.max(age);
        }
    }

    /// Before a sharded tick's views: which UAVs get one and must answer.
    fn expect_answers(&mut self) {
        self.pending = 0;
        for u in &mut self.uavs {
            u.answered = false;
            u.viewed = u.live;
            self.pending += u.live as usize;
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
            t.z = self.z[i];
            t.tail = self.informed[i];
        }
    }

    /// One pass per lane of the sharded host (`lists` are the tick's ranges for a publishing
    /// pass), the last lane's to run on this thread.
    fn passes<'a>(
        &'a mut self,
        pass: Pass,
        tick: u64,
        frozen: Option<&'a Frozen<'a>>,
        lists: Vec<Option<Lists<'a>>>,
        cmds: Vec<&'a mut [Command]>,
    ) -> Lanes<'a, Box<dyn LaneLink>> {
        let sh = self.shard.as_mut().expect("a sharded host");
        let mut passes = Vec::with_capacity(sh.lane_uavs.len());
        let mut rest = &mut sh.uav_ticks[..];
        let lanes = lists.into_iter().zip(cmds).zip(sh.out.iter_mut()).enumerate();
        for (l, ((lists, cmds), out)) in lanes {
            let (uavs, r) = std::mem::take(&mut rest).split_at_mut(sh.lane_uavs[l].len());
            rest = r;
            let agents = sh.lane_agents[l].clone();
            passes.push(ShardPass {
                pass,
                tick,
                deadline: self.deadline,
                frozen,
                lists,
                first_agent: agents.start,
                agents: &sh.agent_ticks[agents.clone()],
                agent_uavs: &sh.agent_uavs[agents],
                first_uav: sh.lane_uavs[l].start,
                uavs,
                cmds,
                own: &self.own,
                t_h: self.set.climb_horizon,
                interrupt: &self.reaped,
                lane: l,
                out,
            });
        }
        let own = self.link.as_deref_mut().and_then(|l| l.own_lane()).expect("a sharded link has lanes");
        let mut last = passes.pop().expect("a lane");
        Lanes {
            pool: passes
                .into_iter()
                .map(|mut p| {
                    Box::new(move |lane: &mut Box<dyn LaneLink>| p.run(&mut **lane)) as Box<Job<'a, Box<dyn LaneLink>>>
                })
                .collect(),
            here: Box::new(move || last.run(own)),
        }
    }

    /// A pass of every lane of the sharded host that needs no world (collecting, draining).
    pub(super) fn run_pass(
        &mut self,
        pass: Pass,
        tick: u64,
        pool: &mut Pool<Box<dyn LaneLink>>,
        mut cmds: &mut [Command],
    ) -> Result<()> {
        let ranges = self.shard.as_ref().map_or(Vec::new(), |s| s.lane_uavs.clone());
        let slices: Vec<&mut [Command]> = ranges
            .iter()
            .map(|r| {
                let (mine, rest) = std::mem::take(&mut cmds).split_at_mut(r.len());
                cmds = rest;
                mine
            })
            .collect();
        {
            let lists = ranges.iter().map(|_| None).collect();
            let Lanes { pool: mut jobs, mut here } = self.passes(pass, tick, None, lists, slices);
            let mut refs: Vec<&mut Job<'_, Box<dyn LaneLink>>> = jobs.iter_mut().map(|j| &mut **j as _).collect();
            pool.run_with(&mut refs, &mut *here);
        }
        self.lane_errors()
    }

    /// The first error of the lanes' last passes.
    fn lane_errors(&mut self) -> Result<()> {
        let Some(sh) = self.shard.as_mut() else { return Ok(()) };
        match sh.out.iter_mut().find_map(|o| o.error.take()) {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Takes every command the host threads collected, UAV by UAV, in the order they came (each
    /// one that applies is in its slot already).
    pub(super) fn take_collected(&mut self, tick: u64) {
        for i in 0..self.uavs.len() {
            let Some(sh) = self.shard.as_mut() else { return };
            let t = &mut sh.uav_ticks[i];
            if t.inbox.is_empty() {
                continue;
            }
            let mut inbox = std::mem::take(&mut t.inbox);
            if t.viewed {
                self.uavs[i].sent_ns = t.sent_ns;
            }
            for (m, reason, copied) in inbox.drain(..) {
                if self.screen(i, &m) {
                    continue;
                }
                if reason.is_none() && !copied {
                    // Valid, but its UAV was not live when its host thread took it.
                    self.faults.count_rejected(Reject::NotLive);
                    continue;
                }
                self.book(i, tick, &m, reason);
            }
            if let Some(sh) = self.shard.as_mut() {
                sh.uav_ticks[i].inbox = inbox;
            }
        }
    }
}

/// The host's control stage of `world::tick`.
impl Control<Box<dyn LaneLink>> for Host<'_> {
    type Error = anyhow::Error;

    fn lanes<'a>(
        &'a mut self,
        f: &'a Frozen<'a>,
        lists: Vec<Lists<'a>>,
        mut cmds: Vec<&'a mut [Command]>,
    ) -> Lanes<'a, Box<dyn LaneLink>> {
        let tick = self.now.tick;
        self.first_pub = mono_ns();
        self.published_ns = self.first_pub;
        self.last_cmd_ns = self.first_pub;
        self.pending = 0;
        self.deadline = match self.set.period {
            None => Instant::now() + self.set.tick_timeout,
            Some(p) => {
                self.next_tick_at += p;
                self.next_tick_at
            }
        };
        if self.shard.is_some() {
            self.expect_answers();
            self.sync_shards();
            return self.passes(Pass::Publish, tick, Some(f), lists.into_iter().map(Some).collect(), cmds);
        }
        let (Some(mut lists), Some(cmds)) = (lists.into_iter().next(), cmds.pop()) else {
            unreachable!("an unsharded host has one range")
        };
        Lanes {
            pool: Vec::new(),
            here: Box::new(move || {
                if let Err(e) = self.publish_all(f, &mut lists, cmds, tick) {
                    self.lane_error = Some(e);
                }
            }),
        }
    }

    fn gather(&mut self, world: &mut World, cmds: &mut [Command], pool: &mut Pool<Box<dyn LaneLink>>) -> Result<()> {
        let tick = self.now.tick;
        if let Some(e) = self.lane_error.take() {
            return Err(e);
        }
        if self.shard.is_some() {
            self.lane_errors()?;
            if let Some(sh) = &self.shard {
                self.published_ns = sh.out.last().map_or(self.first_pub, |o| o.published_ns);
            }
            loop {
                self.take_collected(tick);
                self.supervise()?;
                if self.pending == 0 || Instant::now() >= self.deadline {
                    break;
                }
                self.sync_shards();
                self.run_pass(Pass::Collect, tick, pool, cmds)?;
            }
        } else {
            self.wait_answers(tick, cmds)?;
        }
        self.end_tick(tick);
        // (The clock and the heights read at the tick's start still hold: nothing has moved.)
        self.apply_lost(world, Phase::AfterGather);
        self.log_applied(world, tick, cmds);
        Ok(())
    }

    fn applies(&self, _world: &World, i: usize) -> bool {
        self.uavs[i].live && self.uavs[i].last_tick.is_some()
    }
}
