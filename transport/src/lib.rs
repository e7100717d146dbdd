//! `columba-transport`: how views and commands travel between the host and its agents. Each
//! transport's two sides live together; the host's control loop and the agent's loop see only
//! the traits of [`link`].
//!
//! - [`link`]: [`link::HostLink`] and [`link::AgentLink`], and what an agent connects with.
//! - [`iox`]: iceoryx2 zero-copy shared memory (the default), woken through the futex tick gate
//!   ([`gate`]) or iceoryx2 event services.
//! - [`uds`]: Unix domain sockets with bincode frames, the copy-through-the-kernel baseline.
//! - [`inproc`]: agents as threads of the host, crossbeam channels, the no-process lower bound.
//! - [`zenoh`]: Eclipse Zenoh sessions, for agents on other machines (the same batches as puts).
//! - [`mixed`]: one run over both, the local agents on iceoryx2 and the remote ones on Zenoh.
//! - [`wake`]: how a tick's wake-ups travel on iceoryx2 (events, the tick gate), as one trait per side.
//! - [`ipc`]: one run's iceoryx2 namespace (prefix, root, service and node names), dead-node
//!   cleanup and the removal of the run's files.
//! - [`doubles`]: misbehaving agents for the fault tests (only with the `test-doubles` feature).
//! - [`Wait`]: how a process waits for its next message, on every transport.
pub mod doubles;
pub mod gate;
pub mod inproc;
pub mod iox;
pub mod ipc;
pub mod link;
pub mod mixed;
pub mod uds;
pub mod wake;
pub mod zenoh;

/// How a process waits for its next message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// Block until woken (the tick gate, an event listener, a socket, a channel).
    Block,
    /// Busy-poll, yielding the core between polls (pure busy-waiting starves a peer that shares
    /// the core).
    Spin,
    /// Spin for a bounded time, then block.
    Hybrid { spin_us: u64 },
}

impl Wait {
    pub fn name(self) -> &'static str {
        match self {
            Wait::Block => "block",
            Wait::Spin => "spin",
            Wait::Hybrid { .. } => "hybrid",
        }
    }
    /// Whether senders notify the peer (everyone but pure spinners).
    pub fn notifies(self) -> bool {
        self != Wait::Spin
    }
    /// The spin budget before blocking; unlimited for `Spin`.
    pub fn spin_budget(self) -> Option<std::time::Duration> {
        match self {
            Wait::Block => Some(std::time::Duration::ZERO),
            Wait::Spin => None,
            Wait::Hybrid { spin_us } => Some(std::time::Duration::from_micros(spin_us)),
        }
    }
}
