//! The end of a run: stopping every agent, and the report.
use super::*;

impl Host<'_> {
    /// A stop view to every live UAV, then SIGTERM / SIGKILL for whatever is left.
    pub(super) fn stop_agents(&mut self, ticker: &mut HostTicker) {
        // Every entry says the run is over before the stops go out.
        self.finished = true;
        for a in 0..self.agents.len() {
            self.touch(a);
        }
        self.flush_info();
        if self.shard.is_some() {
            // Each host thread sends the stops of its agents.
            let (pool, _) = ticker.parts_mut();
            let stop = |lane: &mut Box<dyn LaneLink>| {
                for a in lane.agents() {
                    let _ = lane.send_stop(a);
                }
            };
            let mut jobs: Vec<_> = (1..pool.threads()).map(|_| stop).collect();
            let mut refs: Vec<&mut Job<'_, Box<dyn LaneLink>>> = jobs.iter_mut().map(|j| j as _).collect();
            pool.run_with(&mut refs, &mut || ());
        }
        link!(self).stop_all(self.agents.len());
        self.sup.stop_all(Duration::from_secs(2));
    }

    pub(super) fn report(
        &mut self,
        world: &World,
        t_start: Instant,
        loop_s: f64,
        realtime: bool,
        interrupted: bool,
    ) -> HostReport {
        let link = link!(self);
        // Every agent, spawned or not: its last process where the host spawned one.
        let agents = (0..self.agents.len())
            .map(|a| {
                let slot = &self.agents[a];
                let base = AgentInfo {
                    agent: a,
                    pid: None,
                    uavs: slot.uavs.clone().collect(),
                    incarnation: slot.incarnation,
                    exit: AgentEnd::External,
                    cpus: Vec::new(),
                    transport: link.agent_transport(a).into(),
                    latency: self.lat.agent(a),
                };
                if !link.processes() {
                    return AgentInfo { pid: Some(std::process::id()), exit: link.exit_of(a), ..base };
                }
                match self.sup.agents.iter().find(|p| p.agent == a) {
                    Some(p) => AgentInfo {
                        pid: Some(p.pid),
                        incarnation: p.incarnation,
                        exit: p.exit.map_or(AgentEnd::Running, AgentEnd::of),
                        cpus: p.cpus.clone(),
                        ..base
                    },
                    None => base,
                }
            })
            .collect();
        let mut summary = world.summary(t_start.elapsed().as_secs_f64());
        let target = self.set.target;
        for i in 0..self.uavs.len() {
            let u = &self.uavs[i];
            if u.lost_count == 0 {
                continue;
            }
            let pos = columba_model::math::v3(world.uav_state(i).pos);
            self.faults.outcomes.push(Outcome {
                uav: i,
                losses: u.lost_count,
                state: if u.live { UavFate::Restarted } else { UavFate::Lost },
                final_incarnation: self.agents[u.agent].incarnation,
                within_arrival: (pos - target).norm() < self.set.r_arrive,
            });
        }
        if !self.faults.losses.is_empty() {
            summary.clean = false;
        }
        if self.age_count > 0 {
            self.rt.command_age_mean_ticks = self.age_sum as f64 / self.age_count as f64;
        }
        let per_tick = |k: usize| self.phase_ns[k] as f64 / self.phase_ticks.max(1) as f64 / 1e3;
        let host_phases = HostPhases {
            ticks: self.phase_ticks,
            prepare_us: per_tick(0),
            publish_us: per_tick(1),
            wait_us: per_tick(2),
            apply_us: per_tick(3),
            step_us: per_tick(4),
            last_batch: self.last_batch_sum as f64 / self.phase_ticks.max(1) as f64,
        };
        HostReport {
            host_phases,
            ticks_per_s: summary.ticks.saturating_sub(self.set.warmup_ticks) as f64 / loop_s.max(1e-9),
            summary,
            run_id: self.set.space.run_id.clone(),
            mode: self.set.mode.into(),
            transport: link!(self).name().into(),
            wake: link!(self).wake_name().into(),
            wait: self.set.wait.name().into(),
            placement: if self.plan.host_cpu.is_some() { "spread" } else { "none" }.into(),
            host_cpu: self.plan.host_cpu,
            host_threads: self.shard.as_ref().map_or(1, |s| s.lane_uavs.len()),
            agent_threads: self.set.agent_threads,
            agents,
            latency: self.lat.report(),
            faults: std::mem::take(&mut self.faults),
            realtime: realtime.then(|| self.rt.clone()),
            interrupted,
            control_log: self.control_log.take(),
        }
    }
}
