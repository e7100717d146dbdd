//! Supervision: losses on every path, the restart policy ([`decide`]), and fault injection.
use super::*;
use crate::faults::Restart;

/// The longest wait before a restart, however many came before.
const MAX_BACKOFF: Duration = Duration::from_secs(10);

/// What becomes of a lost agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Decision {
    /// Start a new incarnation at this instant.
    RestartAt(Instant),
    /// Its UAVs stay under the loss policy to the end.
    LostForGood,
}

/// The restart policy applied to an agent lost at `now` after `restarts` restarts: only agents
/// the host spawned restart, `on-failure` not after a clean exit of its own, at most
/// `max_restarts` times, after the backoff doubled per restart (at most [`MAX_BACKOFF`]).
pub(crate) fn decide(restart: &Restart, restarts: u32, exited_ok: bool, spawned: bool, now: Instant) -> Decision {
    let allowed = match restart.policy {
        RestartPolicy::Never => false,
        RestartPolicy::OnFailure => !exited_ok,
        RestartPolicy::Always => true,
    };
    if allowed && spawned && restarts < restart.max_restarts {
        let backoff = restart.backoff.saturating_mul(1 << restarts.min(16));
        Decision::RestartAt(now + backoff.min(MAX_BACKOFF))
    } else {
        Decision::LostForGood
    }
}

impl Host<'_> {
    /// The agent is lost: its UAVs follow the loss policy; restart it if the policy says so.
    pub(super) fn lose(&mut self, a: usize, path: LossPath) {
        let now = Instant::now();
        let agent = &mut self.agents[a];
        if matches!(agent.status, Status::Lost | Status::Restarting(_)) {
            return;
        }
        let injected = agent.killed_at.is_some();
        let since = agent.killed_at.unwrap_or(agent.last_seen);
        let detection_ms = now.duration_since(since).as_secs_f64() * 1e3;
        let exited_ok = self.sup.agents.iter().any(|p| p.agent == a && p.exit.is_some_and(|e| e.success()));
        for i in agent.uavs.clone() {
            let u = &mut self.uavs[i];
            if u.live && !u.answered {
                self.pending = self.pending.saturating_sub(1);
            }
            u.live = false;
            u.publisher = None;
            u.lost_count += 1;
            self.lost_changes.push((i, true));
            self.faults.losses.push(Loss {
                uav: i,
                agent: a,
                incarnation: agent.incarnation,
                t_s: self.now.t_s,
                path,
                detection_ms,
                injected,
            });
        }
        // Make sure the process is gone (a hung or faulty agent is still running).
        if let Some(k) = self.sup.agents.iter().position(|p| p.agent == a) {
            self.sup.signal(k, columba_os::SIGKILL);
        }
        // (While the link drains commands, after the drain: `end_lost_agents`.)
        match self.link.as_deref_mut() {
            Some(link) => {
                link.kill(a);
            }
            None => self.unended.push(a),
        }
        agent.status = match decide(&self.set.restart, agent.restarts, exited_ok, self.set.spawns(a), now) {
            Decision::RestartAt(at) => Status::Restarting(at),
            Decision::LostForGood => Status::Lost,
        };
        self.touch(a);
    }

    /// Ends the agents lost while the link was busy (see [`Host::lose`]).
    pub(super) fn end_lost_agents(&mut self) {
        while let Some(a) = self.unended.pop() {
            link!(self).kill(a);
        }
    }

    /// Reaps exited agents, checks iceoryx2 for dead nodes, and restarts agents that are due.
    pub(super) fn supervise(&mut self) -> Result<()> {
        if self.reaped.swap(false, Ordering::Relaxed) {
            for k in self.sup.reap() {
                let a = self.sup.agents[k].agent;
                if matches!(self.agents[a].status, Status::Live | Status::Starting) {
                    let exit = self.sup.agents[k].exit.and_then(|e| e.code());
                    if exit == Some(columba_transport::link::EXIT_PORTS_TAKEN) {
                        self.lose(a, LossPath::PortsTaken);
                        let next = match self.agents[a].status {
                            Status::Restarting(at) => {
                                format!("restart retried in {:?}", at.saturating_duration_since(Instant::now()))
                            }
                            _ => "no restart left: its UAVs stay lost".into(),
                        };
                        eprintln!(
                            "columba host: agent {a} (incarnation {}) found its ports held by another process; {next}",
                            self.agents[a].incarnation
                        );
                    } else {
                        self.lose(a, LossPath::Exit);
                    }
                }
            }
        }
        if self.last_node_check.elapsed() >= self.node_check_every {
            let t0 = Instant::now();
            let mut dead = Vec::new();
            link!(self).dead_agents(&mut dead);
            let any = !dead.is_empty();
            for d in dead {
                let a = d.agent;
                // Seen before the current incarnation started: that was the one before.
                if a >= self.agents.len()
                    || d.seen_at < self.agents[a].started
                    || !matches!(self.agents[a].status, Status::Live | Status::Starting)
                {
                    continue;
                }
                // A node that died in a process the host did not spawn as this agent says
                // nothing about the agent (an impostor's, named like it): nobody is killed.
                if self.set.spawns(a) && d.pid.is_some_and(|p| p != self.agents[a].pid) {
                    self.faults.impostor_nodes += 1;
                    continue;
                }
                let path = link!(self).dead_path(a);
                self.lose(a, path);
            }
            if any {
                // Free the dead nodes' ports so a restarted agent can open them again.
                link!(self).cleanup_dead();
            }
            self.last_node_check = Instant::now();
            self.node_check_every = NODE_CHECK.max(t0.elapsed() * NODE_CHECK_DUTY);
        }
        let now = Instant::now();
        for a in 0..self.agents.len() {
            if let Status::Restarting(at) = self.agents[a].status
                && now >= at
            {
                // The old process must be gone and its stale ports freed before the new one opens them.
                if let Some(k) = self.sup.agents.iter().position(|p| p.agent == a) {
                    self.sup.signal(k, columba_os::SIGKILL);
                    self.sup.wait_exit(k);
                }
                link!(self).cleanup_dead();
                self.agents[a].incarnation += 1;
                self.agents[a].restarts += 1;
                self.spawn(a)?;
            }
        }
        self.flush_info();
        Ok(())
    }

    pub(super) fn inject_faults(&mut self) {
        let t = self.now.t_s;
        for k in 0..self.set.kills.len() {
            let kill = self.set.kills[k];
            if !self.kills_done[k] && t + 1e-9 >= kill.t && kill.uav < self.uavs.len() {
                self.kills_done[k] = true;
                let a = self.uavs[kill.uav].agent;
                self.kill_agent(a);
            }
        }
        let dt = self.set.dt_ctrl;
        // Only agents the host spawned can be killed.
        let live: Vec<usize> =
            (0..self.agents.len()).filter(|&a| self.agents[a].status == Status::Live && self.set.spawns(a)).collect();
        if let Some(c) = self.chaos.as_mut()
            && let Some(pick) = c.draw(dt, live.len())
        {
            self.kill_agent(live[pick]);
        }
    }

    pub(super) fn kill_agent(&mut self, a: usize) {
        let killed = match self.sup.agents.iter().position(|p| p.agent == a && p.running()) {
            Some(k) => {
                self.sup.signal(k, columba_os::SIGKILL);
                true
            }
            // In-process agents: the transport ends the thread.
            None => link!(self).kill(a),
        };
        if killed {
            self.agents[a].killed_at = Some(Instant::now());
            self.faults.injected_kills += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(policy: RestartPolicy) -> Restart {
        Restart { policy, max_restarts: 3, backoff: Duration::from_millis(100) }
    }

    #[test]
    fn the_restart_policy_decides_by_policy_origin_and_count() {
        let now = Instant::now();
        let after = |ms| Decision::RestartAt(now + Duration::from_millis(ms));
        let on_failure = policy(RestartPolicy::OnFailure);
        // The backoff doubles per restart; the fourth loss is for good.
        assert_eq!(decide(&on_failure, 0, false, true, now), after(100));
        assert_eq!(decide(&on_failure, 1, false, true, now), after(200));
        assert_eq!(decide(&on_failure, 2, false, true, now), after(400));
        assert_eq!(decide(&on_failure, 3, false, true, now), Decision::LostForGood);
        // A clean exit of its own is no failure; `always` restarts it anyway.
        assert_eq!(decide(&on_failure, 0, true, true, now), Decision::LostForGood);
        assert_eq!(decide(&policy(RestartPolicy::Always), 0, true, true, now), after(100));
        assert_eq!(decide(&policy(RestartPolicy::Never), 0, false, true, now), Decision::LostForGood);
        // Agents started by hand are never restarted by the host.
        assert_eq!(decide(&policy(RestartPolicy::Always), 0, false, false, now), Decision::LostForGood);
    }

    #[test]
    fn the_backoff_is_capped() {
        let now = Instant::now();
        let many = Restart { policy: RestartPolicy::Always, max_restarts: 100, backoff: Duration::from_secs(1) };
        assert_eq!(decide(&many, 5, false, true, now), Decision::RestartAt(now + MAX_BACKOFF));
        assert_eq!(decide(&many, 60, false, true, now), Decision::RestartAt(now + MAX_BACKOFF));
        let huge = Restart { backoff: Duration::MAX, ..many };
        assert_eq!(decide(&huge, 1, false, true, now), Decision::RestartAt(now + MAX_BACKOFF));
    }
}
