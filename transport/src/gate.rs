//! The tick gate: the wake-ups of a lockstep tick through futexes in a small block of sealed
//! anonymous shared memory (a `memfd` whose size nobody can change, so a mapping never faults),
//! beside the iceoryx2 services that carry the data. It has no path: the host hands its
//! descriptor to the agents it spawns (the number in `COLUMBA_GATE_FD`), and no other process
//! of another user can open it.
//!
//! iceoryx2 0.10's inter-process events are Unix datagram sockets: a notify is a `sendto`, and a
//! listener's wait or drain is a `recvfrom` wrapped in `fcntl` and `setsockopt` calls, about ten
//! system calls per agent per tick in all. The gate does the same job with one `futex` wake per
//! agent and a single wake-up of the host per tick:
//! - every agent `a` has a 32-bit word the host bumps (and `FUTEX_WAKE`s) after writing the
//!   agent's views; the agent sleeps in `FUTEX_WAIT` while the word is unchanged;
//! - the host arms a countdown `(tick, live agents)` before the tick; each agent, once it has
//!   answered for all of its UAVs, sets its bit in the tick's answered bitmap and counts down;
//!   the agent that brings the count to a multiple of the gate's step (or to zero) bumps the
//!   host's word and wakes the host, which collects the answers of the agents whose bits are new
//!   while the others still compute, instead of all of them after the last.
//!
//! The host creates the gate only for agents it spawns; agents started by hand (`--agents
//! external`, other languages) have none and use the iceoryx2 event services of `docs/wire.md`.
//! Losing an agent only means the countdown stays above zero: the host waits in bounded slices
//! and its supervision (exit, dead node, deadline) proceeds as with events.
//!
//! A gate has one or more **lanes**: consecutive ranges of agents, each with its own countdown
//! and host word, so that a host with a thread per core (each serving the agents on its core)
//! arms, waits and is woken per lane. The answered bitmap and the agents' wake words are shared.
use columba_os::SharedMap;
use columba_os::futex;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::{Duration, Instant};

const MAGIC: u32 = 0xC01A_6A7E;
const VERSION: u32 = 3;
/// One cache line per word, so agents' words never share a line.
const LINE: usize = 64;
const OFF_MAGIC: usize = 0;
const OFF_VERSION: usize = 4;
const OFF_AGENTS: usize = 8;
const OFF_GROUP: usize = 12;
const OFF_STEP: usize = 16;
const OFF_LANES: usize = 20;
/// The first agent of each lane (u32s).
const OFF_LANE_START: usize = 32;
/// Lanes a gate can have: their starts fill the first line.
pub const MAX_LANES: usize = (LINE - OFF_LANE_START) / 4;
/// Lane `l`'s countdown is at `LINE + 2·LINE·l`, its host word one line further.
const OFF_COUNTDOWN: usize = LINE;
const OFF_HOST: usize = 2 * LINE;

/// The environment variable that names the gate's descriptor in a spawned agent.
pub const GATE_FD_ENV: &str = "COLUMBA_GATE_FD";

#[derive(Debug, thiserror::Error)]
pub enum GateError {
    #[error("tick gate: {0}")]
    Io(std::io::Error),
    #[error("tick gate: {0}")]
    Invalid(String),
}

/// A mapping of the gate, and the descriptor of its memory.
pub struct Gate {
    map: SharedMap,
    agents: usize,
    /// Agents per wake word (consecutive agents share a word and one `FUTEX_WAKE`).
    group: usize,
    /// The host is woken when the countdown reaches a multiple of this (and at zero).
    step: u32,
    /// The first agent of each lane, and `agents` after the last.
    lane_start: Vec<usize>,
    /// The agent this mapping belongs to (none for the host's), and its lane.
    me: Option<usize>,
    my_lane: usize,
    file: std::fs::File,
}

impl Gate {
    fn map(file: std::fs::File, len: usize, agents: usize) -> Result<Gate, GateError> {
        let map = SharedMap::map(&file, len).map_err(GateError::Io)?;
        Ok(Gate { map, agents, group: 1, step: 1, lane_start: vec![0, agents], me: None, my_lane: 0, file })
    }

    /// The descriptor of the gate's memory, for the agents the host spawns to inherit (as the
    /// number in [`GATE_FD_ENV`]).
    pub fn fd(&self) -> i32 {
        std::os::fd::AsRawFd::as_raw_fd(&self.file)
    }

    fn bitmap_words(agents: usize) -> usize {
        agents.div_ceil(64)
    }

    /// The answered bitmap: bit `a % 64` of word `a / 64` (u64s) is agent `a`'s.
    fn off_answered(lanes: usize) -> usize {
        LINE + 2 * LINE * lanes
    }

    fn off_agent0(agents: usize, lanes: usize) -> usize {
        Self::off_answered(lanes) + (Self::bitmap_words(agents) * 8).div_ceil(LINE) * LINE
    }

    fn len_for(agents: usize, lanes: usize) -> usize {
        Self::off_agent0(agents, lanes) + agents * LINE
    }

    /// How many lanes the gate has.
    pub fn lanes(&self) -> usize {
        self.lane_start.len() - 1
    }

    /// Creates a gate for `agents` agents, `group` agents per wake word, the host woken every
    /// `step` answers.
    pub fn create(agents: usize, group: usize, step: u32) -> Result<Gate, GateError> {
        Self::create_lanes(agents, group, step, &[0])
    }

    /// [`Gate::create`] with lanes: lane `l` has agents `starts[l]..starts[l + 1]` (the last up
    /// to `agents`). `starts` begins with 0, increases, and has at most [`MAX_LANES`] entries.
    pub fn create_lanes(agents: usize, group: usize, step: u32, starts: &[usize]) -> Result<Gate, GateError> {
        let group = group.clamp(1, agents.max(1));
        let step = step.max(1);
        if starts.first() != Some(&0)
            || starts.len() > MAX_LANES
            || starts.windows(2).any(|w| w[0] >= w[1])
            || starts.iter().any(|&a| a > agents || (a == agents && agents > 0))
        {
            return Err(GateError::Invalid(format!("lanes {starts:?} of {agents} agents")));
        }
        let len = Self::len_for(agents, starts.len());
        let file = columba_os::sealed_memory("columba-gate", len as u64).map_err(GateError::Io)?;
        let mut g = Self::map(file, len, agents)?;
        g.group = group;
        g.step = step;
        g.lane_start = starts.iter().copied().chain([agents]).collect();
        g.u32_at(OFF_AGENTS).store(agents as u32, Ordering::Relaxed);
        g.u32_at(OFF_GROUP).store(group as u32, Ordering::Relaxed);
        g.u32_at(OFF_STEP).store(step, Ordering::Relaxed);
        g.u32_at(OFF_LANES).store(starts.len() as u32, Ordering::Relaxed);
        for (l, &a) in starts.iter().enumerate() {
            g.u32_at(OFF_LANE_START + 4 * l).store(a as u32, Ordering::Relaxed);
            // Nothing armed: tick 2^32 - 1 with nobody to answer.
            g.countdown(l).store(u64::from(u32::MAX) << 32, Ordering::Relaxed);
        }
        g.u32_at(OFF_VERSION).store(VERSION, Ordering::Relaxed);
        g.u32_at(OFF_MAGIC).store(MAGIC, Ordering::Release);
        Ok(g)
    }

    /// Opens, as agent `agent`, the gate its host handed down (the descriptor in
    /// [`GATE_FD_ENV`]); `Ok(None)` when there is none.
    pub fn inherited(agent: usize) -> Result<Option<Gate>, GateError> {
        let Some(v) = std::env::var_os(GATE_FD_ENV) else { return Ok(None) };
        let fd: i32 = v
            .to_str()
            .and_then(|s| s.parse().ok())
            .filter(|&fd| fd >= 3)
            .ok_or_else(|| GateError::Invalid(format!("{GATE_FD_ENV}={v:?} is not a descriptor number")))?;
        let file = columba_os::inherited_sealed_memory(fd)
            .map_err(|e| GateError::Invalid(format!("descriptor {fd} of {GATE_FD_ENV}: {e}")))?;
        Self::open(file, agent).map(Some)
    }

    /// Opens the gate in `file` (a descriptor of a gate's memory) as agent `agent`.
    pub fn open(file: std::fs::File, agent: usize) -> Result<Gate, GateError> {
        let invalid = GateError::Invalid;
        let len = file.metadata().map_err(GateError::Io)?.len();
        if (len as usize) < LINE {
            return Err(invalid(format!("{len} bytes, too short")));
        }
        let mut g = Self::map(file, len as usize, 0)?;
        if g.u32_at(OFF_MAGIC).load(Ordering::Acquire) != MAGIC
            || g.u32_at(OFF_VERSION).load(Ordering::Relaxed) != VERSION
        {
            return Err(invalid("not a tick gate of this version".into()));
        }
        g.agents = g.u32_at(OFF_AGENTS).load(Ordering::Relaxed) as usize;
        g.group = (g.u32_at(OFF_GROUP).load(Ordering::Relaxed) as usize).max(1);
        g.step = g.u32_at(OFF_STEP).load(Ordering::Relaxed).max(1);
        let lanes = g.u32_at(OFF_LANES).load(Ordering::Relaxed) as usize;
        if !(1..=MAX_LANES).contains(&lanes) {
            return Err(invalid(format!("{lanes} lanes")));
        }
        g.lane_start = (0..lanes).map(|l| g.u32_at(OFF_LANE_START + 4 * l).load(Ordering::Relaxed) as usize).collect();
        g.lane_start.push(g.agents);
        if g.lane_start[0] != 0 || g.lane_start.windows(2).any(|w| w[0] > w[1]) {
            return Err(invalid(format!("lanes {:?}", g.lane_start)));
        }
        if Self::len_for(g.agents, lanes) > g.map.len() || agent >= g.agents {
            return Err(invalid(format!("agent {agent} is not among its {} agents", g.agents)));
        }
        g.me = Some(agent);
        g.my_lane = g.lane_of(agent);
        Ok(g)
    }

    /// Another mapping of the same gate as agent `agent` (tests; a spawned agent uses
    /// [`Gate::inherited`]).
    pub fn open_again(&self, agent: usize) -> Result<Gate, GateError> {
        Self::open(self.file.try_clone().map_err(GateError::Io)?, agent)
    }

    fn u32_at(&self, off: usize) -> &AtomicU32 {
        self.map.u32_at(off)
    }

    fn countdown(&self, lane: usize) -> &AtomicU64 {
        assert!(lane < self.lanes(), "lane {lane} of {}", self.lanes());
        self.map.u64_at(OFF_COUNTDOWN + 2 * LINE * lane)
    }

    fn host_at(&self, lane: usize) -> &AtomicU32 {
        assert!(lane < self.lanes(), "lane {lane} of {}", self.lanes());
        self.u32_at(OFF_HOST + 2 * LINE * lane)
    }

    fn answered_word(&self, w: usize) -> &AtomicU64 {
        assert!(w < Self::bitmap_words(self.agents));
        self.map.u64_at(Self::off_answered(self.lanes()) + 8 * w)
    }

    fn agent_word(&self, a: usize) -> &AtomicU32 {
        assert!(a < self.agents, "agent {a} of {}", self.agents);
        self.u32_at(Self::off_agent0(self.agents, self.lanes()) + (a / self.group) * LINE)
    }

    /// The lane of agent `a`.
    pub fn lane_of(&self, a: usize) -> usize {
        self.lane_start[1..].partition_point(|&s| s <= a).min(self.lanes() - 1)
    }

    /// The agents of lane `lane`.
    pub fn lane_agents(&self, lane: usize) -> std::ops::Range<usize> {
        self.lane_start[lane]..self.lane_start[lane + 1]
    }

    /// The bits of lane `lane`'s agents in word `w` of the answered bitmap.
    fn lane_mask(&self, lane: usize, w: usize) -> u64 {
        let r = self.lane_agents(lane);
        let (lo, hi) = ((w * 64).max(r.start), ((w + 1) * 64).min(r.end));
        match hi.saturating_sub(lo) {
            0 => 0,
            64 => u64::MAX,
            k => ((1u64 << k) - 1) << (lo - w * 64),
        }
    }

    /// Host: arms lane `lane`'s countdown for `tick` with `live` of its agents to answer and clears
    /// their answered bits (before any of them is woken for the tick).
    pub fn arm_lane(&self, lane: usize, tick: u64, live: u32) {
        for w in 0..Self::bitmap_words(self.agents) {
            let mask = self.lane_mask(lane, w);
            if mask == u64::MAX {
                self.answered_word(w).store(0, Ordering::Relaxed);
            } else if mask != 0 {
                self.answered_word(w).fetch_and(!mask, Ordering::Relaxed);
            }
        }
        self.countdown(lane).store(((tick as u32 as u64) << 32) | live as u64, Ordering::Release);
    }

    /// Host: wakes agent `a` and the others of its group (their views of the tick are out).
    pub fn wake(&self, a: usize) {
        let w = self.agent_word(a);
        w.fetch_add(1, Ordering::Release);
        futex::wake(w, u32::MAX, true);
    }

    /// The group (wake word) of agent `a`.
    pub fn group_of(&self, a: usize) -> usize {
        a / self.group
    }

    /// Host: whether every armed agent of lane `lane` answered `tick`.
    pub fn lane_done(&self, lane: usize, tick: u64) -> bool {
        self.countdown(lane).load(Ordering::Acquire) == (tick as u32 as u64) << 32
    }

    /// Host: lane `lane`'s host word, bumped at every wake-up of its host. Read it before
    /// collecting answers ([`Gate::take_lane_answered`]) and wait on that value
    /// ([`Gate::wait_lane`]), so an answer collected too late to be seen makes the wait return at
    /// once.
    pub fn lane_word(&self, lane: usize) -> u32 {
        self.host_at(lane).load(Ordering::Acquire)
    }

    /// Host: sleeps while lane `lane`'s host word still equals `seen` (at most `timeout`); true if
    /// it changed.
    pub fn wait_lane(&self, lane: usize, seen: u32, timeout: Duration) -> bool {
        let host = self.host_at(lane);
        let deadline = Instant::now() + timeout;
        loop {
            if host.load(Ordering::Acquire) != seen {
                return true;
            }
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            futex::wait(host, seen, Some(deadline - now), true);
        }
    }

    /// Host, from another of its threads: bumps lane `lane`'s host word and wakes its waiter (news
    /// from outside the gate, e.g. another transport's answers, so the wait returns).
    pub fn nudge_lane(&self, lane: usize) {
        let host = self.host_at(lane);
        host.fetch_add(1, Ordering::Release);
        futex::wake(host, 1, true);
    }

    /// Host: pushes onto `out` every agent of lane `lane` whose answered bit is set and not in
    /// `taken` (one bit per agent, as in the gate; cleared by the caller when it arms a tick),
    /// and adds them to `taken`. A bit means the agent counted down, so its commands of the tick
    /// are published. (A bit can be stale: an agent late for the last tick racing the arm.
    /// Callers treat a bit as a hint to look, never as an answer.)
    pub fn take_lane_answered(&self, lane: usize, taken: &mut [u64], out: &mut Vec<usize>) {
        for (w, t) in taken.iter_mut().enumerate().take(Self::bitmap_words(self.agents)) {
            let mask = self.lane_mask(lane, w);
            if mask == 0 {
                continue;
            }
            let mut new = self.answered_word(w).load(Ordering::Acquire) & mask & !*t;
            *t |= new;
            while new != 0 {
                out.push(w * 64 + new.trailing_zeros() as usize);
                new &= new - 1;
            }
        }
    }

    /// The number of u64 words of the answered bitmap (the size of `take_lane_answered`'s `taken`).
    pub fn answered_words(&self) -> usize {
        Self::bitmap_words(self.agents)
    }

    /// Agent: the value of its word, read before looking for views.
    pub fn seen(&self, a: usize) -> u32 {
        self.agent_word(a).load(Ordering::Acquire)
    }

    /// Agent: sleeps while its word still equals `seen` (at most `timeout`; after a signal
    /// interrupts the sleep, at most `timeout` more).
    pub fn wait_wake(&self, a: usize, seen: u32, timeout: Duration) {
        let w = self.agent_word(a);
        if w.load(Ordering::Acquire) != seen {
            return;
        }
        // The common case, one wake-up per tick: one FUTEX_WAIT with the whole timeout (the
        // kernel takes it relative) and no clock read.
        if futex::wait(w, seen, Some(timeout), true) != futex::Waited::Interrupted || w.load(Ordering::Acquire) != seen
        {
            return;
        }
        // Interrupted by a signal: the rest against a deadline.
        let deadline = Instant::now() + timeout;
        while w.load(Ordering::Acquire) == seen {
            let now = Instant::now();
            if now >= deadline {
                return;
            }
            futex::wait(w, seen, Some(deadline - now), true);
        }
    }

    /// Agent: once it answered `tick` for all its UAVs, sets its answered bit and counts down;
    /// the one that brings the count to a multiple of the step, or to zero, wakes the host. A
    /// stale tick (the host armed another) or an exhausted countdown changes nothing.
    pub fn done(&self, tick: u64) {
        let c = self.countdown(self.my_lane);
        let mut v = c.load(Ordering::Acquire);
        if (v >> 32) as u32 != tick as u32 || v as u32 == 0 {
            return;
        }
        if let Some(a) = self.me {
            self.answered_word(a / 64).fetch_or(1 << (a % 64), Ordering::Release);
        }
        loop {
            if (v >> 32) as u32 != tick as u32 || v as u32 == 0 {
                return;
            }
            match c.compare_exchange_weak(v, v - 1, Ordering::AcqRel, Ordering::Acquire) {
                Ok(_) => break,
                Err(now) => v = now,
            }
        }
        if ((v - 1) as u32).is_multiple_of(self.step) {
            self.nudge_lane(self.my_lane);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Host: waits until `tick` is answered (the host word changes with every wake-up).
    fn wait_tick(g: &Gate, tick: u64, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            let seen = g.lane_word(0);
            if g.lane_done(0, tick) {
                return true;
            }
            let now = Instant::now();
            if now >= deadline || !g.wait_lane(0, seen, deadline - now) && !g.lane_done(0, tick) {
                return false;
            }
        }
    }

    #[test]
    fn a_nudge_from_another_thread_ends_the_hosts_wait() {
        let host = std::sync::Arc::new(Gate::create(2, 1, 1).unwrap());
        host.arm_lane(0, 1, 2);
        let seen = host.lane_word(0);
        let h = host.clone();
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(30));
            h.nudge_lane(0);
        });
        let t0 = Instant::now();
        assert!(host.wait_lane(0, seen, Duration::from_secs(10)), "woken, not timed out");
        assert!(t0.elapsed() < Duration::from_secs(5));
        assert!(!host.lane_done(0, 1), "a nudge answers nothing");
        t.join().unwrap();
    }

    #[test]
    fn the_last_agent_of_a_tick_wakes_the_host_and_stale_ticks_change_nothing() {
        let host = Gate::create(3, 1, 8).unwrap();
        assert!(host.open_again(3).is_err(), "agent 3 of 3");
        let agents: Vec<Gate> = (0..3).map(|a| host.open_again(a).unwrap()).collect();
        let mut taken = vec![0; host.answered_words()];
        let mut out = Vec::new();
        host.arm_lane(0, 7, 3);
        let seen = host.lane_word(0);
        agents[0].done(7);
        agents[1].done(6); // stale: not counted, no bit
        // Step 8: one answer of three wakes nobody, but its bit is there to collect.
        assert!(!host.wait_lane(0, seen, Duration::from_millis(20)));
        assert!(!host.lane_done(0, 7));
        host.take_lane_answered(0, &mut taken, &mut out);
        assert_eq!(out, [0]);
        agents[1].done(7);
        agents[2].done(7);
        assert!(host.wait_lane(0, seen, Duration::from_secs(5)));
        assert!(host.lane_done(0, 7));
        out.clear();
        host.take_lane_answered(0, &mut taken, &mut out);
        assert_eq!(out, [1, 2], "each bit is collected once");
        agents[2].done(7); // exhausted countdown stays at zero
        assert_eq!(host.countdown(0).load(Ordering::Relaxed), 7 << 32);
        // Arming the next tick clears the bitmap.
        host.arm_lane(0, 8, 3);
        taken.fill(0);
        out.clear();
        host.take_lane_answered(0, &mut taken, &mut out);
        assert!(out.is_empty(), "{out:?}");
        assert!(!host.lane_done(0, 7) && !host.lane_done(0, 8));
        drop(agents);
        drop(host);
    }

    #[test]
    fn the_host_is_woken_every_step_answers_and_every_agent_has_its_own_bit() {
        // 130 agents: a bitmap of three words, the wake words after it.
        let host = Gate::create(130, 4, 4).unwrap();
        let agents: Vec<Gate> = (0..130).map(|a| host.open_again(a).unwrap()).collect();
        let mut taken = vec![0; host.answered_words()];
        assert_eq!(taken.len(), 3);
        let mut out = Vec::new();
        host.arm_lane(0, 1, 130);
        let w0 = host.lane_word(0);
        let mut collected = Vec::new();
        for a in (0..130).rev() {
            agents[a].done(1);
            // Wake-ups at 128, 124, ..., 4, 0 still to answer.
            let left = a as u32;
            let bumps = host.lane_word(0).wrapping_sub(w0);
            assert_eq!(bumps, 33 - left.div_ceil(4), "{left} left");
            host.take_lane_answered(0, &mut taken, &mut out);
            collected.append(&mut out);
        }
        assert_eq!(host.lane_word(0).wrapping_sub(w0), 33);
        assert!(host.lane_done(0, 1));
        assert_eq!(collected, (0..130).rev().collect::<Vec<_>>());
        // Agent words do not overlap the bitmap: waking agent 129 leaves the bits alone.
        host.wake(129);
        host.take_lane_answered(0, &mut taken, &mut out);
        assert!(out.is_empty());
        assert_ne!(agents[129].seen(129), agents[0].seen(0));
    }

    #[test]
    fn an_agent_sleeps_until_woken_across_threads_and_wakes_are_never_lost() {
        let host = Gate::create(1, 1, 1).unwrap();
        let agent = host.open_again(0).unwrap();
        // Read before the host's first wake, as an agent reads it before looking for views.
        let mut seen = agent.seen(0);
        let t = std::thread::spawn(move || {
            let mut got = 0;
            while got < 200 {
                agent.wait_wake(0, seen, Duration::from_secs(5));
                let now = agent.seen(0);
                assert_ne!(now, seen, "woke without a wake-up (or timed out)");
                got += now.wrapping_sub(seen);
                seen = now;
                agent.done(got as u64);
            }
        });
        for k in 1..=200u64 {
            host.arm_lane(0, k, 1);
            host.wake(0);
            assert!(wait_tick(&host, k, Duration::from_secs(5)), "tick {k} not answered");
        }
        t.join().unwrap();
    }

    #[test]
    fn an_agent_waits_out_its_timeout_without_a_wake_up_and_not_at_all_after_one() {
        let host = Gate::create(1, 1, 1).unwrap();
        let agent = host.open_again(0).unwrap();
        let seen = agent.seen(0);
        let t0 = Instant::now();
        agent.wait_wake(0, seen, Duration::from_millis(30));
        assert!(t0.elapsed() >= Duration::from_millis(30), "returned after {:?}", t0.elapsed());
        assert_eq!(agent.seen(0), seen);
        host.wake(0);
        let t0 = Instant::now();
        agent.wait_wake(0, seen, Duration::from_secs(60));
        assert!(t0.elapsed() < Duration::from_secs(30), "a wake-up before the wait is not lost");
    }

    #[test]
    fn lanes_count_down_and_wake_their_own_host_only() {
        assert!(Gate::create_lanes(10, 1, 1, &[1, 5]).is_err(), "lanes start at agent 0");
        assert!(Gate::create_lanes(10, 1, 1, &[0, 5, 5]).is_err(), "an empty lane");
        assert!(Gate::create_lanes(10, 1, 1, &[0, 10]).is_err(), "a lane past the agents");
        // Lane 0: agents 0..70 (across a bitmap word), lane 1: 70..130.
        let host = Gate::create_lanes(130, 4, 1000, &[0, 70]).unwrap();
        let agents: Vec<Gate> = (0..130).map(|a| host.open_again(a).unwrap()).collect();
        assert_eq!((agents[69].my_lane, agents[70].my_lane, agents[129].my_lane), (0, 1, 1));
        assert_eq!((host.lane_of(0), host.lane_of(69), host.lane_of(70), host.lane_of(129)), (0, 0, 1, 1));
        assert_eq!(host.lane_agents(1), 70..130);
        host.arm_lane(0, 3, 70);
        host.arm_lane(1, 3, 60);
        let (w0, w1) = (host.lane_word(0), host.lane_word(1));
        for a in &agents[70..] {
            a.done(3);
        }
        assert!(host.lane_done(1, 3) && !host.lane_done(0, 3));
        assert_eq!((host.lane_word(0), host.lane_word(1).wrapping_sub(w1)), (w0, 1), "only lane 1's host woke");
        let mut taken = vec![0; host.answered_words()];
        let mut out = Vec::new();
        host.take_lane_answered(0, &mut taken, &mut out);
        assert!(out.is_empty(), "lane 0 sees none of lane 1's bits: {out:?}");
        host.take_lane_answered(1, &mut taken, &mut out);
        assert_eq!(out, (70..130).collect::<Vec<_>>());
        for a in &agents[..70] {
            a.done(3);
        }
        assert!(host.wait_lane(0, w0, Duration::from_secs(5)) && host.lane_done(0, 3));
        // Arming lane 0 again clears its bits only.
        host.arm_lane(0, 4, 70);
        let mut fresh = vec![0; host.answered_words()];
        out.clear();
        host.take_lane_answered(0, &mut fresh, &mut out);
        assert!(out.is_empty());
        host.take_lane_answered(1, &mut fresh, &mut out);
        assert_eq!(out.len(), 60, "lane 1's bits stay until lane 1 is armed");
        drop(agents);
        drop(host);
    }

    #[test]
    fn nobody_can_resize_a_gate_and_only_a_gate_is_opened() {
        let host = Gate::create(2, 1, 1).unwrap();
        let agent = host.open_again(1).unwrap();
        // What an intruder of the same user could do: reopen it through /proc and truncate it.
        let again =
            std::fs::OpenOptions::new().read(true).write(true).open(format!("/proc/self/fd/{}", host.fd())).unwrap();
        assert!(again.set_len(0).is_err(), "the gate's size is sealed");
        host.arm_lane(0, 5, 1);
        agent.done(5);
        assert!(host.lane_done(0, 5), "the gate still works");
        // Sealed memory that is not a gate, and a gate of another layout, are refused.
        let blank = columba_os::sealed_memory("not-a-gate", 4096).unwrap();
        assert!(matches!(Gate::open(blank, 0), Err(GateError::Invalid(_))));
        let short = columba_os::sealed_memory("short", 16).unwrap();
        assert!(Gate::open(short, 0).is_err());
    }
}
