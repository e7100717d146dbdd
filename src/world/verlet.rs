//! Candidate lists for the neighbour search (Verlet lists): per UAV, every UAV within
//! R_comm + skin, rebuilt from the grid only when some UAV has moved more than half the skin
//! since the last build. Until then every pair within R_comm is on its list (each end moved at
//! most skin/2), so selecting from the list finds exactly what a grid query would: the lists
//! change the cost of a tick, never its result.
//!
//! A UAV's list is kept in the order of its last tick's distances, so it is nearly sorted at the
//! next tick and its sort is about one pass.
use super::grid::{CELLS_PER_RADIUS, Grid};

/// Skin of the lists as a fraction of R_comm. Larger: fewer rebuilds, longer lists. At 0.2 and
/// the paper's R_comm (250 m), UAVs at 28 m/s rebuild about every 9 ticks.
pub const SKIN_FRACTION: f64 = 0.2;
/// Slack on the displacement bound, so rounding in the distances can only rebuild early (m).
const SLACK: f64 = 1e-3;

#[derive(Debug, Default)]
pub struct Candidates {
    /// Per UAV, the start of its list in `ids` (len n + 1).
    start: Vec<u32>,
    ids: Vec<u32>,
    /// Positions at the last build: the viewers' own and the seen ones.
    own_ref: Vec<[f64; 2]>,
    seen_ref: Vec<[f64; 2]>,
    /// The R_comm of the last build.
    r_comm: f64,
    /// Rebuilt by the last refresh (the lists are in grid order, not nearly sorted).
    fresh: bool,
    pub rebuilds: u64,
}

fn moved_beyond(now: &[[f64; 2]], then: &[[f64; 2]], d2: f64) -> bool {
    now.iter().zip(then).any(|(p, q)| {
        let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
        dx * dx + dy * dy > d2
    })
}

impl Candidates {
    /// Rebuilds the lists when they may miss a pair within `r_comm`: a viewer at `own[i]` and a
    /// UAV seen at `seen[j]` (the positions of this tick).
    pub fn refresh(&mut self, own: &[[f64; 2]], seen: &[[f64; 2]], r_comm: f64, grid: &mut Grid) {
        let skin = SKIN_FRACTION * r_comm;
        let half = (0.5 * skin - SLACK).max(0.0);
        let stale = self.own_ref.len() != own.len()
            || self.r_comm != r_comm
            || moved_beyond(own, &self.own_ref, half * half)
            || moved_beyond(seen, &self.seen_ref, half * half);
        self.fresh = stale;
        if !stale {
            return;
        }
        let reach = r_comm + skin;
        grid.rebuild(seen.iter().copied(), reach / CELLS_PER_RADIUS);
        self.start.clear();
        self.ids.clear();
        for (i, &p) in own.iter().enumerate() {
            self.start.push(self.ids.len() as u32);
            grid.for_each_within(p, reach, |j, _, _, _| {
                if j as usize != i {
                    self.ids.push(j);
                }
            });
        }
        self.start.push(self.ids.len() as u32);
        self.own_ref.clear();
        self.own_ref.extend_from_slice(own);
        self.seen_ref.clear();
        self.seen_ref.extend_from_slice(seen);
        self.r_comm = r_comm;
        self.rebuilds += 1;
    }

    /// Whether the last refresh rebuilt the lists.
    pub fn fresh(&self) -> bool {
        self.fresh
    }

    /// UAV `i`'s list, for the caller to keep in its order of this tick.
    pub fn list_mut(&mut self, i: usize) -> &mut [u32] {
        &mut self.ids[self.start[i] as usize..self.start[i + 1] as usize]
    }
}
