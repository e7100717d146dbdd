//! The in-process transport: agents are threads of the host process, views and commands move as
//! recycled boxes through crossbeam channels. No process boundary: the lower bound of what
//! distribution costs.
//!
//! Faults: a kill (`--kill`, `--chaos`, a lost agent) throws the thread's kill switch and the
//! thread ends at its next poll ([`super::agent`]); the host notices the finished thread
//! (loss path `thread-exit`) and restarts it by policy as a new thread with a new incarnation.
//! A thread that ignores the stop is ended the same way; one that never polls again (stuck in
//! foreign code) is left detached and reported as `thread running`: in one process there is
//! nothing stronger.
use super::agent::{FromAgent, InprocAgent, ToAgent};
use crate::link::{AgentConfig, AgentEnd, HostLink, LossPath, ThreadEnd};
use anyhow::Result;
use columba_model::batch::{self, ViewBatchWriter, view_batch_words};
use columba_model::wire::{Command, STOP_TICK, View};
use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, bounded, unbounded};
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// One agent thread (its current incarnation).
struct AgentThread {
    cfg: AgentConfig,
    to_agent: Option<Sender<ToAgent>>,
    returns: Option<Sender<Vec<u64>>>,
    kill: Arc<AtomicBool>,
    handle: Option<JoinHandle<ThreadEnd>>,
    /// How the thread ended, once joined.
    exit: Option<ThreadEnd>,
}

impl AgentThread {
    fn finished(&self) -> bool {
        self.handle.as_ref().is_none_or(|h| h.is_finished())
    }

    fn join_if_finished(&mut self) {
        if self.handle.as_ref().is_some_and(|h| h.is_finished())
            && let Some(h) = self.handle.take()
        {
            self.exit = Some(h.join().unwrap_or(ThreadEnd::Panicked));
        }
    }

    fn throw_kill_switch(&mut self) -> bool {
        let running = !self.finished();
        self.kill.store(true, Ordering::Relaxed);
        if let Some(tx) = &self.to_agent {
            // Never block on a full queue: the switch alone ends the thread at its next poll.
            let _ = tx.try_send(ToAgent::Kill);
        }
        running
    }
}

pub struct InprocHost {
    agents: Vec<AgentThread>,
    tx_cmd: Sender<FromAgent>,
    from_agents: Receiver<FromAgent>,
    uav_agent: Vec<usize>,
    /// Per agent: the command batches it sent.
    inbox: Vec<VecDeque<Vec<u64>>>,
    /// View batch buffers: they travel to the agents and back.
    views: Vec<Vec<u64>>,
    /// Per agent: its view batch of the tick being written.
    batches: Vec<Option<(Vec<u64>, ViewBatchWriter)>>,
    scratch: Box<View>,
    body: AgentThreadFn,
}

/// The body of an agent's thread: serve `link` as `cfg` says until stopped or killed (the kill
/// switch is thrown); returns how the thread ended (`agents[].exit`).
pub type AgentThreadFn = fn(InprocAgent, &AgentConfig, Arc<AtomicBool>) -> ThreadEnd;

impl InprocHost {
    /// The transport for `agents` (agent `a` at `a`) over `n_uavs` UAVs, each agent's thread
    /// running `body`; the threads start with [`HostLink::start_agent`].
    pub fn new(agents: Vec<AgentConfig>, n_uavs: usize, body: AgentThreadFn) -> InprocHost {
        let mut uav_agent = vec![0; n_uavs];
        for (a, cfg) in agents.iter().enumerate() {
            for &u in &cfg.uavs {
                uav_agent[u] = a;
            }
        }
        let agents: Vec<AgentThread> = agents
            .into_iter()
            .map(|cfg| AgentThread {
                cfg,
                to_agent: None,
                returns: None,
                kill: Arc::new(AtomicBool::new(false)),
                handle: None,
                exit: None,
            })
            .collect();
        let (tx_cmd, from_agents) = unbounded::<FromAgent>();
        let n_agents = agents.len();
        InprocHost {
            agents,
            tx_cmd,
            from_agents,
            uav_agent,
            inbox: (0..n_agents).map(|_| VecDeque::new()).collect(),
            views: Vec::new(),
            batches: (0..n_agents).map(|_| None).collect(),
            scratch: View::boxed(),
            body,
        }
    }

    fn take(&mut self, m: FromAgent) {
        if let Some(v) = m.views {
            self.views.push(v);
        }
        if let Some(q) = self.inbox.get_mut(m.agent) {
            q.push_back(m.cmds);
        }
    }

    fn pump(&mut self) {
        while let Ok(m) = self.from_agents.try_recv() {
            self.take(m);
        }
    }

    /// Waits up to `d` for every agent thread to finish.
    fn wait_finished(&self, d: Duration) {
        let until = Instant::now() + d;
        while self.agents.iter().any(|t| !t.finished()) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(1));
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
    fn start_agent(&mut self, a: usize, incarnation: u32) -> Result<()> {
        let t = &mut self.agents[a];
        // The previous incarnation was killed; give it a moment to end, else leave it detached.
        t.throw_kill_switch();
        let until = Instant::now() + Duration::from_secs(1);
        while !t.finished() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(1));
        }
        t.join_if_finished();
        t.handle = None;
        let mut cfg = t.cfg.clone();
        cfg.incarnation = incarnation;
        let (tx_view, rx_view) = bounded::<ToAgent>(4 * cfg.uavs.len() + 4);
        let (tx_ret, rx_ret) = unbounded::<Vec<u64>>();
        let link = InprocAgent::new(a, rx_view, self.tx_cmd.clone(), rx_ret);
        let kill = Arc::new(AtomicBool::new(false));
        let switch = kill.clone();
        let name = format!("columba-agent-{a}");
        let body = self.body;
        let handle = std::thread::Builder::new().name(name).spawn(move || body(link, &cfg, switch))?;
        *t = AgentThread {
            cfg: t.cfg.clone(),
            to_agent: Some(tx_view),
            returns: Some(tx_ret),
            kill,
            handle: Some(handle),
            exit: None,
        };
        Ok(())
    }
    fn kill(&mut self, a: usize) -> bool {
        self.agents[a].throw_kill_switch()
    }
    fn exit_of(&self, a: usize) -> AgentEnd {
        AgentEnd::Thread(self.agents[a].exit.unwrap_or(ThreadEnd::Running))
    }
    fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
        let a = self.uav_agent[i];
        fill(&mut self.scratch);
        let k = self.agents[a].cfg.uavs.len();
        if self.batches[a].is_none() {
            let mut words = self.views.pop().unwrap_or_default();
            words.resize(view_batch_words(k), 0);
            self.batches[a] = Some((words, ViewBatchWriter::new(a as u32)));
        }
        let (words, w) = self.batches[a].as_mut().expect("made above");
        w.push(words, &self.scratch).map_err(|e| anyhow::anyhow!("view batch of agent {a}: {e}"))
    }
    fn send(&mut self, a: usize) -> Result<()> {
        let Some((mut words, w)) = self.batches[a].take() else { return Ok(()) };
        w.finish(&mut words, columba_os::mono_ns(), STOP_TICK);
        if let Some(tx) = &self.agents[a].to_agent
            && let Err(e) = tx.try_send(ToAgent::Views(words))
            && let ToAgent::Views(words) = e.into_inner()
        {
            // Its queue is full (a stuck agent): the batch is dropped, the deadline will tell.
            self.views.push(words);
        }
        Ok(())
    }
    fn send_stop(&mut self, a: usize) -> Result<()> {
        if let Some(tx) = &self.agents[a].to_agent {
            let _ = tx.try_send(ToAgent::Stop);
        }
        Ok(())
    }
    fn wake(&mut self, _a: usize) -> Result<()> {
        Ok(())
    }
    fn drain(&mut self, a: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()> {
        self.pump();
        let k = self.agents[a].cfg.uavs.len();
        while let Some(b) = self.inbox[a].pop_front() {
            if let Ok((_, cmds)) = batch::commands(&b, k) {
                cmds.iter().for_each(|c| f(c, a as u128));
            }
            if let Some(r) = &self.agents[a].returns {
                let _ = r.send(b);
            }
        }
        Ok(())
    }
    fn has_command(&mut self, a: usize) -> bool {
        if self.inbox[a].is_empty() {
            self.pump();
        }
        !self.inbox[a].is_empty()
    }
    fn wait(&mut self, timeout: Duration, woken: &mut Vec<usize>) -> Result<()> {
        crate::link::agents_with_inbox(&self.inbox, woken);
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
            let a = m.agent;
            if !woken.contains(&a) {
                woken.push(a);
            }
            self.take(m);
        }
        Ok(())
    }
    fn dead_path(&self, _a: usize) -> LossPath {
        LossPath::ThreadExit
    }
    fn dead_agents(&mut self, dead: &mut Vec<crate::link::DeadAgent>) {
        let at = std::time::Instant::now();
        for (a, t) in self.agents.iter_mut().enumerate() {
            if t.handle.is_some() && t.finished() {
                t.join_if_finished();
                dead.push(crate::link::DeadAgent { agent: a, seen_at: at, pid: None });
            } else if t.handle.is_none() && t.exit.is_some() {
                dead.push(crate::link::DeadAgent { agent: a, seen_at: at, pid: None });
            }
        }
    }
    fn stop_all(&mut self, _n_agents: usize) {
        for t in &self.agents {
            if let Some(tx) = &t.to_agent {
                let _ = tx.try_send(ToAgent::Stop);
            }
        }
        self.wait_finished(Duration::from_secs(2));
        // Those that ignored the stop.
        for t in &mut self.agents {
            if !t.finished() {
                t.throw_kill_switch();
            }
        }
        self.wait_finished(Duration::from_secs(1));
        for (a, t) in self.agents.iter_mut().enumerate() {
            t.join_if_finished();
            if let Some(h) = t.handle.take() {
                eprintln!("columba host: in-process agent {a} did not end; its thread is left detached");
                drop(h);
            }
            t.to_agent = None;
            t.returns = None;
        }
    }
}
