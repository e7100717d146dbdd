//! A sharded lockstep tick: one host thread per core, each serving the agents pinned to its core.
//!
//! With the agents spread over the cores (`placement`), a single host thread prepares, publishes
//! and collects for every core while the other cores' agents wait on it, and each core halts and
//! is woken again between ticks (about 45 µs per wake-up of an idle vCPU on the VM of
//! BENCHMARKS.md). Sharded, the host's main thread keeps the agents of its own core and a worker
//! thread pinned to each other core (a thread of the tick's pool, `world::pool`) takes that
//! core's agents, each over its lane of the transport (`LaneLink`: on iceoryx2, ports of its own
//! node, no port shared between threads, and its own lane of the tick gate). In the tick's
//! control stage (`world::tick`) a thread prepares its agents' neighbourhoods (`World::split`),
//! writes and publishes their views, wakes them, and collects their commands. Each thread checks
//! every command it collects with the same rules as the host (`validate::reject`), to know when
//! its agents have answered and to copy each valid command into its UAV's slot; the main thread
//! then books every command's header (latency, faults, losses, hellos), in UAV order. The
//! snapshot and the commands applied are the tick's serial part; the step runs on every thread.
use crate::validate::{Received, Reject, counts_as_answer, reject};
use anyhow::{Result, anyhow};
use columba_model::wire::READY_TICK;
use columba_model::wire::{Command, OwnParams};
use columba_os::mono_ns;
use columba_transport::link::LaneLink;
use columba_world::{Frozen, Lists};
use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// A host thread that waited this long without an answer returns, so the main thread supervises.
const SLICE: Duration = Duration::from_millis(20);
/// Views per early look at the agents' answers (as the unsharded host).
const LOOK_EVERY_UAVS: usize = 8;

/// An agent as a host thread sees it for one tick.
#[derive(Debug, Clone, Copy)]
pub struct AgentTick {
    /// Live (said hello, not lost): its UAVs get views and must answer.
    pub live: bool,
    pub incarnation: u32,
}

/// A UAV for one pass of a host thread: what it must know, and what it found.
#[derive(Debug, Default)]
pub struct UavTick {
    pub agent: usize,
    pub live: bool,
    pub publisher: Option<u128>,
    /// Set when its view of the tick was published.
    pub viewed: bool,
    pub answered: bool,
    pub sent_ns: u64,
    /// Its height and whether it is informed (to check commands, and to copy their state tail).
    pub z: f64,
    pub tail: bool,
    /// What was collected, in order: each command's header, why it is rejected, and whether it
    /// was copied into the UAV's command slot (a valid command of a live UAV).
    pub inbox: Vec<(Received, Option<Reject>, bool)>,
}

/// What one pass of a host thread does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pass {
    /// Prepares and publishes the views of the tick, wakes the agents and collects.
    Publish,
    /// Collects more answers of the tick (after the main thread supervised).
    Collect,
    /// Drains every UAV once (hellos before the first tick).
    Drain,
}

/// One pass of a host thread over its range of agents and UAVs.
pub struct ShardPass<'a> {
    pub pass: Pass,
    pub tick: u64,
    pub deadline: Instant,
    pub frozen: Option<&'a Frozen<'a>>,
    pub lists: Option<Lists<'a>>,
    /// The agents of the range (agent `first_agent + k` at `k`), with their UAVs.
    pub first_agent: usize,
    pub agents: &'a [AgentTick],
    pub agent_uavs: &'a [Range<usize>],
    /// The UAVs of the range (UAV `first_uav + k` at `k`), and their command slots.
    pub first_uav: usize,
    pub uavs: &'a mut [UavTick],
    pub cmds: &'a mut [Command],
    pub own: &'a [OwnParams],
    pub t_h: f64,
    /// Set by SIGCHLD: return so the main thread reaps.
    pub interrupt: &'a AtomicBool,
    pub lane: usize,
    pub out: &'a mut LaneOut,
}

/// What a lane's pass found.
#[derive(Debug, Default)]
pub struct LaneOut {
    /// When its last view of the tick went out.
    pub published_ns: u64,
    pub error: Option<anyhow::Error>,
}

impl ShardPass<'_> {
    fn uav(&mut self, i: usize) -> &mut UavTick {
        &mut self.uavs[i - self.first_uav]
    }

    /// Live UAVs with a view and no answer yet.
    fn left(&self) -> usize {
        self.uavs.iter().filter(|u| u.live && u.viewed && !u.answered).count()
    }

    /// Drains agent `a`'s commands: each judged, a valid one of a live UAV copied into its
    /// command slot (the one copy), each header into its UAV's inbox; a UAV is answered by the
    /// first that answers. A command for a UAV that is not the agent's is judged as for that UAV
    /// from a publisher that is not its own (when that UAV is this lane's; else it is dropped
    /// and the main thread is not told: the unsharded host counts it).
    fn poll(&mut self, link: &mut dyn LaneLink, a: usize) -> Result<()> {
        let recv_ns = mono_ns();
        let (tick, t_h) = (self.tick, self.t_h);
        // A drain pass (hellos before the first tick) has nothing to answer.
        let judge = self.pass != Pass::Drain;
        let (first_agent, first_uav) = (self.first_agent, self.first_uav);
        let mine = self.agent_uavs[a - first_agent].clone();
        let agent = self.agents[a - first_agent];
        let (uavs, cmds, own) = (&mut *self.uavs, &mut *self.cmds, self.own);
        link.drain(a, &mut |c, publisher| {
            let i = c.uav as usize;
            let Some(k) = i.checked_sub(first_uav).filter(|&k| k < uavs.len()) else { return };
            let u = &mut uavs[k];
            let foreign = !mine.contains(&i);
            let (mut reason, mut copied) = (None, false);
            if c.tick == READY_TICK && foreign {
                return;
            }
            if c.tick != READY_TICK {
                reason = if foreign {
                    Some(Reject::WrongPublisher)
                } else {
                    reject(c, i, tick, agent.incarnation, publisher, u.publisher, &own[i], u.z, t_h)
                };
                if judge && u.live && !u.answered {
                    u.answered = counts_as_answer(c.tick, reason, tick);
                }
                if judge && u.live && reason.is_none() {
                    cmds[k].copy_from(c, u.tail);
                    copied = true;
                }
            }
            u.inbox.push((Received::of(c, publisher, recv_ns), reason, copied));
        })
    }

    /// Polls the agents in `agents` (indices of the whole run) that have a UAV not answered.
    fn poll_agents(&mut self, link: &mut dyn LaneLink, agents: &[usize]) -> Result<()> {
        for &a in agents {
            if self.agent_uavs[a - self.first_agent].clone().any(|i| !self.uav(i).answered) {
                self.poll(link, a)?;
            }
        }
        Ok(())
    }

    fn poll_unanswered(&mut self, link: &mut dyn LaneLink) -> Result<()> {
        for k in 0..self.agents.len() {
            let a = self.first_agent + k;
            if self.agent_uavs[k].clone().any(|i| !self.uav(i).answered) {
                self.poll(link, a)?;
            }
        }
        Ok(())
    }

    /// Runs the pass on `link` (the thread's own lane); errors end up in `out`.
    pub fn run(&mut self, link: &mut dyn LaneLink) {
        if let Err(e) = self.run_inner(link) {
            self.out.error = Some(e.context(format!("host thread of lane {}", self.lane)));
        }
    }

    fn run_inner(&mut self, link: &mut dyn LaneLink) -> Result<()> {
        let mut woken = Vec::new();
        match self.pass {
            Pass::Drain => {
                for k in 0..self.agents.len() {
                    self.poll(link, self.first_agent + k)?;
                }
                return Ok(());
            }
            Pass::Publish => self.publish(link, &mut woken)?,
            Pass::Collect => {}
        }
        loop {
            if self.left() == 0 {
                break;
            }
            let now = Instant::now();
            if now >= self.deadline || self.interrupt.load(Ordering::Relaxed) {
                break;
            }
            link.wake().wait(SLICE.min(self.deadline - now), &mut woken)?;
            if woken.len() < self.agents.len() {
                self.poll_agents(link, &woken)?;
                continue;
            }
            // Complete, or a slice without answers: every agent is polled (a wake-up does not
            // tell a restarted agent's hello, nor an agent lost halfway); then, if some are still
            // silent, the main thread supervises (exits, dead nodes, restarts, deadlines).
            self.poll_unanswered(link)?;
            if self.left() > 0 {
                return Ok(());
            }
        }
        // Hellos of restarted agents, and anything else sent to the UAVs not answered.
        self.poll_unanswered(link)
    }

    /// Agent by agent: its UAVs' neighbourhoods and views, then its wake-up, so the first agents
    /// compute while this thread still works for the others.
    fn publish(&mut self, link: &mut dyn LaneLink, woken: &mut Vec<usize>) -> Result<()> {
        let (f, mut lists) = match (self.frozen, self.lists.take()) {
            (Some(f), Some(l)) => (f, l),
            _ => return Err(anyhow!("a publishing pass without the tick's world")),
        };
        let live = self.agents.iter().filter(|a| a.live).count();
        link.wake().begin_tick(self.tick, live as u32);
        let mut since_look = 0;
        for k in 0..self.agents.len() {
            let a = self.first_agent + k;
            let agent = self.agents[k];
            for i in self.agent_uavs[k].clone() {
                // Every UAV, published or not: the dynamics checks read every UAV's lists.
                lists.prepare_uav(f, i);
                let u = self.uav(i);
                u.answered = false;
                u.viewed = u.live;
                if !u.live {
                    continue;
                }
                let stamp = mono_ns();
                u.sent_ns = stamp;
                link.publish(i, &mut |v| {
                    lists.fill_own_view(f, i, v);
                    v.incarnation = agent.incarnation;
                })?;
            }
            link.send(a)?;
            if agent.live {
                link.wake().wake(a)?;
            }
            since_look += self.agent_uavs[k].len();
            if since_look >= LOOK_EVERY_UAVS {
                since_look = 0;
                link.wake().answered_early(woken);
                self.poll_agents(link, woken)?;
            }
        }
        link.wake().flush();
        self.out.published_ns = mono_ns();
        Ok(())
    }
}
