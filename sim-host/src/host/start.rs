//! Starting a run's agents: their argv and CPU placement, the spawn, and the wait for every hello.
use super::*;

impl Host<'_> {
    /// Pins the host as planned (the guard unpins it when dropped), spawns every agent and waits
    /// for every agent's hello (or its loss) before tick 0.
    pub(super) fn start(
        &mut self,
        world: &mut World,
        ticker: &mut HostTicker,
        stop: &AtomicBool,
    ) -> Result<Option<crate::placement::HostPin>> {
        // Lockstep with spawned agent processes: pin as planned (the guard unpins at the end).
        let pin = if self.set.pins && link!(self).processes() {
            // A sharded host planned its cores before it started its threads.
            let plan = self
                .sharded_plan
                .clone()
                .unwrap_or_else(|| crate::placement::spread(&crate::placement::allowed_cpus(), self.agents.len()));
            match plan.host_cpu.map(crate::placement::HostPin::pin) {
                Some(Ok(g)) => {
                    self.plan = plan;
                    Some(g)
                }
                // Not allowed to pin (or one core): run unpinned.
                _ => None,
            }
        } else {
            None
        };
        // What agents read before their hello (agents started by hand may be waiting for it).
        let scenario = self.set.scenario.clone();
        self.announce_run(&scenario, self.set.tick_timeout);
        for a in 0..self.agents.len() {
            // Spawning hundreds of agents on a busy machine takes seconds: stay interruptible.
            if stop.load(Ordering::Relaxed) {
                anyhow::bail!("interrupted while starting agents");
            }
            self.spawn(a)?;
        }
        // Every agent's hello (or its loss) before tick 0.
        let ready_deadline = Instant::now() + self.set.ready_timeout;
        while self.agents.iter().any(|a| matches!(a.status, Status::Starting | Status::Restarting(_))) {
            if stop.load(Ordering::Relaxed) {
                anyhow::bail!("interrupted while waiting for agents");
            }
            if Instant::now() >= ready_deadline {
                let missing: Vec<usize> =
                    (0..self.agents.len()).filter(|&a| self.agents[a].status != Status::Live).take(10).collect();
                // Why hellos may be missing: those the host refused, by reason.
                let refused: Vec<String> = [Reject::WrongSecret, Reject::Version, Reject::StrayHello]
                    .iter()
                    .filter_map(|r| self.faults.rejected.get(r.name()).map(|n| format!("{n} {r}")))
                    .collect();
                let why = if refused.is_empty() {
                    String::new()
                } else {
                    format!(" (hellos refused: {})", refused.join(", "))
                };
                anyhow::bail!("agents {missing:?} not ready after {:?}{why}", self.set.ready_timeout);
            }
            link!(self).wait(Duration::from_millis(10), &mut self.woken)?;
            self.poll_all(u64::MAX, ticker)?;
            self.supervise()?;
        }
        self.sync_world(world);
        if self.agents.iter().all(|a| a.status == Status::Lost) {
            anyhow::bail!("no agent came up");
        }
        Ok(pin)
    }

    pub(super) fn spawn(&mut self, a: usize) -> Result<()> {
        let Some(exe) = self.set.exe.clone().filter(|_| self.set.spawns(a)) else { return Ok(()) };
        let started = Instant::now();
        if !link!(self).processes() {
            // In-process agents are threads the transport starts.
            link!(self).start_agent(a, self.agents[a].incarnation)?;
            self.started(a, std::process::id(), started);
            return Ok(());
        }
        let slot = &self.agents[a];
        let r = slot.uavs.clone();
        let mut args = vec![
            "agent".to_string(),
            "--run".into(),
            self.set.space.run_id.clone(),
            "--agent".into(),
            a.to_string(),
            "--uavs".into(),
            format!("{}-{}", r.start, r.end - 1),
            "--wait".into(),
            self.set.wait.name().into(),
            "--incarnation".into(),
            slot.incarnation.to_string(),
            "--transport".into(),
            link!(self).agent_transport(a).into(),
            "--spawned".into(),
        ];
        args.extend(link!(self).agent_args(a));
        if self.set.agent_threads > 1 {
            args.extend(["--threads".into(), self.set.agent_threads.to_string()]);
        }
        if let Wait::Hybrid { spin_us } = self.set.wait {
            args.extend(["--spin-us".into(), spin_us.to_string()]);
        }
        for (ma, kind) in &self.set.misbehave {
            if *ma == a {
                args.extend(["--misbehave".into(), kind.clone()]);
            }
        }
        let placement = self.plan.agent_cpu.get(a).map(|&c| crate::placement::ChildPlacement::new(c));
        let mut launch = crate::supervisor::Launch { placement, ..Default::default() };
        if link!(self).agent_transport(a) == "zenoh" {
            launch.launcher = self.set.zenoh_launcher.clone();
        }
        // The secret by environment, never on the command line.
        launch.env.push((columba_transport::ipc::SECRET_ENV, columba_transport::ipc::secret_hex(&self.set.secret)));
        if let Some((fd, var)) = link!(self).inherited_fd(a) {
            launch.env.push((var, fd.to_string()));
            launch.keep_fd = Some(fd);
        }
        let pid = self
            .sup
            .spawn(&exe, &args, a, r, slot.incarnation, launch)
            .with_context(|| format!("spawning agent {a} ({})", exe.display()))?;
        self.started(a, pid, started);
        Ok(())
    }

    /// Agent `a`'s new incarnation (process `pid`) was started at `started`: it owes every hello.
    fn started(&mut self, a: usize, pid: u32, started: Instant) {
        let slot = &mut self.agents[a];
        slot.pid = pid;
        slot.started = started;
        slot.status = Status::Starting;
        slot.hello_missing = slot.uavs.len();
        slot.killed_at = None;
        slot.invalid_streak = 0;
        slot.last_seen = Instant::now();
        self.touch(a);
    }
}
