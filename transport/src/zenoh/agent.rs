//! The agent side of the Zenoh transport: a client session connected to the host's endpoint,
//! the agent's view subscriber (batches handed over by Zenoh's callback threads through a
//! channel), its command publisher and its liveliness token; the host's token tells it when the
//! host is gone.
use super::{ZenohOpts, alive_key, cmd_key, host_key, view_key, words_of};
use crate::doubles::{self, Misbehave};
use crate::link::{AgentConfig, AgentLink, Answer, Served};
use anyhow::{Context, Result, anyhow, bail};
use columba_model::batch::{self, ViewBatchReader, command_batch_words, view_batch_words};
use columba_model::wire::{Command, WIRE_VERSION};
use columba_os::mono_ns;
use crossbeam::channel::{Receiver, RecvTimeoutError, unbounded};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

/// What the view subscriber hands the agent: a batch's words and when they arrived, or word
/// that the host's token went away.
enum Event {
    Views(u64, Vec<u64>),
    HostGone,
}

pub struct ZenohAgent {
    rx: Receiver<Event>,
    /// A batch taken off the channel by a block, not yet served.
    held: Option<(u64, Vec<u64>)>,
    cmd: zenoh::pubsub::Publisher<'static>,
    /// This session's id, as every command put's attachment.
    me: [u8; 16],
    host_gone: Arc<AtomicBool>,
    cmds: Vec<u64>,
    agent: u32,
    k: usize,
    misbehave: Option<Misbehave>,
    _views: zenoh::pubsub::Subscriber<()>,
    _host: zenoh::pubsub::Subscriber<()>,
    _token: zenoh::liveliness::LivelinessToken,
    /// Last: the entities above are undeclared before it closes.
    _session: zenoh::Session,
}

impl ZenohAgent {
    /// Connects to the host's endpoint (retrying until `cfg.open_timeout`), waits for the host's
    /// token, declares the agent's keys and sends one hello per UAV.
    pub fn connect(cfg: &AgentConfig, opts: &ZenohOpts) -> Result<ZenohAgent> {
        doubles::at_process_start(cfg.misbehave);
        let run = &cfg.space.run_id;
        let deadline = Instant::now() + cfg.open_timeout;
        let session = loop {
            match zenoh::open(opts.config(false)?).wait() {
                Ok(s) => break s,
                Err(e) if Instant::now() >= deadline => {
                    bail!("connecting to the host at {} over Zenoh: {e}", opts.endpoint)
                }
                Err(_) => std::thread::sleep(Duration::from_millis(50)),
            }
        };
        let (tx, rx) = unbounded();
        let host_gone = Arc::new(AtomicBool::new(false));
        let (seen, gone, htx) = (Arc::new(AtomicBool::new(false)), host_gone.clone(), tx.clone());
        let seen_cb = seen.clone();
        let host = session
            .liveliness()
            .declare_subscriber(host_key(run))
            .history(true)
            .callback(move |s| match s.kind() {
                zenoh::sample::SampleKind::Put => seen_cb.store(true, Ordering::Release),
                zenoh::sample::SampleKind::Delete => {
                    gone.store(true, Ordering::Release);
                    let _ = htx.send(Event::HostGone);
                }
            })
            .wait()
            .map_err(|e| anyhow!("host liveliness subscriber: {e}"))?;
        while !seen.load(Ordering::Acquire) {
            if Instant::now() >= deadline {
                bail!("no host of run {run} at {} (its token did not appear in {:?})", opts.endpoint, cfg.open_timeout);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let k = cfg.uavs.len();
        let max = view_batch_words(k);
        let views = session
            .declare_subscriber(view_key(run, cfg.agent))
            .callback(move |s| {
                let recv = mono_ns();
                let mut words = Vec::new();
                if words_of(s.payload(), max, &mut words).is_some() {
                    let _ = tx.send(Event::Views(recv, words));
                }
            })
            .wait()
            .map_err(|e| anyhow!("view subscriber: {e}"))?;
        let cmd = session
            .declare_publisher(cmd_key(run, cfg.agent))
            .congestion_control(CongestionControl::Block)
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(|e| anyhow!("command publisher: {e}"))?;
        let token = session
            .liveliness()
            .declare_token(alive_key(run, cfg.agent))
            .wait()
            .map_err(|e| anyhow!("agent token: {e}"))?;
        let me = session.zid().to_le_bytes();
        let mut a = ZenohAgent {
            rx,
            held: None,
            cmd,
            me,
            host_gone,
            cmds: vec![0; command_batch_words(k)],
            agent: cfg.agent as u32,
            k,
            misbehave: cfg.misbehave,
            _views: views,
            _host: host,
            _token: token,
            _session: session,
        };
        let (head, cmds) = batch::commands_mut(&mut a.cmds, k);
        (head.version, head.agent, head.n_commands) = (WIRE_VERSION, cfg.agent as u32, k as u32);
        for (c, &u) in cmds.iter_mut().zip(&cfg.uavs) {
            *c = Command::hello(u as u32, cfg.incarnation, &cfg.secret);
        }
        a.put_cmds(command_batch_words(k)).context("the hello")?;
        Ok(a)
    }

    fn put_cmds(&self, words: usize) -> Result<()> {
        self.cmd
            .put(batch::as_bytes(&self.cmds[..words]).to_vec())
            .attachment(self.me.to_vec())
            .wait()
            .map_err(|e| anyhow!("send the command batch: {e}"))
    }

    fn next(&mut self) -> Option<Event> {
        if let Some((t, w)) = self.held.take() {
            return Some(Event::Views(t, w));
        }
        self.rx.try_recv().ok()
    }
}

impl AgentLink for ZenohAgent {
    /// The command batch's slots are zeroed before every batch.
    fn own_command_buffers(&self) -> bool {
        true
    }

    fn serve_ready(&mut self, answer: &mut dyn Answer) -> Result<Served> {
        let mut n = 0;
        while let Some(e) = self.next() {
            let Event::Views(recv, words) = e else { continue };
            let mut views = ViewBatchReader::new(&words).context("a view batch")?;
            let head = *views.header();
            if crate::link::batch_is_stop(&head)? {
                return Ok(Served::Stop);
            }
            self.cmds.fill(0);
            let (out, cmds) = batch::commands_mut(&mut self.cmds, self.k);
            (out.version, out.agent, out.tick, out.incarnation) =
                (WIRE_VERSION, self.agent, head.tick, head.incarnation);
            let m = answer.answer(&mut views, cmds, recv).context("a view batch")?;
            out.n_commands = m as u32;
            if doubles::is(self.misbehave, Misbehave::OtherUavService) && m > 0 {
                // Misbehaviour: also command the next agent's first UAV, in our own batch (the
                // host knows which agent each key belongs to).
                let (_, cmds) = batch::commands_mut(&mut self.cmds, self.k);
                cmds[m - 1].uav = (self.agent as usize * self.k + self.k) as u32;
            }
            n += m;
            self.put_cmds(command_batch_words(m))?;
        }
        Ok(Served::Views(n))
    }

    fn notify_done(&mut self) -> Result<()> {
        // The command put itself wakes the host.
        Ok(())
    }

    fn has_views(&mut self) -> bool {
        self.held.is_some() || !self.rx.is_empty()
    }

    fn block(&mut self, timeout: Duration) -> Result<()> {
        if self.held.is_some() {
            return Ok(());
        }
        match self.rx.recv_timeout(timeout) {
            Ok(Event::Views(t, w)) => self.held = Some((t, w)),
            Ok(Event::HostGone) | Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => bail!("the Zenoh session's callbacks are gone"),
        }
        Ok(())
    }

    fn block_covers_last_pass(&self) -> bool {
        // A batch that came during the pass waits in the channel.
        true
    }

    fn host_gone(&mut self) -> bool {
        self.host_gone.load(Ordering::Acquire)
    }
}
