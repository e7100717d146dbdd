//! Run metrics (docs/model.md §9), the same for every controller.
use serde::{Deserialize, Serialize};

/// Accumulators updated at control ticks and dynamics steps.
#[derive(Debug, Clone)]
pub struct Metrics {
    pub ticks: u64,
    pub min_separation: f64,
    /// Distinct pairs that came closer than r_collision after the grace time.
    pub collision_pairs: std::collections::BTreeSet<(u32, u32)>,
    pub min_clearance: f64,
    pub penetrations: u64,
    pub order_sum: f64,
    pub order_min: f64,
    pub h_share_sum: f64,
    pub activations: u64,
    /// Commands the safety rule replaced.
    pub safety_overrides: u64,
    pub mean_distance_sum: f64,
    pub components_max: u32,
    pub components_last: u32,
    /// Σ |Σf| over every applied command (control effort: the magnitude of the commanded force
    /// the controller computed, whatever the dynamics).
    pub effort_sum: f64,
    /// Commands counted in `effort_sum`.
    pub effort_commands: u64,
}

impl Default for Metrics {
    fn default() -> Self {
        Metrics {
            ticks: 0,
            min_separation: f64::INFINITY,
            collision_pairs: Default::default(),
            min_clearance: f64::INFINITY,
            penetrations: 0,
            order_sum: 0.0,
            order_min: 1.0,
            h_share_sum: 0.0,
            activations: 0,
            safety_overrides: 0,
            mean_distance_sum: 0.0,
            components_max: 0,
            components_last: 0,
            effort_sum: 0.0,
            effort_commands: 0,
        }
    }
}

impl Metrics {
    /// Counts one command's force Σf (a non-finite one, which the host rejects anyway, is skipped).
    #[inline]
    pub fn add_effort(&mut self, force: [f64; 3]) {
        let f = (force[0] * force[0] + force[1] * force[1] + force[2] * force[2]).sqrt();
        if f.is_finite() {
            self.effort_sum += f;
            self.effort_commands += 1;
        }
    }

    /// Mean |Σf| per UAV per control tick (N).
    pub fn effort_mean(&self) -> f64 {
        self.effort_sum / self.effort_commands.max(1) as f64
    }
}

/// The summary of a run: the keys of `columba sim --json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    pub scenario: String,
    pub seed: u64,
    pub controller: String,
    pub dynamics: String,
    pub n_uavs: usize,
    pub arrived: bool,
    /// UAVs within R_arrive of the target at the end of the run.
    pub arrived_count: usize,
    pub arrival_time_s: Option<f64>,
    pub min_separation_m: f64,
    pub collisions: usize,
    pub min_clearance_m: f64,
    pub penetrations: u64,
    /// Arrived, no penetration and no pair closer than r_collision after the grace time.
    pub clean: bool,
    pub order_mean: f64,
    pub order_min: f64,
    pub hierarchical_share: f64,
    pub temp_target_activations: u64,
    /// Commands the safety rule replaced (docs/scale.md), over all UAVs and ticks.
    #[serde(default)]
    pub safety_overrides: u64,
    /// Control effort: mean |Σf| (N, the commanded force per UAV per tick, every controller).
    #[serde(default)]
    pub control_effort_mean: f64,
    pub mean_distance_m: f64,
    pub components_max: u32,
    pub components_final: u32,
    pub ticks: u64,
    pub sim_time_s: f64,
    pub wall_s: f64,
    pub trajectory_hash: String,
}

/// Number of connected components of an undirected graph given as adjacency lists.
pub fn components(n: usize, edges: impl Iterator<Item = (u32, u32)>, parent: &mut Vec<u32>) -> u32 {
    parent.clear();
    parent.extend(0..n as u32);
    fn find(p: &mut [u32], mut a: u32) -> u32 {
        while p[a as usize] != a {
            p[a as usize] = p[p[a as usize] as usize];
            a = p[a as usize];
        }
        a
    }
    let mut count = n as u32;
    for (a, b) in edges {
        let (ra, rb) = (find(parent, a), find(parent, b));
        if ra != rb {
            parent[ra.max(rb) as usize] = ra.min(rb);
            count -= 1;
        }
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn components_of_a_small_graph() {
        let mut p = vec![];
        assert_eq!(components(5, [(0, 1), (1, 2), (3, 4)].into_iter(), &mut p), 2);
        assert_eq!(components(3, std::iter::empty(), &mut p), 3);
    }
}
