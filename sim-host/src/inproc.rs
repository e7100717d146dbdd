//! The in-process transport: agents are threads of the host process, views and commands move as
//! recycled boxes through crossbeam channels. No process boundary: the lower bound of what
//! distribution costs.
use crate::link::HostLink;
use anyhow::Result;
use columba_agent::AgentConfig;
use columba_agent::inproc::{FromAgent, InprocAgent, ToAgent};
use columba_core::wire::{Command, View};
use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, bounded, unbounded};
use std::collections::VecDeque;
use std::time::Duration;

pub struct InprocHost {
    to_agent: Vec<Sender<ToAgent>>,
    from_agents: Receiver<FromAgent>,
    returns: Vec<Sender<Box<Command>>>,
    uav_agent: Vec<usize>,
    inbox: Vec<VecDeque<Box<Command>>>,
    // Boxes travel through the channels and back: recycling them avoids copying 13 kB views.
    #[allow(clippy::vec_box)]
    views: Vec<Box<View>>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl InprocHost {
    /// Starts one agent thread per entry of `agents` (each config names its UAVs).
    pub fn start(agents: Vec<AgentConfig>, n_uavs: usize) -> Result<InprocHost> {
        let (tx_cmd, from_agents) = unbounded::<FromAgent>();
        let mut to_agent = Vec::new();
        let mut returns = Vec::new();
        let mut uav_agent = vec![0; n_uavs];
        let mut threads = Vec::new();
        for cfg in agents {
            for &u in &cfg.uavs {
                uav_agent[u] = cfg.agent;
            }
            let (tx_view, rx_view) = bounded::<ToAgent>(4 * cfg.uavs.len() + 4);
            let (tx_ret, rx_ret) = unbounded::<Box<Command>>();
            let link = InprocAgent::new(cfg.agent, rx_view, tx_cmd.clone(), rx_ret);
            // Hello: as over the other transports, one per UAV.
            for &u in &cfg.uavs {
                let mut c = Box::new(Command::zeroed());
                c.version = columba_core::wire::WIRE_VERSION;
                c.uav = u as u32;
                c.tick = columba_core::ipc::READY_TICK;
                c.incarnation = cfg.incarnation;
                let _ = tx_cmd.send(FromAgent { agent: cfg.agent, cmd: c, view: None });
            }
            let name = format!("columba-agent-{}", cfg.agent);
            threads.push(std::thread::Builder::new().name(name).spawn(move || {
                if let Err(e) = columba_agent::inproc::run(link, &cfg) {
                    eprintln!("columba agent {} (in process): {e:#}", cfg.agent);
                }
            })?);
            to_agent.push(tx_view);
            returns.push(tx_ret);
        }
        Ok(InprocHost {
            to_agent,
            from_agents,
            returns,
            uav_agent,
            inbox: (0..n_uavs).map(|_| VecDeque::new()).collect(),
            views: Vec::new(),
            threads,
        })
    }

    fn take(&mut self, m: FromAgent) {
        if let Some(v) = m.view {
            self.views.push(v);
        }
        let u = m.cmd.uav as usize;
        if u < self.inbox.len() {
            self.inbox[u].push_back(m.cmd);
        }
    }

    fn pump(&mut self) {
        while let Ok(m) = self.from_agents.try_recv() {
            self.take(m);
        }
    }
}

impl HostLink for InprocHost {
    fn name(&self) -> &'static str {
        "inproc"
    }
    fn wake_name(&self) -> &'static str {
        "channel"
    }
    fn processes(&self) -> bool {
        false
    }
    fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
        let mut v = self.views.pop().unwrap_or_else(View::boxed);
        fill(&mut v);
        let _ = self.to_agent[self.uav_agent[i]].send(ToAgent::View(v));
        Ok(())
    }
    fn wake(&mut self, _a: usize) -> Result<()> {
        Ok(())
    }
    fn drain(&mut self, i: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()> {
        self.pump();
        let a = self.uav_agent[i];
        while let Some(c) = self.inbox[i].pop_front() {
            f(&c, a as u128);
            let _ = self.returns[a].send(c);
        }
        Ok(())
    }
    fn has_command(&mut self, i: usize) -> bool {
        if self.inbox[i].is_empty() {
            self.pump();
        }
        !self.inbox[i].is_empty()
    }
    fn wait(&mut self, timeout: Duration, woken: &mut Vec<usize>) -> Result<()> {
        woken.clear();
        // Commands already pulled into an inbox (by a drain for another UAV) count first.
        for (i, q) in self.inbox.iter().enumerate() {
            let a = self.uav_agent[i];
            if !q.is_empty() && !woken.contains(&a) {
                woken.push(a);
            }
        }
        if !woken.is_empty() {
            return Ok(());
        }
        match self.from_agents.recv_timeout(timeout) {
            Ok(m) => {
                woken.push(m.agent);
                self.take(m);
            }
            Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => {}
        }
        while let Ok(m) = self.from_agents.try_recv() {
            if !woken.contains(&m.agent) {
                woken.push(m.agent);
            }
            self.take(m);
        }
        Ok(())
    }
    fn dead_path(&self) -> &'static str {
        "thread-exit"
    }
    fn dead_agents(&mut self, dead: &mut Vec<usize>) {
        for (a, t) in self.threads.iter().enumerate() {
            if t.is_finished() {
                dead.push(a);
            }
        }
    }
    fn stop_all(&mut self, _n_uavs: usize, _n_agents: usize) {
        for tx in &self.to_agent {
            let _ = tx.send(ToAgent::Stop);
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}
