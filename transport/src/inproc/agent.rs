//! The agent side of the in-process transport: the agent is a thread, views and commands move
//! through crossbeam channels as boxes that are recycled (the no-process-boundary lower bound).
//!
//! Faults mean what they can mean for a thread. A thread cannot be killed from outside (there is
//! no signal for one thread that leaves the host intact), so a kill is cooperative: the host
//! throws the agent's kill switch and sends [`ToAgent::Kill`]; the thread ends at its next poll
//! (a hung test double unwinds out of its hang), and the host sees the thread finished.
use crate::doubles::{self, Misbehave};
use crate::link::{AgentConfig, AgentLink, Served, stamped};
use anyhow::Result;
use columba_model::wire::{Command, View};
use columba_os::mono_ns;
use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::time::Duration;

/// Host → agent.
pub enum ToAgent {
    View(Box<View>),
    Stop,
    /// End the thread now, without answering anything else.
    Kill,
}

/// Agent → host: the command and the view box back for reuse. `agent` is set by the agent's
/// link, which the host built: it says which agent sent the command.
pub struct FromAgent {
    pub agent: usize,
    pub cmd: Box<Command>,
    pub view: Option<Box<View>>,
}

pub struct InprocAgent {
    agent: usize,
    rx: Receiver<ToAgent>,
    tx: Sender<FromAgent>,
    pending: Option<ToAgent>,
    // Boxes travel through the channels and back: recycling them avoids copying 1.4 kB commands.
    #[allow(clippy::vec_box)]
    pool: Vec<Box<Command>>,
    returned: Receiver<Box<Command>>,
    gone: bool,
    misbehave: Option<Misbehave>,
}

impl InprocAgent {
    pub fn new(agent: usize, rx: Receiver<ToAgent>, tx: Sender<FromAgent>, returned: Receiver<Box<Command>>) -> Self {
        InprocAgent { agent, rx, tx, pending: None, pool: Vec::new(), returned, gone: false, misbehave: None }
    }

    fn command_box(&mut self) -> Box<Command> {
        while let Ok(c) = self.returned.try_recv() {
            self.pool.push(c);
        }
        self.pool.pop().unwrap_or_else(|| Box::new(Command::zeroed()))
    }

    /// One hello per UAV, as over the other transports (and the agent's test double, if any).
    pub fn hello(&mut self, cfg: &AgentConfig) {
        self.misbehave = cfg.misbehave;
        for &u in &cfg.uavs {
            let mut c = self.command_box();
            *c = Command::hello(u as u32, cfg.incarnation, &cfg.secret);
            if self.tx.send(FromAgent { agent: self.agent, cmd: c, view: None }).is_err() {
                self.gone = true;
            }
        }
    }
}

impl AgentLink for InprocAgent {
    fn serve_ready(&mut self, f: &mut dyn FnMut(&View, &mut Command)) -> Result<Served> {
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
                ToAgent::View(view) => {
                    let recv = mono_ns();
                    let mut cmd = self.command_box();
                    stamped(recv, &mut cmd, &view, f);
                    let forged = (doubles::is(self.misbehave, Misbehave::OtherUavService)).then(|| {
                        // Misbehaviour: also command the next UAV (the host knows who sent it).
                        let mut c = self.command_box();
                        *c = *cmd;
                        c.uav += 1;
                        c.v_c = view.own_params.v_min;
                        c
                    });
                    if self.tx.send(FromAgent { agent: self.agent, cmd, view: Some(view) }).is_err() {
                        self.gone = true;
                        break;
                    }
                    if let Some(c) = forged {
                        let _ = self.tx.send(FromAgent { agent: self.agent, cmd: c, view: None });
                    }
                    n += 1;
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
