//! Monte Carlo comparison of controllers over seeds (`columba compare`): every controller over
//! the same starts, runs spread over the cores, results aggregated in seed order so the table is
//! the same whatever the scheduling.
use crate::scenario::{Scenario, ScenarioError};
use crate::sim;
use crate::world::{Summary, Variant, World};
use serde::Serialize;

pub use crate::sim::{Loss, check_losses};

/// Runs one seed with `losses` applied, on one thread (the runs of a comparison are spread
/// over the cores instead): [`sim::run`].
pub fn run_one(
    scn: &Scenario,
    seed: u64,
    variant: Variant,
    losses: &[Loss],
    on_tick: impl FnMut(&World),
) -> Result<Summary, ScenarioError> {
    sim::run(scn, seed, variant, 1, losses, on_tick)
}

/// Which rule set: the plain [SPEC] model or the defaults with every [SCALE] rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Rules {
    Spec,
    Scale,
}

impl Rules {
    pub fn parse(s: &str) -> Option<Rules> {
        match s {
            "spec" => Some(Rules::Spec),
            "scale" => Some(Rules::Scale),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Rules::Spec => "spec",
            Rules::Scale => "scale",
        }
    }
    /// The scenario with this rule set applied.
    pub fn apply(self, s: &Scenario) -> Scenario {
        let mut s = s.clone();
        if self == Rules::Spec {
            s.to_spec_rules();
        }
        s
    }
}

/// One row of the comparison table.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Row {
    pub controller: String,
    pub rules: String,
    pub scenario: String,
    pub runs: usize,
    pub clean_runs: usize,
    pub clean_rate: f64,
    pub arrival_rate: f64,
    pub arrival_time_mean_s: Option<f64>,
    pub arrival_time_sd_s: Option<f64>,
    pub collision_runs: usize,
    pub min_separation_m: f64,
    pub penetration_runs: usize,
    /// Runs in which not every UAV that is not lost arrived by t_max.
    pub unarrived_runs: usize,
    pub min_clearance_m: f64,
    pub order_mean: f64,
    pub order_min: f64,
    pub hierarchical_share: f64,
    pub temp_target_activations: f64,
    /// Commands the safety rule replaced, per run.
    pub safety_overrides: f64,
    /// Mean |Σf| per UAV per tick (N), averaged over the runs.
    pub control_effort_mean: f64,
    /// UAVs lost in every run (`--lose`), as `UAV@T`.
    pub lost: Vec<String>,
    /// Seeds of the runs that were not clean.
    pub failed_seeds: Vec<u64>,
}

/// Runs `variant` on seeds 1..=k with `threads` workers; summaries in seed order.
pub fn run_seeds(
    scn: &Scenario,
    variant: Variant,
    seeds: &[u64],
    threads: usize,
) -> Result<Vec<Summary>, ScenarioError> {
    run_seeds_with(scn, variant, seeds, threads, &[], |_| {})
}

/// [`run_seeds`] with losses, calling `done(k)` as each run finishes (in any order).
pub fn run_seeds_with(
    scn: &Scenario,
    variant: Variant,
    seeds: &[u64],
    threads: usize,
    losses: &[Loss],
    done: impl Fn(usize) + Sync,
) -> Result<Vec<Summary>, ScenarioError> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut out: Vec<Option<Result<Summary, ScenarioError>>> = (0..seeds.len()).map(|_| None).collect();
    let slots = std::sync::Mutex::new(&mut out);
    std::thread::scope(|sc| {
        for _ in 0..threads.max(1).min(seeds.len().max(1)) {
            sc.spawn(|| {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if k >= seeds.len() {
                        break;
                    }
                    let r = run_one(scn, seeds[k], variant, losses, |_| {});
                    slots.lock().unwrap()[k] = Some(r);
                    done(k);
                }
            });
        }
    });
    out.into_iter().map(|r| r.expect("every seed ran")).collect()
}

/// Aggregates summaries into a row.
pub fn aggregate(controller: Variant, rules: Rules, runs: &[Summary]) -> Row {
    aggregate_with(controller, rules, runs, &[])
}

/// [`aggregate`] for runs that lost `losses`.
pub fn aggregate_with(controller: Variant, rules: Rules, runs: &[Summary], losses: &[Loss]) -> Row {
    let n = runs.len().max(1) as f64;
    let arrived: Vec<f64> = runs.iter().filter_map(|r| r.arrival_time_s).collect();
    let mean = (!arrived.is_empty()).then(|| arrived.iter().sum::<f64>() / arrived.len() as f64);
    let sd = mean
        .filter(|_| arrived.len() > 1)
        .map(|m| (arrived.iter().map(|t| (t - m).powi(2)).sum::<f64>() / (arrived.len() - 1) as f64).sqrt());
    let clean_runs = runs.iter().filter(|r| r.clean).count();
    Row {
        controller: controller.name().into(),
        rules: rules.name().into(),
        scenario: runs.first().map(|r| r.scenario.clone()).unwrap_or_default(),
        runs: runs.len(),
        clean_runs,
        clean_rate: clean_runs as f64 / n,
        arrival_rate: arrived.len() as f64 / n,
        arrival_time_mean_s: mean,
        arrival_time_sd_s: sd,
        collision_runs: runs.iter().filter(|r| r.collisions > 0).count(),
        min_separation_m: runs.iter().map(|r| r.min_separation_m).fold(f64::INFINITY, f64::min),
        penetration_runs: runs.iter().filter(|r| r.penetrations > 0).count(),
        unarrived_runs: runs.iter().filter(|r| !r.arrived).count(),
        min_clearance_m: runs.iter().map(|r| r.min_clearance_m).fold(f64::INFINITY, f64::min),
        order_mean: runs.iter().map(|r| r.order_mean).sum::<f64>() / n,
        order_min: runs.iter().map(|r| r.order_min).fold(f64::INFINITY, f64::min),
        hierarchical_share: runs.iter().map(|r| r.hierarchical_share).sum::<f64>() / n,
        temp_target_activations: runs.iter().map(|r| r.temp_target_activations as f64).sum::<f64>() / n,
        safety_overrides: runs.iter().map(|r| r.safety_overrides as f64).sum::<f64>() / n,
        control_effort_mean: runs.iter().map(|r| r.control_effort_mean).sum::<f64>() / n,
        lost: losses.iter().map(|l| format!("{}@{}", l.uav, l.t)).collect(),
        failed_seeds: runs.iter().filter(|r| !r.clean).map(|r| r.seed).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parallel_runs_match_sequential_runs() {
        let mut s = crate::scenario::load("paper").unwrap();
        s.mission.t_max = 15.0;
        let seeds = [1, 2, 3];
        let par = run_seeds(&s, Variant::Pigeon, &seeds, 2).unwrap();
        let seq = run_seeds(&s, Variant::Pigeon, &seeds, 1).unwrap();
        let h = |v: &[Summary]| v.iter().map(|r| r.trajectory_hash.clone()).collect::<Vec<_>>();
        assert_eq!(h(&par), h(&seq));
        let row = aggregate(Variant::Pigeon, Rules::Scale, &par);
        assert_eq!(row.runs, 3);
        assert_eq!(row.clean_runs, 0, "15 s is too short to arrive");
        assert_eq!(row.unarrived_runs, 3);
        assert_eq!(row.failed_seeds, vec![1, 2, 3]);
        // Arrivals count apart from penetrations and collisions.
        let mut mixed = par.clone();
        mixed[0].arrived = true;
        mixed[1].penetrations = 2;
        let row = aggregate(Variant::Pigeon, Rules::Scale, &mixed);
        assert_eq!((row.unarrived_runs, row.penetration_runs, row.collision_runs), (2, 1, 0));
    }

    #[test]
    fn losses_parse_and_a_lost_uav_holds_its_command() {
        assert_eq!("0@30".parse::<Loss>().unwrap(), Loss { uav: 0, t: 30.0 });
        assert!("0".parse::<Loss>().is_err());
        assert!("x@3".parse::<Loss>().is_err());
        assert!("1@-2".parse::<Loss>().is_err());
        let mut s = crate::scenario::load("paper").unwrap();
        s.mission.t_max = 12.0;
        // No loss: the same bits as sim::run.
        let a = run_one(&s, 1, Variant::Pigeon, &[], |_| {}).unwrap();
        let b = sim::run(&s, 1, Variant::Pigeon, 1, &[], |_| {}).unwrap();
        assert_eq!(a.trajectory_hash, b.trajectory_hash);
        // A loss at t = 5 s: the lost UAV keeps its last heading setpoint; the run differs.
        let mut psi = Vec::new();
        let c = run_one(&s, 1, Variant::Pigeon, &[Loss { uav: 0, t: 5.0 }], |w| {
            if w.is_lost(0) {
                psi.push(w.uav_state(0).heading);
            }
        })
        .unwrap();
        assert_ne!(c.trajectory_hash, a.trajectory_hash);
        assert!(psi.len() > 60);
        assert!(check_losses(&s, &[Loss { uav: 10, t: 1.0 }]).is_err());
    }

    #[test]
    fn spec_rules_turn_every_scale_rule_off() {
        let s = crate::scenario::load("paper").unwrap();
        let p = crate::world::controller_params(&Rules::Spec.apply(&s), Variant::Pigeon);
        assert_eq!(p.rules, 0);
        assert_eq!(p.target_floor, s.params.spec_target_floor);
        assert_eq!(p.w_h, s.params.spec_w_h);
    }

    #[test]
    fn the_dead_end_wall_is_on_by_default_and_off_by_name() {
        use columba_model::wire::rule::SAFETY_DEAD_END;
        let mut s = crate::scenario::load("paper").unwrap();
        assert_ne!(crate::world::controller_params(&s, Variant::Pigeon).rules & SAFETY_DEAD_END, 0);
        s.rule_off("safety_dead_end").unwrap();
        assert_eq!(crate::world::controller_params(&s, Variant::Pigeon).rules & SAFETY_DEAD_END, 0);
    }
}
