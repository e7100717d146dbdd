//! Command validation: why a command is rejected ([`Reject`]), and whether it answers the tick.
use columba_model::wire::{Command, DYNAMICS_POINT_MASS, OwnParams, READY_TICK, WIRE_VERSION};

/// Why the host rejected a command (counted by [`Reject::name`] in `faults.rejected`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Reject {
    /// Another wire version.
    Version,
    /// Not from the publisher that said the UAV's hello.
    WrongPublisher,
    /// For another UAV than the service's.
    WrongUav,
    /// From an earlier incarnation of the agent.
    OldIncarnation,
    /// A second hello from a live agent.
    DuplicateHello,
    /// For another tick.
    WrongTick,
    /// A setpoint that is NaN or infinite.
    NotFinite,
    /// Beyond the UAV type's limits (speed, heading, climb over the altitude horizon).
    OutOfLimits,
    /// A hello that is not expected (wrong incarnation or UAV, or its agent is not starting).
    StrayHello,
    /// A hello without the run's secret (a process that is not one of the run's agents).
    WrongSecret,
    /// For a UAV whose agent is not live.
    NotLive,
    /// For an earlier tick.
    Late,
}

impl Reject {
    pub fn name(self) -> &'static str {
        match self {
            Reject::Version => "version",
            Reject::WrongPublisher => "wrong-publisher",
            Reject::WrongUav => "wrong-uav",
            Reject::OldIncarnation => "old-incarnation",
            Reject::DuplicateHello => "duplicate-hello",
            Reject::WrongTick => "wrong-tick",
            Reject::NotFinite => "not-finite",
            Reject::OutOfLimits => "out-of-limits",
            Reject::StrayHello => "stray-hello",
            Reject::WrongSecret => "wrong-secret",
            Reject::NotLive => "not-live",
            Reject::Late => "late",
        }
    }

    /// Garbage from the UAV's own agent: it counts as the agent's answer of the tick (it
    /// answered, badly) and against the agent.
    pub fn is_garbage(self) -> bool {
        matches!(self, Reject::NotFinite | Reject::OutOfLimits | Reject::WrongTick | Reject::WrongUav | Reject::Version)
    }
}

impl std::fmt::Display for Reject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Whether a command of a live UAV for tick `cmd_tick` answers `tick`: a valid one, or garbage of
/// this tick or a later one (a late command, of an earlier tick, does not; a hello never does).
pub fn counts_as_answer(cmd_tick: u64, reason: Option<Reject>, tick: u64) -> bool {
    match reason {
        None => true,
        Some(r) => !(cmd_tick < tick && r == Reject::WrongTick) && r.is_garbage() && cmd_tick != READY_TICK,
    }
}

/// What the host keeps of a command it took (the command itself is copied once, straight from
/// the transport into the UAV's command slot, and only if it applies).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Received {
    pub version: u32,
    pub tick: u64,
    pub uav: u32,
    pub incarnation: u32,
    /// The agent's stamps: when it read the view, when it sent the command.
    pub recv_stamp_ns: u64,
    pub send_stamp_ns: u64,
    /// The iceoryx2 publisher (or the transport's stand-in) it came from.
    pub publisher: u128,
    /// When the host took it.
    pub recv_ns: u64,
}

impl Received {
    /// Whether a hello says the run's `secret` ([`Command::hello`]).
    pub fn says_secret(&self, secret: &columba_model::wire::Secret) -> bool {
        (self.recv_stamp_ns, self.send_stamp_ns) == columba_model::wire::stamps_of(secret)
    }

    pub fn of(c: &Command, publisher: u128, recv_ns: u64) -> Received {
        Received {
            version: c.version,
            tick: c.tick,
            uav: c.uav,
            incarnation: c.incarnation,
            recv_stamp_ns: c.recv_stamp_ns,
            send_stamp_ns: c.send_stamp_ns,
            publisher,
            recv_ns,
        }
    }
}

/// Why a command for UAV `uav` at `tick` is rejected, if it is: the agent's `incarnation`,
/// the `publisher` it came from against the one that said hello, and the UAV's type limits
/// `own` at height `z` with the altitude horizon `t_h`.
#[allow(clippy::too_many_arguments)]
pub fn reject(
    c: &Command,
    uav: usize,
    tick: u64,
    incarnation: u32,
    publisher: u128,
    expected_publisher: Option<u128>,
    own: &OwnParams,
    z: f64,
    t_h: f64,
) -> Option<Reject> {
    if c.version != WIRE_VERSION {
        return Some(Reject::Version);
    }
    if expected_publisher.is_some_and(|p| p != publisher) {
        return Some(Reject::WrongPublisher);
    }
    if c.uav as usize != uav {
        return Some(Reject::WrongUav);
    }
    if c.incarnation != incarnation {
        return Some(Reject::OldIncarnation);
    }
    if c.tick == READY_TICK {
        return Some(Reject::DuplicateHello);
    }
    if c.tick != tick {
        return Some(Reject::WrongTick);
    }
    let vals = [c.v_c, c.psi_c, c.h_c, c.u[0], c.u[1], c.u[2]];
    if !vals.iter().all(|v| v.is_finite()) {
        return Some(Reject::NotFinite);
    }
    if c.kind != DYNAMICS_POINT_MASS {
        let eps = 1e-9;
        let pi = std::f64::consts::PI;
        let in_speed = c.v_c >= own.v_min - eps && c.v_c <= own.v_max + eps;
        let in_heading = c.psi_c.abs() <= pi + eps;
        let in_climb = (c.h_c - z).abs() <= own.climb_max * t_h + 1e-6;
        if !(in_speed && in_heading && in_climb) {
            return Some(Reject::OutOfLimits);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_of_this_tick_or_later_answers_and_late_or_foreign_commands_do_not() {
        let mut c = Command::zeroed();
        c.tick = 10;
        assert!(counts_as_answer(c.tick, None, 10));
        for r in [Reject::NotFinite, Reject::OutOfLimits, Reject::WrongTick, Reject::WrongUav, Reject::Version] {
            assert!(counts_as_answer(c.tick, Some(r), 10), "{r}");
        }
        // An earlier tick's command is late, not garbage.
        assert!(!counts_as_answer(c.tick, Some(Reject::WrongTick), 11));
        // A later tick's is garbage.
        assert!(counts_as_answer(c.tick, Some(Reject::WrongTick), 9));
        for r in [Reject::WrongPublisher, Reject::OldIncarnation, Reject::DuplicateHello, Reject::Late] {
            assert!(!counts_as_answer(c.tick, Some(r), 10), "{r}");
        }
        c.tick = READY_TICK;
        assert!(!counts_as_answer(c.tick, Some(Reject::Version), 10), "a hello never answers");
    }

    #[test]
    fn validation_reasons() {
        let own = OwnParams {
            v_min: 12.0,
            v_max: 25.0,
            turn_rate: 0.3,
            climb_max: 5.0,
            r_sense: 150.0,
            target: [0.0; 3],
            informed: 0,
            rank: 3,
        };
        let mut c = Command::zeroed();
        c.version = WIRE_VERSION;
        c.uav = 2;
        c.tick = 7;
        c.incarnation = 1;
        c.v_c = 20.0;
        c.h_c = 105.0;
        let r = |c: &Command, p: u128| reject(c, 2, 7, 1, p, Some(9), &own, 100.0, 2.0);
        assert_eq!(r(&c, 9), None);
        assert_eq!(r(&c, 8), Some(Reject::WrongPublisher));
        let mut d = c;
        d.v_c = f64::NAN;
        assert_eq!(r(&d, 9), Some(Reject::NotFinite));
        d = c;
        d.v_c = 40.0;
        assert_eq!(r(&d, 9), Some(Reject::OutOfLimits));
        d = c;
        d.h_c = 200.0;
        assert_eq!(r(&d, 9), Some(Reject::OutOfLimits));
        d = c;
        d.tick = 8;
        assert_eq!(r(&d, 9), Some(Reject::WrongTick));
        d = c;
        d.incarnation = 0;
        assert_eq!(r(&d, 9), Some(Reject::OldIncarnation));
        d = c;
        d.uav = 3;
        assert_eq!(r(&d, 9), Some(Reject::WrongUav));
    }
}
