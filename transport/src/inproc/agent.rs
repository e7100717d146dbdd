//! The agent side of the in-process transport: the agent is a thread, views and commands move
//! through crossbeam channels as boxes that are recycled (the no-process-boundary lower bound).
//!
//! Faults mean what they can mean for a thread. A thread cannot be killed from outside (there is
//! no signal for one thread that leaves the host intact), so a kill is cooperative: the host
//! throws the agent's kill switch and sends [`ToAgent::Kill`]; the thread ends at its next poll
//! (a hung test double unwinds out of its hang), and the host sees the thread finished.
use crate::doubles::{self, Misbehave};
use crate::link::{AgentConfig, AgentLink, Answer, Served};
use anyhow::{Context, Result};
use columba_model::batch::{self, ViewBatchReader, command_batch_words};
use columba_model::wire::{Command, READY_TICK, WIRE_VERSION};
use columba_os::mono_ns;
use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::time::Duration;

/// Host → agent.
pub enum ToAgent {
    /// The agent's view batch of a tick (`model::batch`).
    Views(Vec<u64>),
    Stop,
    /// End the thread now, without answering anything else.
    Kill,
}

/// Agent → host: a command batch and the view batch's buffer back for reuse. `agent` is set by
/// the agent's link, which the host built: it says which agent sent the commands.
pub struct FromAgent {
    pub agent: usize,
    pub cmds: Vec<u64>,
    pub views: Option<Vec<u64>>,
}

pub struct InprocAgent {
    agent: usize,
    /// UAVs of the agent.
    k: usize,
    rx: Receiver<ToAgent>,
    tx: Sender<FromAgent>,
    pending: Option<ToAgent>,
    /// Command batch buffers: they travel to the host and back.
    pool: Vec<Vec<u64>>,
    returned: Receiver<Vec<u64>>,
    gone: bool,
    misbehave: Option<Misbehave>,
}

impl InprocAgent {
    pub fn new(agent: usize, rx: Receiver<ToAgent>, tx: Sender<FromAgent>, returned: Receiver<Vec<u64>>) -> Self {
        InprocAgent { agent, k: 0, rx, tx, pending: None, pool: Vec::new(), returned, gone: false, misbehave: None }
    }

    /// A zeroed command batch buffer for `k` commands.
    fn command_batch(&mut self, k: usize) -> Vec<u64> {
        while let Ok(c) = self.returned.try_recv() {
            self.pool.push(c);
        }
        let mut b = self.pool.pop().unwrap_or_default();
        b.clear();
        b.resize(command_batch_words(k), 0);
        b
    }

    /// One hello per UAV in one batch, as over the other transports (and the agent's test
    /// double, if any).
    pub fn hello(&mut self, cfg: &AgentConfig) {
        self.misbehave = cfg.misbehave;
        self.k = cfg.uavs.len();
        let mut b = self.command_batch(self.k);
        let (head, cmds) = batch::commands_mut(&mut b, self.k);
        (head.version, head.agent, head.tick, head.incarnation) =
            (WIRE_VERSION, self.agent as u32, READY_TICK, cfg.incarnation);
        for (c, &u) in cmds.iter_mut().zip(&cfg.uavs) {
            *c = Command::hello(u as u32, cfg.incarnation, &cfg.secret);
        }
        if self.tx.send(FromAgent { agent: self.agent, cmds: b, views: None }).is_err() {
            self.gone = true;
        }
    }
}

impl AgentLink for InprocAgent {
    fn serve_ready(&mut self, answer: &mut dyn Answer) -> Result<Served> {
        let mut n = 0;
        loop {
            if killed() {
                return Err(Killed.into());
            }
            let msg = match self.pending.take() {
                Some(m) => m,
                None => match self.rx.try_recv() {
                    Ok(m) => m,
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => {
                        self.gone = true;
                        break;
                    }
                },
            };
            match msg {
                ToAgent::Stop => return Ok(Served::Stop),
                ToAgent::Kill => return Err(Killed.into()),
                ToAgent::Views(words) => {
                    let recv = mono_ns();
                    let mut views = ViewBatchReader::new(&words).context("a view batch")?;
                    let head = *views.header();
                    let mut out = self.command_batch(self.k);
                    let (oh, cmds) = batch::commands_mut(&mut out, self.k);
                    (oh.version, oh.agent, oh.tick, oh.incarnation) =
                        (WIRE_VERSION, self.agent as u32, head.tick, head.incarnation);
                    let m = answer.answer(&mut views, cmds, recv).context("a view batch")?;
                    oh.n_commands = m as u32;
                    let forge = doubles::is(self.misbehave, Misbehave::OtherUavService);
                    let last = (forge && m > 0).then(|| cmds[m - 1]);
                    if self.tx.send(FromAgent { agent: self.agent, cmds: out, views: Some(words) }).is_err() {
                        self.gone = true;
                        break;
                    }
                    if let Some(mut c) = last {
                        // Misbehaviour: also command the next agent's first UAV (the host knows
                        // who sent it).
                        let mut b = self.command_batch(1);
                        let (fh, fc) = batch::commands_mut(&mut b, 1);
                        (fh.version, fh.agent, fh.tick, fh.incarnation) =
                            (WIRE_VERSION, self.agent as u32, head.tick, head.incarnation);
                        c.uav = ((self.agent + 1) * self.k) as u32;
                        fc[0] = c;
                        let _ = self.tx.send(FromAgent { agent: self.agent, cmds: b, views: None });
                    }
                    n += m;
                }
            }
        }
        Ok(Served::Views(n))
    }

    fn notify_done(&mut self) -> Result<()> {
        Ok(())
    }

    fn has_views(&mut self) -> bool {
        self.pending.is_some() || !self.rx.is_empty() || killed()
    }

    fn block(&mut self, timeout: Duration) -> Result<()> {
        if self.pending.is_none() {
            match self.rx.recv_timeout(timeout) {
                Ok(m) => self.pending = Some(m),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => self.gone = true,
            }
        }
        Ok(())
    }

    fn host_gone(&mut self) -> bool {
        self.gone
    }
}

/// Marks an in-process agent's thread as killed: its [`hang`] ends the thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Killed;

impl std::fmt::Display for Killed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("killed by the host")
    }
}

impl std::error::Error for Killed {}

thread_local! {
    /// Set on an in-process agent's thread: the host's kill switch for it.
    static KILL_SWITCH: std::cell::RefCell<Option<std::sync::Arc<std::sync::atomic::AtomicBool>>> =
        const { std::cell::RefCell::new(None) };
}

/// Gives the current thread (an in-process agent) a kill switch that [`hang`] obeys.
pub fn set_kill_switch(flag: std::sync::Arc<std::sync::atomic::AtomicBool>) {
    KILL_SWITCH.with(|k| *k.borrow_mut() = Some(flag));
}

/// Whether the host killed the current thread's agent.
pub fn killed() -> bool {
    KILL_SWITCH.with(|k| k.borrow().as_ref().is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed)))
}
