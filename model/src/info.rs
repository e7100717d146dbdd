//! What the host tells its agents outside the tick: the run's facts ([`RunInfo`]) and, per agent,
//! what a hello must carry, the verdict on its last hello and its last rejected command
//! ([`AgentInfo`]). Both are values of the run's info blackboard (docs/wire.md, "Run info").
#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

/// Blackboard key of the [`RunInfo`].
pub const INFO_RUN_KEY: u64 = 0;
/// Blackboard key of agent 0's [`AgentInfo`]; agent `a`'s is `INFO_AGENT_KEY0 + a`.
pub const INFO_AGENT_KEY0: u64 = 1;

/// [`RunInfo::mode`]: lockstep (the host waits for every command of a tick).
pub const MODE_LOCKSTEP: u32 = 0;
/// [`RunInfo::mode`]: realtime (the host ticks at the wall rate).
pub const MODE_REALTIME: u32 = 1;

/// [`AgentInfo::status`]: the host waits for the hellos of incarnation `expect_incarnation`.
pub const AGENT_STARTING: u32 = 0;
/// [`AgentInfo::status`]: every UAV said hello; the agent is sent views.
pub const AGENT_LIVE: u32 = 1;
/// [`AgentInfo::status`]: lost; a hello of `expect_incarnation` brings it back (if that is not
/// [`NO_INCARNATION`]).
pub const AGENT_LOST: u32 = 2;
/// [`AgentInfo::status`]: lost; the host restarts it itself.
pub const AGENT_RESTARTING: u32 = 3;
/// [`AgentInfo::status`]: the run is over.
pub const AGENT_FINISHED: u32 = 4;
/// [`AgentInfo::expect_incarnation`]: no hello is accepted now.
pub const NO_INCARNATION: u32 = u32::MAX;

/// [`AgentInfo::verdict`]: no hello judged yet.
pub const VERDICT_NONE: u32 = 0;
/// [`AgentInfo::verdict`]: every UAV of the incarnation said hello; the agent is live.
pub const VERDICT_ACCEPTED: u32 = 1;
/// [`AgentInfo::verdict`]: the hello was refused (`verdict_reason`, `verdict_text`).
pub const VERDICT_REFUSED: u32 = 2;

/// [`AgentInfo::transport`] codes.
pub const TRANSPORT_ICEORYX2: u32 = 0;
pub const TRANSPORT_ZENOH: u32 = 1;

/// Capacity of [`RunInfo::run_id`].
pub const RUN_ID_BYTES: usize = 32;
/// Capacity of [`RunInfo::scenario`].
pub const SCENARIO_BYTES: usize = 64;
/// Capacity of the reason and field names of [`AgentInfo`].
pub const REASON_BYTES: usize = 24;
pub const FIELD_BYTES: usize = 16;
/// Capacity of [`AgentInfo::verdict_text`].
pub const TEXT_BYTES: usize = 128;

/// The run's facts, written once before any agent starts (`version` 0 until then).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("columba.RunInfo.v1"))]
pub struct RunInfo {
    /// `WIRE_VERSION` of the host; 0: not written yet.
    pub version: u32,
    pub n_uavs: u32,
    pub n_agents: u32,
    /// K: agent `a` runs UAVs `a·K .. min((a+1)·K, N)`.
    pub uavs_per_agent: u32,
    /// The control period (s).
    pub dt_ctrl: f64,
    /// The host's process id (same machine: an agent may watch it).
    pub host_pid: u32,
    /// `MODE_*`.
    pub mode: u32,
    /// Lockstep: an agent silent this long into a tick is lost (ms).
    pub tick_timeout_ms: u32,
    /// How long the host waits for the first hellos (ms).
    pub ready_timeout_ms: u32,
    /// NUL-padded UTF-8.
    pub run_id: [u8; RUN_ID_BYTES],
    /// The scenario's name, NUL-padded UTF-8 (cut at a character boundary).
    pub scenario: [u8; SCENARIO_BYTES],
}

/// One agent as the host sees it, rewritten whenever it changes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("columba.AgentInfo.v1"))]
pub struct AgentInfo {
    pub agent: u32,
    pub first_uav: u32,
    pub n_uavs: u32,
    /// `AGENT_*`.
    pub status: u32,
    /// The current incarnation.
    pub incarnation: u32,
    /// The incarnation a hello must carry now ([`NO_INCARNATION`]: none is accepted).
    pub expect_incarnation: u32,
    /// 1: the host starts this agent (a hello from elsewhere is only accepted while it starts).
    pub spawned: u32,
    /// `TRANSPORT_*`.
    pub transport: u32,
    /// Bumped at every verdict: an agent reads it before its hello and waits for a larger one.
    pub verdict_seq: u32,
    /// `VERDICT_*` of the last judged hello.
    pub verdict: u32,
    /// The UAV and incarnation the judged hello said.
    pub verdict_uav: u32,
    pub verdict_incarnation: u32,
    /// Why it was refused (NUL-padded: `version`, `wrong-secret`, `wrong-incarnation`, `not-its-uav`,
    /// `taken`, `restarts-exhausted`; empty when accepted).
    pub verdict_reason: [u8; REASON_BYTES],
    /// The verdict in words, NUL-padded UTF-8 (as the host's log says it).
    pub verdict_text: [u8; TEXT_BYTES],
    /// Commands of this agent rejected so far.
    pub rejected: u64,
    /// The last rejected command: the host's tick then, its UAV, reason, field, value and the
    /// range the field had to be in (when `reject_has_limit` is 1).
    pub reject_tick: u64,
    pub reject_uav: u32,
    pub reject_has_limit: u32,
    pub reject_value: f64,
    pub reject_limit: [f64; 2],
    pub reject_reason: [u8; REASON_BYTES],
    pub reject_field: [u8; FIELD_BYTES],
}

impl RunInfo {
    /// All zero: not written yet.
    pub fn zeroed() -> Self {
        // SAFETY: #[repr(C)] of integers, floats and byte arrays only; all-zero is valid.
        unsafe { std::mem::zeroed() }
    }
}

impl AgentInfo {
    /// All zero but for `expect_incarnation` ([`NO_INCARNATION`]).
    pub fn zeroed() -> Self {
        // SAFETY: as RunInfo::zeroed.
        let mut a: Self = unsafe { std::mem::zeroed() };
        a.expect_incarnation = NO_INCARNATION;
        a
    }
}

/// `s` into `dst`, NUL-padded, cut at a UTF-8 character boundary so that it fits.
pub fn put_text(dst: &mut [u8], s: &str) {
    let mut end = s.len().min(dst.len());
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    dst.fill(0);
    dst[..end].copy_from_slice(&s.as_bytes()[..end]);
}

/// The text of a NUL-padded field (lossy for invalid UTF-8).
pub fn text(src: &[u8]) -> String {
    let end = src.iter().position(|&b| b == 0).unwrap_or(src.len());
    String::from_utf8_lossy(&src[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, offset_of, size_of};

    #[test]
    fn layouts_are_pinned() {
        assert_eq!((size_of::<RunInfo>(), align_of::<RunInfo>()), (136, 8));
        assert_eq!(offset_of!(RunInfo, dt_ctrl), 16);
        assert_eq!(offset_of!(RunInfo, run_id), 40);
        assert_eq!(offset_of!(RunInfo, scenario), 72);
        assert_eq!((size_of::<AgentInfo>(), align_of::<AgentInfo>()), (288, 8));
        assert_eq!(offset_of!(AgentInfo, verdict_reason), 48);
        assert_eq!(offset_of!(AgentInfo, verdict_text), 72);
        assert_eq!(offset_of!(AgentInfo, rejected), 200);
        assert_eq!(offset_of!(AgentInfo, reject_value), 224);
        assert_eq!(offset_of!(AgentInfo, reject_limit), 232);
        assert_eq!(offset_of!(AgentInfo, reject_reason), 248);
        assert_eq!(offset_of!(AgentInfo, reject_field), 272);
    }

    #[test]
    fn text_is_cut_at_a_character_boundary_and_read_back() {
        let mut b = [0xffu8; 4];
        put_text(&mut b, "ab€c");
        assert_eq!(&b, b"ab\0\0");
        assert_eq!(text(&b), "ab");
        put_text(&mut b, "hello world");
        assert_eq!(text(&b), "hell");
        put_text(&mut b, "");
        assert_eq!(text(&b), "");
    }
}
