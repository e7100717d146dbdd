//! The two wake mechanisms of the iceoryx2 transport ([`crate::wake`]), each with its host and
//! agent side: the event services, and the tick gate (which still takes the agents' hellos as
//! events, before the first tick is armed).
use super::host::{DoneWaiter, IoxHost};
use crate::gate::Gate;
use crate::wake::{AgentWake, HostWake};
use anyhow::Result;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;
use std::sync::Arc;
use std::time::Duration;

type Svc = ipc::Service;

/// The host's wake-ups over the event services: a `wake` notifier per agent, a WaitSet on every
/// agent's `done` listener.
pub struct HostEvents<'a> {
    pub host: &'a IoxHost,
    pub waiter: DoneWaiter<'a>,
}

impl HostWake for HostEvents<'_> {
    fn name(&self) -> &'static str {
        "events"
    }
    fn wake(&mut self, a: usize) -> Result<()> {
        self.host.wake(a)
    }
    fn wait(&mut self, timeout: Duration, woken: &mut Vec<usize>) -> Result<()> {
        self.waiter.wait(timeout, woken)
    }
}

/// The host's wake-ups over its lane of the tick gate.
pub struct HostGate<'a> {
    gate: Arc<Gate>,
    /// Hellos come as events (the main thread's; a host thread polls for them).
    events: Option<HostEvents<'a>>,
    /// The gate's lane of this thread's agents.
    lane: usize,
    /// The tick armed on the gate.
    tick: Option<u64>,
    /// The host polled every agent after the armed tick was complete.
    done_polled: bool,
    /// An agent whose group's wake-up is not yet sent.
    wake_pending: Option<usize>,
    /// The gate's answered bits of the armed tick already reported.
    taken: Vec<u64>,
    /// The gate's host word read before the last look at the answered bits.
    host_seen: u32,
}

impl<'a> HostGate<'a> {
    /// The side of `gate` of the thread that serves `lane` (the main thread's, the last, also
    /// takes the hellos from `events`).
    pub fn new(gate: Arc<Gate>, lane: usize, events: Option<HostEvents<'a>>) -> HostGate<'a> {
        let taken = vec![0; gate.answered_words()];
        HostGate { gate, events, lane, tick: None, done_polled: false, wake_pending: None, taken, host_seen: 0 }
    }
}

impl HostWake for HostGate<'_> {
    fn name(&self) -> &'static str {
        "gate"
    }
    fn begin_tick(&mut self, tick: u64, live: u32) {
        self.gate.arm_lane(self.lane, tick, live);
        self.taken.fill(0);
        self.host_seen = self.gate.lane_word(self.lane);
        self.tick = Some(tick);
        self.done_polled = false;
    }
    fn wake(&mut self, a: usize) -> Result<()> {
        // One FUTEX_WAKE per group: fire the previous group when a new one starts.
        if let Some(p) = self.wake_pending
            && self.gate.group_of(p) != self.gate.group_of(a)
        {
            self.gate.wake(p);
        }
        self.wake_pending = Some(a);
        Ok(())
    }
    fn flush(&mut self) {
        if let Some(p) = self.wake_pending.take() {
            self.gate.wake(p);
        }
    }
    fn wait(&mut self, timeout: Duration, woken: &mut Vec<usize>) -> Result<()> {
        let (g, Some(tick)) = (&self.gate, self.tick) else {
            // Hellos come as events.
            return match &mut self.events {
                Some(e) => e.wait(timeout, woken),
                None => {
                    std::thread::sleep(timeout);
                    woken.clear();
                    Ok(())
                }
            };
        };
        let mut woke = true;
        if !g.lane_done(self.lane, tick) {
            // The host word moves every `step` answers: this returns at once if it moved since
            // the answered bits were last looked at.
            woke = g.wait_lane(self.lane, self.host_seen, timeout);
        } else if self.done_polled {
            // Everyone answered and was polled (realtime waits out its period): nothing to wait
            // for but a nudge (the answers of another transport's agents, [`Gate::nudge_lane`]).
            g.wait_lane(self.lane, self.host_seen, timeout);
        }
        self.host_seen = g.lane_word(self.lane);
        woken.clear();
        let done = g.lane_done(self.lane, tick);
        if done || !woke {
            self.done_polled = done;
            // Complete, or a slice without answers: poll them all. The bits do not tell a
            // restarted agent's hello, nor an agent lost halfway.
            woken.extend(g.lane_agents(self.lane));
        } else {
            g.take_lane_answered(self.lane, &mut self.taken, woken);
        }
        Ok(())
    }
    fn answered_early(&mut self, out: &mut Vec<usize>) {
        out.clear();
        self.host_seen = self.gate.lane_word(self.lane);
        self.gate.take_lane_answered(self.lane, &mut self.taken, out);
    }
    /// The answers collected early are not polled again at the tick's end (an agent's extra
    /// command waits in its subscriber for the next tick, where it is rejected).
    fn poll_unanswered_only(&self) -> bool {
        true
    }
}

/// The agent's wake-ups over its event services.
pub struct AgentEvents {
    pub listener: Listener<Svc>,
    pub notifier: Notifier<Svc>,
}

impl AgentWake for AgentEvents {
    fn notify_done(&mut self) -> Result<()> {
        self.notifier.notify()?;
        Ok(())
    }
    fn block(&mut self, timeout: Duration) -> Result<()> {
        // One listener, so block on it directly; timed_wait drains every pending event. A signal
        // that interrupts the wait (SIGSTOP/SIGCONT: a debugger, Ctrl-Z and fg, a benchmark
        // pausing processes) is a spurious wake-up, as with the gate: the loop looks again.
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(anyhow::anyhow!("wake-up listener: {e:?}")),
        }
    }
}

/// The agent's wake-ups over the run's tick gate (the host made one: it spawned us).
pub struct AgentGate {
    pub gate: Gate,
    pub agent: usize,
    /// The gate word read before the last look for views.
    seen: u32,
    /// A tick answered for all our UAVs, not yet counted down on the gate.
    answered: Option<u64>,
}

impl AgentGate {
    pub fn new(gate: Gate, agent: usize) -> AgentGate {
        AgentGate { gate, agent, seen: 0, answered: None }
    }
}

impl AgentWake for AgentGate {
    fn before_pass(&mut self) {
        self.seen = self.gate.seen(self.agent);
    }
    fn answered(&mut self, tick: u64) {
        self.answered = Some(tick);
    }
    fn notify_done(&mut self) -> Result<()> {
        if let Some(t) = self.answered.take() {
            self.gate.done(t);
        }
        Ok(())
    }
    fn block(&mut self, timeout: Duration) -> Result<()> {
        // `seen` was read before the pass looked for views: a wake-up since is not lost.
        self.gate.wait_wake(self.agent, self.seen, timeout);
        Ok(())
    }
    /// `seen` was read before the pass looked for views, and the host bumps the word after
    /// writing them, so a view of the pass's time makes the wait return at once.
    fn block_covers_last_pass(&self) -> bool {
        true
    }
}
