//! The agent side of the Unix-domain-socket baseline: one stream to the host, views and
//! commands as bincode frames (`crate::frame`), every byte copied through the kernel.
use super::frame::{Frame, frame_bytes, read_frames, words_of, write_frame};
use crate::doubles::{self, Misbehave};
use crate::link::{AgentConfig, AgentLink, Answer, Served};
use anyhow::{Context, Result};
use columba_model::batch::{self, ViewBatchReader, command_batch_words};
use columba_model::wire::WIRE_VERSION;
use columba_os::mono_ns;
use std::collections::VecDeque;
use std::io::{Read, Write};
use std::os::unix::io::AsRawFd;
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

pub struct UdsAgent {
    stream: UnixStream,
    inbuf: Vec<u8>,
    outbuf: Vec<u8>,
    views: VecDeque<(u64, Vec<u8>)>,
    stop: bool,
    closed: bool,
    /// A view batch's words, and the command batch written back.
    words: Vec<u64>,
    cmds: Vec<u64>,
    agent: u32,
    k: usize,
    misbehave: Option<Misbehave>,
}

impl UdsAgent {
    /// Connects to the host's socket and sends one hello per UAV.
    pub fn connect(cfg: &AgentConfig) -> Result<UdsAgent> {
        doubles::at_process_start(cfg.misbehave);
        let path = cfg.space.uds_socket();
        let deadline = Instant::now() + cfg.open_timeout;
        let stream = loop {
            match UnixStream::connect(&path) {
                Ok(s) => break s,
                Err(e) if Instant::now() >= deadline => {
                    return Err(e).with_context(|| format!("connecting to {}", path.display()));
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        };
        stream.set_nonblocking(true)?;
        let mut a = UdsAgent {
            stream,
            inbuf: Vec::with_capacity(1 << 16),
            outbuf: Vec::with_capacity(1 << 14),
            views: VecDeque::new(),
            stop: false,
            closed: false,
            words: Vec::new(),
            cmds: vec![0; command_batch_words(cfg.uavs.len())],
            agent: cfg.agent as u32,
            k: cfg.uavs.len(),
            misbehave: cfg.misbehave,
        };
        for &u in &cfg.uavs {
            let hello = Frame::Hello {
                agent: cfg.agent as u32,
                uav: u as u32,
                incarnation: cfg.incarnation,
                secret: cfg.secret,
            };
            write_frame(&hello, &mut a.outbuf);
        }
        a.flush()?;
        Ok(a)
    }

    fn flush(&mut self) -> Result<()> {
        while !self.outbuf.is_empty() {
            match self.stream.write(&self.outbuf) {
                Ok(0) => anyhow::bail!("host closed the socket"),
                Ok(n) => {
                    self.outbuf.drain(..n);
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => self.wait_fd(true, 100)?,
                Err(e) => return Err(e.into()),
            }
        }
        Ok(())
    }

    fn pump(&mut self) -> Result<()> {
        let mut chunk = [0u8; 1 << 16];
        loop {
            match self.stream.read(&mut chunk) {
                Ok(0) => {
                    self.closed = true;
                    break;
                }
                Ok(n) => self.inbuf.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) => return Err(e.into()),
            }
        }
        let (views, stop) = (&mut self.views, &mut self.stop);
        read_frames(&mut self.inbuf, |f| match f {
            Frame::Views(b) => views.push_back((mono_ns(), b)),
            Frame::Stop => *stop = true,
            _ => {}
        })
        .map_err(anyhow::Error::msg)
    }

    /// Waits until the stream is readable (`write` false) or writable (`write` true), or
    /// `timeout_ms` passed.
    fn wait_fd(&self, write: bool, timeout_ms: i32) -> Result<()> {
        let fd = columba_os::PollFd { fd: self.stream.as_raw_fd(), read: !write, write, ready: false };
        columba_os::poll(&mut [fd], timeout_ms);
        Ok(())
    }
}

impl AgentLink for UdsAgent {
    /// The command batch's slots are zeroed before every batch.
    fn own_command_buffers(&self) -> bool {
        true
    }

    fn serve_ready(&mut self, answer: &mut dyn Answer) -> Result<Served> {
        self.pump()?;
        let mut n = 0;
        while let Some((recv, bytes)) = self.views.pop_front() {
            words_of(&bytes, &mut self.words).context("a view frame of partial words")?;
            let mut views = ViewBatchReader::new(&self.words).context("a view batch")?;
            let head = *views.header();
            if crate::link::batch_is_stop(&head)? {
                self.stop = true;
                break;
            }
            self.cmds.fill(0);
            let (out, cmds) = batch::commands_mut(&mut self.cmds, self.k);
            (out.version, out.agent, out.tick, out.incarnation) =
                (WIRE_VERSION, self.agent, head.tick, head.incarnation);
            let m = answer.answer(&mut views, cmds, recv).context("a view batch")?;
            out.n_commands = m as u32;
            n += m;
            let used = command_batch_words(m);
            write_frame(&Frame::Commands(frame_bytes(&self.cmds, used)), &mut self.outbuf);
            if doubles::is(self.misbehave, Misbehave::OtherUavService) && m > 0 {
                // Misbehaviour: also command the next agent's first UAV, on our own stream (the
                // only one we have); the host knows which agent each stream belongs to.
                let mut forged = vec![0u64; command_batch_words(1)];
                let (fh, fc) = batch::commands_mut(&mut forged, 1);
                (fh.version, fh.agent, fh.tick, fh.incarnation) =
                    (WIRE_VERSION, self.agent, head.tick, head.incarnation);
                let (_, mine) = batch::commands(&self.cmds, self.k).expect("written above");
                fc[0] = mine[m - 1];
                fc[0].uav = (self.agent as usize * self.k + self.k) as u32;
                write_frame(&Frame::Commands(frame_bytes(&forged, forged.len())), &mut self.outbuf);
            }
        }
        self.flush()?;
        if self.stop {
            return Ok(Served::Stop);
        }
        Ok(Served::Views(n))
    }

    fn notify_done(&mut self) -> Result<()> {
        // The command bytes themselves wake the host.
        Ok(())
    }

    fn has_views(&mut self) -> bool {
        self.pump().is_ok() && (!self.views.is_empty() || self.stop || self.closed)
    }

    fn block(&mut self, timeout: Duration) -> Result<()> {
        self.wait_fd(false, timeout.as_millis().min(i32::MAX as u128) as i32)
    }

    fn host_gone(&mut self) -> bool {
        let _ = self.pump();
        self.closed
    }
}
