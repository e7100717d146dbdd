//! The agent (`columba agent`): runs the pigeon controller of its own UAVs. It reads each view,
//! runs the controller and writes the command back; it knows nothing global, everything it needs
//! is in its views. The loop ([`serve`]) is the same over every transport
//! ([`columba_transport::link::AgentLink`]): iceoryx2 shared memory, Unix domain sockets or
//! in-process channels.
use anyhow::Result;
use columba_model::batch::RecordRef;
use columba_model::batch::{BatchError, ViewBatchReader};
use columba_model::controller::control_on_state;
use columba_model::wire::Command;
use columba_transport::Wait;
use columba_transport::doubles::{self as misbehave, Misbehave};
use columba_transport::inproc::agent::{InprocAgent, Killed};
pub use columba_transport::link::{AgentConfig, AgentLink, Answer, Served, ThreadEnd, stamp};
use columba_world::pool::{Exec, Pool};
use std::time::{Duration, Instant};

/// Why the agent stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AgentExit {
    /// The host said stop.
    Stopped,
    /// The host is gone (its node is dead or missing, its socket closed, or our parent died).
    HostGone,
}

/// Threads an agent may run its controllers on at most.
pub const MAX_THREADS: usize = 64;

/// The agent's controllers: each view of a batch, read where the transport left it, answered by
/// the controller (`model::control_on_state` on the view's state), on the agent's own thread or,
/// with [`AgentConfig::threads`] above 1, the batch cut into that many parts run side by side
/// (each UAV's controller reads only its own view, so the commands are the same bit for bit).
pub struct Controllers<'a> {
    cfg: &'a AgentConfig,
    own_buffers: bool,
    /// Batches (ticks) served so far (the hang test double counts them).
    served: u64,
    /// Threads the batch is cut over.
    threads: usize,
    pool: Option<Pool>,
}

impl<'a> Controllers<'a> {
    /// The controllers of `cfg`'s agent; `own_buffers` as [`AgentLink::own_command_buffers`].
    pub fn new(cfg: &'a AgentConfig, own_buffers: bool) -> Controllers<'a> {
        let threads = cfg.threads.clamp(1, cfg.uavs.len().max(1));
        let pool = (threads > 1).then(|| Pool::new(threads));
        Controllers { cfg, own_buffers, served: 0, threads, pool }
    }

    /// The command for one view: its state into the command (an uninformed UAV's zero tail
    /// only where the buffer's is not zero already), then the controller.
    fn one(cfg: &AgentConfig, own_buffers: bool, r: &RecordRef<'_>, c: &mut Command) {
        let bad = cfg.misbehave;
        if misbehave::is(bad, Misbehave::Late) {
            std::thread::sleep(Duration::from_millis(2500));
        }
        let view = &r.view;
        r.state_into(&mut c.state, own_buffers);
        control_on_state(view, c);
        c.incarnation = cfg.incarnation;
        if misbehave::BUILT_IN {
            match bad {
                Some(Misbehave::Nan) => c.v_c = f64::NAN,
                Some(Misbehave::OutOfLimits) => c.v_c = 2.0 * view.own_params.v_max,
                Some(Misbehave::WrongTick) => c.tick = view.tick + 5,
                _ => {}
            }
        }
    }
}

/// Serves `views` into `cmds` on one thread.
fn serve_part(
    cfg: &AgentConfig,
    own_buffers: bool,
    views: &mut ViewBatchReader<'_>,
    cmds: &mut [Command],
    recv_ns: u64,
) -> Result<usize, BatchError> {
    let mut m = 0;
    while let Some(r) = views.next_ref()? {
        let c = cmds.get_mut(m).ok_or(BatchError::Malformed("more views than the agent's UAVs"))?;
        Controllers::one(cfg, own_buffers, &r, c);
        stamp(c, recv_ns);
        m += 1;
    }
    Ok(m)
}

impl Answer for Controllers<'_> {
    fn answer(
        &mut self,
        views: &mut ViewBatchReader<'_>,
        cmds: &mut [Command],
        recv_ns: u64,
    ) -> Result<usize, BatchError> {
        if misbehave::is(self.cfg.misbehave, Misbehave::HangAfterFirstTick) && self.served >= 1 {
            hang();
        }
        self.served += 1;
        let Controllers { cfg, own_buffers, threads, pool, .. } = self;
        let (cfg, own_buffers) = (*cfg, *own_buffers);
        let Some(pool) = pool.as_mut().filter(|_| views.remaining() > 1) else {
            return serve_part(cfg, own_buffers, views, cmds, recv_ns);
        };
        if views.remaining() > cmds.len() {
            return Err(BatchError::Malformed("more views than the agent's UAVs"));
        }
        let mut parts = views.split(*threads)?;
        // Each part its run of command slots.
        let mut results = vec![Ok(0); parts.len()];
        let mut jobs = Vec::with_capacity(parts.len());
        let mut rest = &mut cmds[..];
        for (part, result) in parts.iter_mut().zip(results.iter_mut()) {
            let (mine, tail) = std::mem::take(&mut rest).split_at_mut(part.remaining());
            rest = tail;
            jobs.push(move || *result = serve_part(cfg, own_buffers, part, mine, recv_ns));
        }
        let mut refs: Vec<&mut (dyn FnMut() + Send)> = jobs.iter_mut().map(|j| j as _).collect();
        pool.run(&mut refs);
        let mut m = 0;
        for r in results {
            m += r?;
        }
        Ok(m)
    }
}

/// The agent loop: serve views as they come, wait as configured, watch the host.
pub fn serve(link: &mut dyn AgentLink, cfg: &AgentConfig) -> Result<AgentExit> {
    let bad = cfg.misbehave;
    let mut last_activity = Instant::now();
    let mut answer = Controllers::new(cfg, link.own_command_buffers());
    loop {
        match link.serve_ready(&mut answer)? {
            Served::Stop => {
                if misbehave::is(bad, Misbehave::IgnoreSigterm) {
                    hang();
                }
                return Ok(AgentExit::Stopped);
            }
            Served::Views(n) if n > 0 => {
                if cfg.wait.notifies() {
                    link.notify_done()?;
                }
                // Blocking on the tick gate: the next tick's wake-up is all there is to wait for.
                // No clock read on this path, once per tick: a block that ends without views
                // (the watchdog passed) reaches the idle branch below with `last_activity` old,
                // which asks whether the host is gone.
                if cfg.wait == Wait::Block && link.block_covers_last_pass() {
                    link.block(cfg.watchdog)?;
                } else {
                    last_activity = Instant::now();
                }
                continue;
            }
            Served::Views(_) => {}
        }
        if last_activity.elapsed() >= cfg.watchdog {
            if link.host_gone() {
                return Ok(AgentExit::HostGone);
            }
            last_activity = Instant::now();
        }
        // Nothing to do: wait as configured.
        let spin_until = cfg.wait.spin_budget().map(|b| Instant::now() + b);
        let mut woke = false;
        while spin_until.is_none_or(|t| Instant::now() < t) {
            if link.has_views() {
                woke = true;
                break;
            }
            std::thread::yield_now();
            if spin_until.is_none() && last_activity.elapsed() >= cfg.watchdog {
                break;
            }
        }
        if woke || spin_until.is_none() {
            continue;
        }
        link.block(cfg.watchdog)?;
    }
}

fn hang() -> ! {
    misbehave::hang()
}

/// Runs the agent over iceoryx2 until the host says stop or disappears.
pub fn run(cfg: &AgentConfig) -> Result<AgentExit> {
    let mut link = columba_transport::iox::agent::IoxAgent::open(cfg)?;
    // The incarnation it said hello as (the host's, for an agent started by hand).
    let cfg = AgentConfig { incarnation: link.incarnation(), ..cfg.clone() };
    serve(&mut link, &cfg)
}

/// Runs the agent over the Unix-socket baseline until the host says stop or disappears.
pub fn run_uds(cfg: &AgentConfig) -> Result<AgentExit> {
    let mut link = columba_transport::uds::agent::UdsAgent::connect(cfg)?;
    serve(&mut link, cfg)
}

/// Runs the agent over Zenoh (a host on this or another machine) until the host says stop or
/// disappears.
pub fn run_zenoh(cfg: &AgentConfig, opts: &columba_transport::zenoh::ZenohOpts) -> Result<AgentExit> {
    let mut link = columba_transport::zenoh::agent::ZenohAgent::connect(cfg, opts)?;
    serve(&mut link, cfg)
}

/// Runs an in-process agent's thread: hello, then serve until stopped or killed. `crash-at-start`
/// ends the thread before its hello; `ignore-sigterm` (no signal reaches a thread) ignores the
/// host's stop, so only the kill switch ends it.
fn run_inproc(mut link: InprocAgent, cfg: &AgentConfig) -> Result<AgentExit> {
    if misbehave::is(cfg.misbehave, Misbehave::CrashAtStart) {
        anyhow::bail!("crashed at start (test double)");
    }
    link.hello(cfg);
    serve(&mut link, cfg)
}

/// The body of an in-process agent's thread ([`columba_transport::inproc::host::AgentThreadFn`]):
/// how it ended, as the host reports it (`agents[].exit`).
pub fn inproc_thread(
    link: InprocAgent,
    cfg: &AgentConfig,
    kill: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> ThreadEnd {
    columba_transport::inproc::agent::set_kill_switch(kill);
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_inproc(link, cfg)));
    match r {
        Ok(Ok(_)) => ThreadEnd::Returned,
        Ok(Err(e)) if e.is::<Killed>() => ThreadEnd::Killed,
        Ok(Err(e)) => {
            eprintln!("columba agent {} (in process): {e:#}", cfg.agent);
            ThreadEnd::Failed
        }
        Err(p) if p.is::<Killed>() => ThreadEnd::Killed,
        Err(_) => ThreadEnd::Panicked,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use columba_model::batch::{ViewBatchWriter, view_batch_words};
    use columba_model::control;
    use columba_model::wire::{STOP_TICK, View};
    use columba_transport::ipc::RunSpace;
    use columba_world::{Variant, World};

    fn config(uavs: usize, threads: usize) -> AgentConfig {
        AgentConfig {
            space: RunSpace::new("controllers-test").unwrap(),
            agent: 0,
            uavs: (0..uavs).collect(),
            wait: Wait::Block,
            incarnation: 2,
            incarnation_from_host: false,
            open_timeout: Duration::from_secs(1),
            watchdog: Duration::from_secs(1),
            misbehave: None,
            spawned: false,
            secret: Default::default(),
            threads,
        }
    }

    /// A batch of the views of every UAV of `swarm30` at tick 30 of its flight.
    fn batch() -> (Vec<u64>, usize) {
        let (words, n, _) = batch_and_commands();
        (words, n)
    }

    /// [`batch`], and the command of each of its UAVs by [`control`] on its whole view.
    fn batch_and_commands() -> (Vec<u64>, usize, Vec<Command>) {
        let scn = columba_world::scenario::load("swarm30").unwrap();
        let mut w = World::new(&scn, 1, Variant::Pigeon).unwrap();
        let n = w.n_uavs();
        let mut v = View::boxed();
        let mut c = Command::zeroed();
        for _ in 0..30 {
            w.prepare_tick();
            for i in 0..n {
                w.fill_view(i, &mut v);
                control(&v, &mut c);
                w.apply_command(i, &c);
            }
            w.step();
        }
        w.prepare_tick();
        let mut words = vec![0u64; view_batch_words(n)];
        let mut b = ViewBatchWriter::new(0);
        let mut want = vec![Command::zeroed(); n];
        for (i, c) in want.iter_mut().enumerate() {
            w.fill_view(i, &mut v);
            control(&v, c);
            w.fill_own_view(i, &mut v);
            b.push(&mut words, &v).unwrap();
        }
        let len = b.finish(&mut words, 1, STOP_TICK);
        words.truncate(len);
        (words, n, want)
    }

    #[test]
    fn views_read_in_place_give_the_commands_of_the_whole_views() {
        let (words, n, want) = batch_and_commands();
        let informed = want.iter().filter(|c| c.state.stall_hist.iter().any(|&d| d != 0.0)).count();
        assert!(informed > 0 && informed < n, "informed UAVs with a state tail, and others");
        let strip = |c: &Command| Command { recv_stamp_ns: 0, send_stamp_ns: 0, incarnation: 0, ..*c };
        // A buffer of the agent's own starts from zeros; any other may hold an older tick's
        // commands, tail and all.
        let mut dirty = Command::zeroed();
        dirty.state.stall_hist = [1.0; columba_model::wire::STALL_SLOTS];
        dirty.state.sensed_prev = [7; columba_model::wire::MAX_OBSTACLES];
        for own in [true, false] {
            let cfg = config(n, 1);
            let mut ctl = Controllers::new(&cfg, own);
            let mut cmds = vec![if own { Command::zeroed() } else { dirty }; n];
            let mut views = ViewBatchReader::new(&words).unwrap();
            assert_eq!(ctl.answer(&mut views, &mut cmds, 7).unwrap(), n);
            for (i, (got, want)) in cmds.iter().zip(&want).enumerate() {
                assert_eq!(strip(got), strip(want), "own buffers {own}, UAV {i}");
            }
        }
    }

    fn answer(words: &[u64], n: usize, threads: usize) -> Vec<Command> {
        let cfg = config(n, threads);
        let mut ctl = Controllers::new(&cfg, true);
        assert_eq!(ctl.threads, threads);
        assert_eq!(ctl.pool.as_ref().map_or(1, |p| p.threads()), threads);
        let mut cmds = vec![Command::zeroed(); n];
        let mut views = ViewBatchReader::new(words).unwrap();
        assert_eq!(ctl.answer(&mut views, &mut cmds, 7).unwrap(), n);
        cmds
    }

    #[test]
    fn controllers_on_several_threads_give_the_same_commands_bit_for_bit() {
        let (words, n) = batch();
        let one = answer(&words, n, 1);
        assert!(one.iter().all(|c| c.recv_stamp_ns == 7 && c.incarnation == 2));
        let strip = |c: &Command| Command { send_stamp_ns: 0, ..*c };
        for threads in [2, 3, 8] {
            let many = answer(&words, n, threads);
            for (i, (a, b)) in one.iter().zip(&many).enumerate() {
                assert_eq!(strip(a), strip(b), "{threads} threads, UAV {i}");
            }
        }
    }

    #[test]
    fn a_batch_of_more_views_than_the_agents_uavs_is_refused() {
        let (words, n) = batch();
        for threads in [1, 3] {
            let cfg = config(n - 1, threads);
            let mut ctl = Controllers::new(&cfg, true);
            let mut cmds = vec![Command::zeroed(); n - 1];
            let mut views = ViewBatchReader::new(&words).unwrap();
            assert!(ctl.answer(&mut views, &mut cmds, 0).is_err(), "{threads} threads");
        }
    }
}
