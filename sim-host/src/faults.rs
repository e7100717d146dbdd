//! Fault injection and the policies that answer faults: kill schedules (`--kill UAV@T`), seeded
//! chaos (`--chaos rate=R,seed=S,max=M`) and restart policies.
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
