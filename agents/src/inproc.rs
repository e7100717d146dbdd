//! The agent side of the in-process transport: the agent is a thread, views and commands move
//! through crossbeam channels as boxes that are recycled (the no-process-boundary lower bound).
use crate::{AgentConfig, AgentLink, Served, stamped};
use anyhow::Result;
use columba_core::ipc::mono_ns;
use columba_core::wire::{Command, View};
use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::time::Duration;

/// Host → agent.
pub enum ToAgent {
    View(Box<View>),
    Stop,
}

/// Agent → host: the command and the view box back for reuse.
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
}

impl InprocAgent {
    pub fn new(agent: usize, rx: Receiver<ToAgent>, tx: Sender<FromAgent>, returned: Receiver<Box<Command>>) -> Self {
        InprocAgent { agent, rx, tx, pending: None, pool: Vec::new(), returned, gone: false }
    }
}

impl AgentLink for InprocAgent {
    fn serve_ready(&mut self, f: &mut dyn FnMut(&View, &mut Command)) -> Result<Served> {
        let mut n = 0;
        loop {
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
                ToAgent::View(view) => {
                    let recv = mono_ns();
                    while let Ok(c) = self.returned.try_recv() {
                        self.pool.push(c);
                    }
                    let mut cmd = self.pool.pop().unwrap_or_else(|| Box::new(Command::zeroed()));
                    stamped(recv, &mut cmd, &view, f);
                    if self.tx.send(FromAgent { agent: self.agent, cmd, view: Some(view) }).is_err() {
                        self.gone = true;
                        break;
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
        self.pending.is_some() || !self.rx.is_empty()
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

/// Runs an agent thread's loop.
pub fn run(mut link: InprocAgent, cfg: &AgentConfig) -> Result<crate::AgentExit> {
    crate::serve(&mut link, cfg)
}
