//! The host side of the Unix-domain-socket baseline transport: one listening socket, one stream
//! per agent, bincode frames (`crate::frame`); views and commands are copied into and out
//! of the kernel. Agents are `columba agent --transport uds` processes.
use super::frame::{Frame, frame_bytes, read_frames, words_of, write_frame};
use crate::ipc::RunSpace;
use crate::link::{HostLink, OutBatches, Packing, drain_inbox};
use anyhow::{Context, Result};
use columba_model::batch;
use columba_model::wire::{Command, View};
use columba_os::PollFd;
use std::collections::VecDeque;
use std::io::{Read, Write};
use std::os::unix::io::AsRawFd;
use std::os::unix::net::{UnixListener, UnixStream};
use std::time::Duration;

/// The sender of a frame on a stream that has not said hello.
const UNKNOWN: u128 = u128::MAX;

struct Conn {
    stream: UnixStream,
    inbuf: Vec<u8>,
    outbuf: Vec<u8>,
    closed: bool,
}

pub struct UdsHost {
    listener: UnixListener,
    path: std::path::PathBuf,
    /// Connections not yet identified by a hello.
    pending: Vec<Conn>,
    /// Per agent, once identified.
    conns: Vec<Option<Conn>>,
    packing: Packing,
    /// Per agent: commands (hellos turned into commands with tick = READY_TICK) and the agent
    /// whose stream carried them ([`UNKNOWN`] before its hello): the publisher the host checks.
    /// A command from a stream not yet identified waits with the agent of its UAV.
    inbox: Vec<VecDeque<(Command, u128)>>,
    batches: OutBatches,
    dead: Vec<usize>,
}

impl UdsHost {
    pub fn create(space: &RunSpace, packing: Packing) -> Result<UdsHost> {
        let n_agents = packing.agents();
        let path = space.uds_socket();
        let _ = std::fs::remove_file(&path);
        let listener = UnixListener::bind(&path).with_context(|| format!("binding {}", path.display()))?;
        listener.set_nonblocking(true)?;
        Ok(UdsHost {
            listener,
            path,
            pending: Vec::new(),
            conns: (0..n_agents).map(|_| None).collect(),
            packing,
            inbox: vec![VecDeque::new(); n_agents],
            batches: OutBatches::new(packing),
            dead: Vec::new(),
        })
    }

    fn accept(&mut self) {
        while let Ok((s, _)) = self.listener.accept() {
            if s.set_nonblocking(true).is_ok() {
                self.pending.push(Conn { stream: s, inbuf: Vec::new(), outbuf: Vec::new(), closed: false });
            }
        }
    }

    /// Reads everything available from every connection and sorts it into the inboxes.
    fn pump(&mut self) {
        self.accept();
        let mut chunk = [0u8; 1 << 16];
        // (index into pending, the agent its hello named, if any), highest index first.
        let mut done = Vec::new();
        for (k, c) in self.pending.iter_mut().enumerate() {
            read_into(c, &mut chunk);
            let mut agent = None;
            let (inbox, packing) = (&mut self.inbox, self.packing);
            let _ = read_frames(&mut c.inbuf, |f| push_frame(f, inbox, packing, &mut agent));
            if agent.is_some() || c.closed {
                done.push((k, agent.filter(|_| !c.closed)));
            }
        }
        for (k, a) in done.into_iter().rev() {
            let c = self.pending.swap_remove(k);
            let Some(a) = a else { continue };
            if a < self.conns.len() {
                // A new incarnation: whatever its predecessor's stream did is history, and a
                // disconnection of that stream not yet reported must not count against it.
                self.conns[a] = Some(c);
                self.dead.retain(|&d| d != a);
            }
        }
        for (a, slot) in self.conns.iter_mut().enumerate() {
            let Some(c) = slot.as_mut() else { continue };
            read_into(c, &mut chunk);
            let (inbox, packing) = (&mut self.inbox, self.packing);
            let mut from = Some(a);
            let _ = read_frames(&mut c.inbuf, |f| push_frame(f, inbox, packing, &mut from));
            flush(c);
            if c.closed {
                self.dead.push(a);
                *slot = None;
            }
        }
    }
}

fn read_into(c: &mut Conn, chunk: &mut [u8]) {
    loop {
        match c.stream.read(chunk) {
            Ok(0) => {
                c.closed = true;
                break;
            }
            Ok(n) => c.inbuf.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
            Err(_) => {
                c.closed = true;
                break;
            }
        }
    }
}

fn flush(c: &mut Conn) {
    while !c.outbuf.is_empty() {
        match c.stream.write(&c.outbuf) {
            Ok(0) => {
                c.closed = true;
                break;
            }
            Ok(n) => {
                c.outbuf.drain(..n);
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
            Err(_) => {
                c.closed = true;
                break;
            }
        }
    }
}

/// Sorts one frame into the inboxes. `agent` is the stream's agent once known; a hello on a
/// stream not yet identified sets it.
fn push_frame(f: Frame, inbox: &mut [VecDeque<(Command, u128)>], packing: Packing, agent: &mut Option<usize>) {
    match f {
        Frame::Hello { agent: a, uav, incarnation, secret } => {
            let from = *agent.get_or_insert(a as usize);
            if let Some(q) = inbox.get_mut(from) {
                q.push_back((Command::hello(uav, incarnation, &secret), from as u128));
            }
        }
        Frame::Commands(b) => {
            let mut words = Vec::new();
            let k = agent.map_or(packing.per_agent, |a| packing.uavs(a).len());
            let Some(()) = words_of(&b, &mut words) else { return };
            let Ok((_, cmds)) = batch::commands(&words, k) else { return };
            for c in cmds {
                let to = agent.unwrap_or_else(|| packing.agent_of(c.uav as usize));
                if let Some(q) = inbox.get_mut(to) {
                    q.push_back((*c, agent.map_or(UNKNOWN, |a| a as u128)));
                }
            }
        }
        _ => {}
    }
}

impl HostLink for UdsHost {
    fn name(&self) -> &'static str {
        "uds"
    }
    fn wake_name(&self) -> &'static str {
        "socket"
    }
    fn processes(&self) -> bool {
        true
    }
    fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
        let a = self.packing.agent_of(i);
        if self.conns[a].is_none() {
            return Ok(());
        }
        self.batches.publish(a, fill)
    }
    fn send(&mut self, a: usize) -> Result<()> {
        let Some(words) = self.batches.finish(a) else { return Ok(()) };
        if let Some(c) = self.conns[a].as_mut() {
            write_frame(&Frame::Views(frame_bytes(words, words.len())), &mut c.outbuf);
        }
        Ok(())
    }
    fn send_stop(&mut self, a: usize) -> Result<()> {
        if let Some(c) = self.conns[a].as_mut() {
            write_frame(&Frame::Stop, &mut c.outbuf);
            flush(c);
        }
        Ok(())
    }
    fn wake(&mut self, a: usize) -> Result<()> {
        if let Some(c) = self.conns[a].as_mut() {
            flush(c);
        }
        Ok(())
    }
    fn drain(&mut self, a: usize, f: &mut dyn FnMut(&Command, u128)) -> Result<()> {
        self.pump();
        drain_inbox(&mut self.inbox[a], f);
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
        let read = |fd| PollFd { fd, read: true, write: false, ready: false };
        let mut fds = vec![read(self.listener.as_raw_fd())];
        let mut who = vec![usize::MAX];
        for c in &self.pending {
            fds.push(read(c.stream.as_raw_fd()));
            who.push(usize::MAX);
        }
        for (a, c) in self.conns.iter().enumerate() {
            if let Some(c) = c {
                fds.push(PollFd { fd: c.stream.as_raw_fd(), read: true, write: !c.outbuf.is_empty(), ready: false });
                who.push(a);
            }
        }
        let ms = timeout.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32;
        columba_os::poll(&mut fds, ms);
        for (p, &a) in fds.iter().zip(&who) {
            if p.ready && a != usize::MAX {
                woken.push(a);
            }
        }
        self.pump();
        // Every agent with something in its inbox (commands or hellos just identified).
        for (a, q) in self.inbox.iter().enumerate() {
            if !q.is_empty() && !woken.contains(&a) {
                woken.push(a);
            }
        }
        Ok(())
    }
    fn dead_path(&self, _a: usize) -> crate::link::LossPath {
        crate::link::LossPath::Disconnected
    }
    fn dead_agents(&mut self, dead: &mut Vec<crate::link::DeadAgent>) {
        let at = std::time::Instant::now();
        self.pump();
        dead.extend(self.dead.drain(..).map(|agent| crate::link::DeadAgent { agent, seen_at: at, pid: None }));
    }
    fn stop_all(&mut self, _n_agents: usize) {
        for c in self.conns.iter_mut().flatten() {
            write_frame(&Frame::Stop, &mut c.outbuf);
            flush(c);
        }
    }
}

impl Drop for UdsHost {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}
