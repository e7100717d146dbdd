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
#[derive(Debug, Clone, Copy, Default, PartialEq)]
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
    /// Its dynamics kind and setpoints (`v_c, psi_c, h_c`, then `u`), for a rejection's detail.
    pub kind: u32,
    pub setpoints: [f64; 6],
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
            kind: c.kind,
            setpoints: [c.v_c, c.psi_c, c.h_c, c.u[0], c.u[1], c.u[2]],
        }
    }
}

/// The names of [`Received::setpoints`].
const SETPOINTS: [&str; 6] = ["v_c", "psi_c", "h_c", "u[0]", "u[1]", "u[2]"];

/// The range each limited setpoint of a UAV of type limits `own` at height `z` must fall in (the
/// altitude within `climb_max · t_h` of `z`, `t_h` the host's climb horizon; any wrapped heading), by index of
/// [`Received::setpoints`]; a point-mass command's `u` is free.
fn limits(own: &OwnParams, z: f64, t_h: f64) -> [(usize, f64, f64); 3] {
    let pi = std::f64::consts::PI;
    let climb = own.climb_max * t_h;
    [(0, own.v_min, own.v_max), (1, -pi, pi), (2, z - climb, z + climb)]
}

/// The slack of each limit of [`limits`] (speed and heading, altitude).
const LIMIT_EPS: [f64; 3] = [1e-9, 1e-9, 1e-6];

/// What a rejected command was held against: the field, its value and the range it must be in.
#[derive(Debug, Clone, PartialEq)]
pub struct Detail {
    pub field: &'static str,
    pub value: f64,
    pub limit: Option<[f64; 2]>,
}

/// Why `m`, for UAV `uav` at the host's `tick` of agent incarnation `incarnation`, was rejected
/// for `reason`: the field that failed, with its value and allowed range where it has one (the
/// arguments of [`reject`]).
#[allow(clippy::too_many_arguments)]
pub fn detail(
    m: &Received,
    reason: Reject,
    uav: usize,
    tick: u64,
    incarnation: u32,
    own: &OwnParams,
    z: f64,
    t_h: f64,
) -> Detail {
    let exact = |field, value: u64, want: u64| Detail { field, value: value as f64, limit: Some([want as f64; 2]) };
    match reason {
        Reject::Version => exact("version", m.version as u64, WIRE_VERSION as u64),
        Reject::WrongUav => exact("uav", m.uav as u64, uav as u64),
        Reject::OldIncarnation => exact("incarnation", m.incarnation as u64, incarnation as u64),
        Reject::WrongTick | Reject::Late | Reject::DuplicateHello => exact("tick", m.tick, tick),
        Reject::NotFinite => {
            let k = m.setpoints.iter().position(|v| !v.is_finite()).unwrap_or(0);
            Detail { field: SETPOINTS[k], value: m.setpoints[k], limit: None }
        }
        Reject::OutOfLimits => {
            let failed = limits(own, z, t_h)
                .into_iter()
                .zip(LIMIT_EPS)
                .find(|&((k, lo, hi), eps)| !(m.setpoints[k] >= lo - eps && m.setpoints[k] <= hi + eps));
            match failed {
                Some(((k, lo, hi), _)) => Detail { field: SETPOINTS[k], value: m.setpoints[k], limit: Some([lo, hi]) },
                None => Detail { field: "v_c", value: m.setpoints[0], limit: None },
            }
        }
        Reject::WrongPublisher | Reject::StrayHello | Reject::WrongSecret | Reject::NotLive => {
            Detail { field: "uav", value: m.uav as f64, limit: None }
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
        let set = [c.v_c, c.psi_c, c.h_c];
        let within = limits(own, z, t_h).into_iter().zip(LIMIT_EPS).all(|((k, lo, hi), eps)| {
            let v = set[k];
            v >= lo - eps && v <= hi + eps
        });
        if !within {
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

    /// A UAV type of 12–25 m/s climbing at most 5 m/s.
    fn test_type() -> OwnParams {
        OwnParams {
            v_min: 12.0,
            v_max: 25.0,
            turn_rate: 0.3,
            climb_max: 5.0,
            r_sense: 150.0,
            target: [0.0; 3],
            informed: 0,
            rank: 3,
        }
    }

    #[test]
    fn validation_reasons() {
        let own = test_type();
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
        // The limits hold at their edges.
        for (v, h, psi) in [(12.0, 110.0, std::f64::consts::PI), (25.0, 90.0, -std::f64::consts::PI)] {
            d = c;
            (d.v_c, d.h_c, d.psi_c) = (v, h, psi);
            assert_eq!(r(&d, 9), None, "{v} {h} {psi}");
        }
    }

    #[test]
    fn a_rejections_detail_names_the_field_its_value_and_its_range() {
        let own = test_type();
        let mut c = Command::zeroed();
        (c.version, c.uav, c.tick, c.incarnation, c.v_c, c.h_c) = (WIRE_VERSION, 2, 7, 1, 20.0, 105.0);
        let judge = |c: &Command| {
            let r = reject(c, 2, 7, 1, 9, Some(9), &own, 100.0, 2.0)?;
            Some((r, detail(&Received::of(c, 9, 0), r, 2, 7, 1, &own, 100.0, 2.0)))
        };
        assert_eq!(judge(&c), None);
        let mut d = c;
        d.h_c = 200.0;
        assert_eq!(
            judge(&d),
            Some((Reject::OutOfLimits, Detail { field: "h_c", value: 200.0, limit: Some([90.0, 110.0]) }))
        );
        d = c;
        d.v_c = 40.0;
        assert_eq!(
            judge(&d),
            Some((Reject::OutOfLimits, Detail { field: "v_c", value: 40.0, limit: Some([12.0, 25.0]) }))
        );
        d = c;
        d.psi_c = 10.0;
        let (r, e) = judge(&d).unwrap();
        assert_eq!((r, e.field, e.value), (Reject::OutOfLimits, "psi_c", 10.0));
        assert_eq!(e.limit, Some([-std::f64::consts::PI, std::f64::consts::PI]));
        d = c;
        d.u[1] = f64::INFINITY;
        assert_eq!(judge(&d), Some((Reject::NotFinite, Detail { field: "u[1]", value: f64::INFINITY, limit: None })));
        d = c;
        d.tick = 9;
        assert_eq!(judge(&d), Some((Reject::WrongTick, Detail { field: "tick", value: 9.0, limit: Some([7.0, 7.0]) })));
        d = c;
        d.incarnation = 0;
        assert_eq!(judge(&d).unwrap().1, Detail { field: "incarnation", value: 0.0, limit: Some([1.0, 1.0]) });
    }
}
