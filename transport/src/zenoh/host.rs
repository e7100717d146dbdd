//! The host side of the Zenoh transport: a router session listening on the run's endpoint, a
//! view publisher and a command subscriber per agent, and a liveliness subscriber that reports
//! agents whose sessions went away. Incoming commands are sorted into per-agent inboxes by
//! Zenoh's callback threads; the host's waits block on their channel. In a mixed run it serves
//! the remote agents only, and its callbacks nudge the host's wait on the local transport.
use super::{ZenohOpts, agent_of_alive_key, cmd_key, host_key, view_key, words_of};
use crate::link::{DeadAgent, HostLink, LossPath, OutBatches, Packing, drain_inbox};
use anyhow::{Result, anyhow};
use columba_model::batch::{self, ViewBatchWriter, command_batch_words, view_batch_words};
use columba_model::wire::{Command, STOP_TICK, View};

use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, unbounded};
use std::collections::VecDeque;
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

/// How long the host waits at the end for its agents to read their stops and go.
const STOP_GRACE: Duration = Duration::from_secs(2);

/// What Zenoh's callback threads hand the host.
enum Event {
    /// A command batch's words from agent `agent`'s key, and the session that put it.
    Commands { agent: usize, words: Vec<u64>, from: u128 },
    /// An agent's liveliness token went away (its session closed or its link died).
    Gone { agent: usize, at: Instant },
    /// An agent's liveliness token appeared.
    Alive { agent: usize },
}

/// What the callbacks call after handing the host an event, to end a wait on another transport.
pub type Nudge = std::sync::Arc<dyn Fn() + Send + Sync>;

pub struct ZenohHost {
    opts: ZenohOpts,
    /// Per agent: its view publisher (none: an agent this link does not serve).
    views: Vec<Option<zenoh::pubsub::Publisher<'static>>>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
    _alive: zenoh::pubsub::Subscriber<()>,
    _token: zenoh::liveliness::LivelinessToken,
    rx: Receiver<Event>,
    packing: Packing,
    /// Per agent: commands (hellos included) and the session that sent them.
    inbox: Vec<VecDeque<(Command, u128)>>,
    /// Per agent: commands came since [`ZenohHost::take_fresh`] last reported it.
    fresh: Vec<bool>,
    batches: OutBatches,
    /// Agents whose token went away, not yet reported; agents whose token is there.
    dead: Vec<DeadAgent>,
    alive: Vec<bool>,
    /// Last: the entities above are undeclared before it closes.
    _session: zenoh::Session,
}

impl ZenohHost {
    /// Opens the host's session on `opts.endpoint` and declares every agent's keys.
    pub fn create(run: &str, packing: Packing, opts: &ZenohOpts) -> Result<ZenohHost> {
        ZenohHost::create_for(run, packing, opts, &vec![true; packing.agents()], None)
    }

    /// Opens the host's session on `opts.endpoint` and declares the keys of the agents `a` with
    /// `serve[a]`; the callbacks call `nudge` after every event they hand over.
    pub fn create_for(
        run: &str,
        packing: Packing,
        opts: &ZenohOpts,
        serve: &[bool],
        nudge: Option<Nudge>,
    ) -> Result<ZenohHost> {
        let session = zenoh::open(opts.config(true)?)
            .wait()
            .map_err(|e| anyhow!("opening the Zenoh session on {}: {e}", opts.endpoint))?;
        let n_agents = packing.agents();
        let (tx, rx) = unbounded();
        let nudge: Nudge = nudge.unwrap_or_else(|| std::sync::Arc::new(|| {}));
        let mut views = Vec::with_capacity(n_agents);
        let mut subs = Vec::with_capacity(n_agents);
        for a in 0..n_agents {
            if !serve.get(a).copied().unwrap_or(false) {
                views.push(None);
                continue;
            }
            let k = packing.uavs(a).len();
            views.push(Some(
                session
                    .declare_publisher(view_key(run, a))
                    .congestion_control(CongestionControl::Block)
                    .priority(Priority::RealTime)
                    .express(true)
                    .wait()
                    .map_err(|e| anyhow!("view publisher of agent {a}: {e}"))?,
            ));
            let tx: Sender<Event> = tx.clone();
            let nudge = nudge.clone();
            // A command batch is at most k commands; a hello batch as long.
            let max = command_batch_words(k);
            subs.push(
                session
                    .declare_subscriber(cmd_key(run, a))
                    .callback(move |s| {
                        let from = s.attachment().and_then(|b| <[u8; 16]>::try_from(&*b.to_bytes()).ok());
                        let mut words = Vec::new();
                        if let (Some(from), Some(())) = (from, words_of(s.payload(), max, &mut words)) {
                            let _ = tx.send(Event::Commands { agent: a, words, from: u128::from_le_bytes(from) });
                            nudge();
                        }
                    })
                    .wait()
                    .map_err(|e| anyhow!("command subscriber of agent {a}: {e}"))?,
            );
        }
        let run_id = run.to_string();
        let served = serve.to_vec();
        let alive = session
            .liveliness()
            .declare_subscriber(format!("columba/{run}/agent/*/alive"))
            .callback(move |s| {
                let Some(agent) = agent_of_alive_key(&run_id, s.key_expr().as_str()) else { return };
                // A token of an agent served over another transport says nothing of it.
                if !served.get(agent).copied().unwrap_or(false) {
                    return;
                }
                let e = match s.kind() {
                    zenoh::sample::SampleKind::Put => Event::Alive { agent },
                    zenoh::sample::SampleKind::Delete => Event::Gone { agent, at: Instant::now() },
                };
                let _ = tx.send(e);
                nudge();
            })
            .wait()
            .map_err(|e| anyhow!("liveliness subscriber: {e}"))?;
        // Declared last: an agent that sees it finds every subscriber above.
        let token = session.liveliness().declare_token(host_key(run)).wait().map_err(|e| anyhow!("host token: {e}"))?;
        Ok(ZenohHost {
            opts: opts.clone(),
            _session: session,
            views,
            _subs: subs,
            _alive: alive,
            _token: token,
            rx,
            packing,
            inbox: vec![VecDeque::new(); n_agents],
            fresh: vec![false; n_agents],
            batches: OutBatches::new(packing),
            dead: Vec::new(),
            alive: vec![false; n_agents],
        })
    }

    fn take(&mut self, e: Event) {
        match e {
            Event::Commands { agent, words, from } => {
                let k = self.packing.uavs(agent).len();
                match batch::commands(&words, k) {
                    Ok((_, cmds)) => {
                        self.inbox[agent].extend(cmds.iter().map(|c| (*c, from)));
                        self.fresh[agent] = true;
                    }
                    Err(e) => eprintln!("columba host: a command batch of agent {agent} refused: {e}"),
                }
            }
            Event::Gone { agent, at } => {
                self.alive[agent] = false;
                self.dead.push(DeadAgent { agent, seen_at: at, pid: None });
            }
            Event::Alive { agent } => self.alive[agent] = true,
        }
    }

    /// Sorts everything the callbacks handed over into the inboxes.
    fn pump(&mut self) {
        while let Ok(e) = self.rx.try_recv() {
            self.take(e);
        }
    }

    /// Without blocking: adds to `out` the agents whose commands came since the last call (each
    /// reported once per arrival, so an inbox the host leaves for later does not wake it again).
    pub fn take_fresh(&mut self, out: &mut Vec<usize>) {
        self.pump();
        for (a, f) in self.fresh.iter_mut().enumerate() {
            if std::mem::take(f) {
                out.push(a);
            }
        }
    }

    /// Whether agents lost by liveliness wait to be reported.
    pub fn has_dead(&mut self) -> bool {
        self.pump();
        !self.dead.is_empty()
    }
}

/// Agent `a`'s view publisher of `views`.
fn view<'a>(
    views: &'a [Option<zenoh::pubsub::Publisher<'static>>],
    a: usize,
) -> Result<&'a zenoh::pubsub::Publisher<'static>> {
    views.get(a).and_then(|v| v.as_ref()).ok_or_else(|| anyhow!("agent {a} is not served over Zenoh"))
}

/// Puts agent `a`'s view batch (or stop) on its key.
fn put(p: &zenoh::pubsub::Publisher<'static>, a: usize, words: &[u64]) -> Result<()> {
    p.put(batch::as_bytes(words).to_vec()).wait().map_err(|e| anyhow!("send the view batch of agent {a}: {e}"))
}

impl HostLink for ZenohHost {
    fn name(&self) -> &'static str {
        "zenoh"
    }
    fn wake_name(&self) -> &'static str {
        "zenoh"
    }
    fn processes(&self) -> bool {
        true
    }
    fn publish(&mut self, i: usize, fill: &mut dyn FnMut(&mut View)) -> Result<()> {
        self.batches.publish(self.packing.agent_of(i), fill)
    }
    fn send(&mut self, a: usize) -> Result<()> {
        match self.batches.finish(a) {
            Some(words) => put(view(&self.views, a)?, a, words),
            None => Ok(()),
        }
    }
    fn send_stop(&mut self, a: usize) -> Result<()> {
        self.batches.clear(a);
        let mut words = vec![0u64; view_batch_words(0)];
        let n = ViewBatchWriter::new(a as u32).finish(&mut words, columba_os::mono_ns(), STOP_TICK);
        put(view(&self.views, a)?, a, &words[..n])
    }
    fn wake(&mut self, _a: usize) -> Result<()> {
        // The put itself wakes the agent.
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
        self.pump();
        crate::link::agents_with_inbox(&self.inbox, woken);
        if !woken.is_empty() || !self.dead.is_empty() {
            return Ok(());
        }
        match self.rx.recv_timeout(timeout) {
            Ok(e) => self.take(e),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => anyhow::bail!("the Zenoh session's callbacks are gone"),
        }
        self.pump();
        crate::link::agents_with_inbox(&self.inbox, woken);
        Ok(())
    }
    fn dead_path(&self, _a: usize) -> LossPath {
        LossPath::Liveliness
    }
    fn dead_agents(&mut self, dead: &mut Vec<DeadAgent>) {
        self.pump();
        dead.append(&mut self.dead);
    }
    fn agent_args(&self, _a: usize) -> Vec<String> {
        self.opts.agent_args()
    }
    fn stop_all(&mut self, n_agents: usize) {
        for a in 0..n_agents.min(self.views.len()) {
            if self.views[a].is_some() {
                let _ = self.send_stop(a);
            }
        }
        // Puts leave asynchronously, and a session that closes with the process drops what it
        // has not sent: wait until every agent's token is gone (it read its stop and exited),
        // for at most STOP_GRACE.
        let until = Instant::now() + STOP_GRACE;
        loop {
            self.pump();
            let now = Instant::now();
            if !self.alive.iter().any(|&a| a) || now >= until {
                break;
            }
            if let Ok(e) = self.rx.recv_timeout(until - now) {
                self.take(e);
            }
        }
    }
}
