//! Fault injection and the policies that answer faults: kill schedules (`--kill UAV@T`), seeded
//! chaos (`--chaos rate=R,seed=S,max=M`), restart policies, and command validation.
use columba_model::wire::READY_TICK;
use columba_model::wire::{Command, DYNAMICS_POINT_MASS, OwnParams, WIRE_VERSION};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// `--kill UAV@T`: SIGKILL the agent of UAV at simulated time T.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kill {
    pub uav: usize,
    pub t: f64,
}

impl std::str::FromStr for Kill {
    type Err = String;
    fn from_str(s: &str) -> Result<Kill, String> {
        let (u, t) = s.split_once('@').ok_or_else(|| format!("--kill {s}: expected UAV@SECONDS"))?;
        let uav = u.parse().map_err(|_| format!("--kill {s}: `{u}` is not a UAV id"))?;
        let t: f64 = t.parse().map_err(|_| format!("--kill {s}: `{t}` is not a time in seconds"))?;
        if !(t.is_finite() && t >= 0.0) {
            return Err(format!("--kill {s}: the time must be a non-negative number"));
        }
        Ok(Kill { uav, t })
    }
}

/// `--chaos rate=R,seed=S,max=M`: kills of random live agents as a Poisson process of rate R
/// per simulated second, at most M.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chaos {
    pub rate: f64,
    pub seed: u64,
    pub max: u32,
}

impl std::str::FromStr for Chaos {
    type Err = String;
    fn from_str(s: &str) -> Result<Chaos, String> {
        let mut c = Chaos { rate: 0.0, seed: 1, max: u32::MAX };
        let mut have_rate = false;
        for part in s.split(',') {
            let (k, v) =
                part.split_once('=').ok_or_else(|| format!("--chaos {s}: expected key=value, got `{part}`"))?;
            match k {
                "rate" => {
                    c.rate = v.parse().map_err(|_| format!("--chaos: rate `{v}` is not a number"))?;
                    have_rate = true;
                }
                "seed" => c.seed = v.parse().map_err(|_| format!("--chaos: seed `{v}` is not an integer"))?,
                "max" => c.max = v.parse().map_err(|_| format!("--chaos: max `{v}` is not an integer"))?,
                _ => return Err(format!("--chaos: unknown key `{k}` (rate, seed, max)")),
            }
        }
        if !(have_rate && c.rate.is_finite() && c.rate > 0.0) {
            return Err(format!("--chaos {s}: needs rate=R with R > 0 (kills per simulated second)"));
        }
        Ok(c)
    }
}

/// The seeded chaos process.
pub struct ChaosProcess {
    pub spec: Chaos,
    rng: ChaCha8Rng,
    pub fired: u32,
}

impl ChaosProcess {
    pub fn new(spec: Chaos) -> Self {
        ChaosProcess { spec, rng: ChaCha8Rng::seed_from_u64(spec.seed), fired: 0 }
    }

    /// Over one tick of `dt` seconds: the index (into `candidates`) of the agent to kill, if any.
    pub fn draw(&mut self, dt: f64, candidates: usize) -> Option<usize> {
        let p = 1.0 - (-self.spec.rate * dt).exp();
        let hit = self.rng.random::<f64>() < p;
        if !hit || self.fired >= self.spec.max || candidates == 0 {
            return None;
        }
        self.fired += 1;
        Some(self.rng.random_range(0..candidates))
    }
}

/// When a lost agent is restarted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    Never,
    /// After a failure (killed, crashed, silent, faulty).
    OnFailure,
    /// Also after an agent exited by itself with status 0 during the run.
    Always,
}

/// Restart settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Restart {
    pub policy: RestartPolicy,
    pub max_restarts: u32,
    /// Delay before the first restart; doubled at each further restart of the same agent.
    pub backoff: std::time::Duration,
}

impl Default for Restart {
    fn default() -> Self {
        Restart { policy: RestartPolicy::Never, max_restarts: 3, backoff: std::time::Duration::from_millis(100) }
    }
}

/// Rejections that come from the UAV's own agent sending garbage: they count as its answer of the
/// tick (it answered, badly) and against the agent.
pub const GARBAGE: [&str; 5] = ["not-finite", "out-of-limits", "wrong-tick", "wrong-uav", "version"];

/// Whether a command of a live UAV that is not a hello answers `tick`: a valid one, or garbage of
/// this tick or a later one (a late command, of an earlier tick, does not).
pub fn counts_as_answer(c: &Command, reason: Option<&str>, tick: u64) -> bool {
    let late = c.tick < tick && reason == Some("wrong-tick");
    match reason {
        None => true,
        Some(r) => !late && GARBAGE.contains(&r) && c.tick != READY_TICK,
    }
}

/// Why a command is rejected, if it is.
#[allow(clippy::too_many_arguments)]
pub fn reject_reason(
    c: &Command,
    uav: usize,
    tick: u64,
    incarnation: u32,
    publisher: u128,
    expected_publisher: Option<u128>,
    own: &OwnParams,
    z: f64,
    t_h: f64,
) -> Option<&'static str> {
    if c.version != WIRE_VERSION {
        return Some("version");
    }
    if expected_publisher.is_some_and(|p| p != publisher) {
        return Some("wrong-publisher");
    }
    if c.uav as usize != uav {
        return Some("wrong-uav");
    }
    if c.incarnation != incarnation {
        return Some("old-incarnation");
    }
    if c.tick == READY_TICK {
        return Some("duplicate-hello");
    }
    if c.tick != tick {
        return Some("wrong-tick");
    }
    let vals = [c.v_c, c.psi_c, c.h_c, c.u[0], c.u[1], c.u[2]];
    if !vals.iter().all(|v| v.is_finite()) {
        return Some("not-finite");
    }
    if c.kind != DYNAMICS_POINT_MASS {
        let eps = 1e-9;
        let pi = std::f64::consts::PI;
        let in_speed = c.v_c >= own.v_min - eps && c.v_c <= own.v_max + eps;
        let in_heading = c.psi_c.abs() <= pi + eps;
        let in_climb = (c.h_c - z).abs() <= own.climb_max * t_h + 1e-6;
        if !(in_speed && in_heading && in_climb) {
            return Some("out-of-limits");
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
        assert!(counts_as_answer(&c, None, 10));
        for r in GARBAGE {
            assert!(counts_as_answer(&c, Some(r), 10), "{r}");
        }
        // An earlier tick's command is late, not garbage.
        assert!(!counts_as_answer(&c, Some("wrong-tick"), 11));
        // A later tick's is garbage.
        assert!(counts_as_answer(&c, Some("wrong-tick"), 9));
        for r in ["wrong-publisher", "old-incarnation", "duplicate-hello"] {
            assert!(!counts_as_answer(&c, Some(r), 10), "{r}");
        }
        c.tick = READY_TICK;
        assert!(!counts_as_answer(&c, Some("version"), 10), "a hello never answers");
    }

    #[test]
    fn kill_and_chaos_specs_parse_and_refuse_nonsense() {
        assert_eq!("3@20".parse::<Kill>().unwrap(), Kill { uav: 3, t: 20.0 });
        assert!("3".parse::<Kill>().is_err());
        assert!("x@2".parse::<Kill>().is_err());
        assert!("1@-2".parse::<Kill>().is_err());
        let c: Chaos = "rate=0.05,seed=7,max=3".parse().unwrap();
        assert_eq!(c, Chaos { rate: 0.05, seed: 7, max: 3 });
        assert!("seed=1".parse::<Chaos>().is_err());
        assert!("rate=0".parse::<Chaos>().is_err());
        assert!("rate=1,foo=2".parse::<Chaos>().is_err());
    }

    #[test]
    fn chaos_is_seeded_and_capped() {
        let spec = Chaos { rate: 5.0, seed: 3, max: 4 };
        let run = || {
            let mut c = ChaosProcess::new(spec);
            (0..200).map(|_| c.draw(0.1, 10)).collect::<Vec<_>>()
        };
        let a = run();
        assert_eq!(a, run());
        assert_eq!(a.iter().filter(|x| x.is_some()).count(), 4);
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
        let r = |c: &Command, p: u128| reject_reason(c, 2, 7, 1, p, Some(9), &own, 100.0, 2.0);
        assert_eq!(r(&c, 9), None);
        assert_eq!(r(&c, 8), Some("wrong-publisher"));
        let mut d = c;
        d.v_c = f64::NAN;
        assert_eq!(r(&d, 9), Some("not-finite"));
        d = c;
        d.v_c = 40.0;
        assert_eq!(r(&d, 9), Some("out-of-limits"));
        d = c;
        d.h_c = 200.0;
        assert_eq!(r(&d, 9), Some("out-of-limits"));
        d = c;
        d.tick = 8;
        assert_eq!(r(&d, 9), Some("wrong-tick"));
        d = c;
        d.incarnation = 0;
        assert_eq!(r(&d, 9), Some("old-incarnation"));
        d = c;
        d.uav = 3;
        assert_eq!(r(&d, 9), Some("wrong-uav"));
    }
}
