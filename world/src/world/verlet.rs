//! Candidate lists for the neighbour search (Verlet lists): per UAV, every UAV within
//! R_comm + skin, rebuilt from the grid only when some UAV has moved more than half the skin
//! since the last build. Until then every pair within R_comm is on its list (each end moved at
//! most skin/2), so selecting from the list finds exactly what a grid query would: the lists
//! change the cost of a tick, never its result.
//!
//! A UAV's list is kept in the order of its last tick's distances, so it is nearly sorted at the
//! next tick and its sort is about one pass; a rebuild keeps that order and appends newcomers.
use super::grid::{CELLS_PER_RADIUS, Grid};
use crate::pool::Exec;
use std::ops::Range;

/// Skin of the lists as a fraction of R_comm. Larger: fewer rebuilds, longer lists. At 0.2 and
/// the paper's R_comm (250 m), UAVs at 28 m/s rebuild about every 9 ticks.
pub const SKIN_FRACTION: f64 = 0.2;
/// Slack on the displacement bound, so rounding in the distances can only rebuild early (m).
const SLACK: f64 = 1e-3;

#[derive(Debug, Default)]
pub struct Candidates {
    /// The grid the lists are built from.
    grid: Grid,
    /// Per UAV, the start of its list in `ids` (len n + 1).
    pub(super) start: Vec<u32>,
    pub(super) ids: Vec<u32>,
    /// Positions at the last build: the viewers' own and the seen ones.
    own_ref: Vec<[f64; 2]>,
    seen_ref: Vec<[f64; 2]>,
    /// The R_comm of the last build.
    r_comm: f64,
    /// Built by the last refresh with no lists before (in grid order, not nearly sorted).
    pub(super) fresh: bool,
    /// Scratch of the rebuild: the next lists, and each range's part of them.
    new_start: Vec<u32>,
    new_ids: Vec<u32>,
    parts: Vec<Part>,
    pub rebuilds: u64,
}

fn moved_beyond(now: &[[f64; 2]], then: &[[f64; 2]], d2: f64) -> bool {
    now.iter().zip(then).any(|(p, q)| {
        let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
        dx * dx + dy * dy > d2
    })
}

/// One range of UAVs' share of a rebuild, built on a thread of its own: their new lists one after
/// the other, with one UAV's grid query and membership marks as scratch.
#[derive(Debug, Default)]
struct Part {
    /// Each UAV's list start in `ids`.
    starts: Vec<u32>,
    ids: Vec<u32>,
    query: Vec<u32>,
    /// `mark[j] == i`: j is on UAV i's new list and not placed yet (`u32::MAX` between UAVs).
    mark: Vec<u32>,
}

impl Part {
    /// The new lists of the UAVs `range`, each in the order of its old list (`old`: starts and
    /// ids) for the UAVs still on it, then the newcomers.
    fn build(&mut self, grid: &Grid, own: &[[f64; 2]], range: Range<usize>, reach: f64, old: Option<(&[u32], &[u32])>) {
        self.starts.clear();
        self.ids.clear();
        if self.mark.len() != own.len() {
            self.mark.clear();
            self.mark.resize(own.len(), u32::MAX);
        }
        for i in range {
            self.starts.push(self.ids.len() as u32);
            self.query.clear();
            grid.for_each_within(own[i], reach, |j, _, _, _| {
                if j as usize != i {
                    self.query.push(j);
                }
            });
            for &j in &self.query {
                self.mark[j as usize] = i as u32;
            }
            if let Some((start, ids)) = old {
                for &j in &ids[start[i] as usize..start[i + 1] as usize] {
                    if self.mark[j as usize] == i as u32 {
                        self.ids.push(j);
                        self.mark[j as usize] = u32::MAX;
                    }
                }
            }
            for &j in &self.query {
                if self.mark[j as usize] == i as u32 {
                    self.ids.push(j);
                    self.mark[j as usize] = u32::MAX;
                }
            }
        }
    }
}

impl Candidates {
    /// Rebuilds the lists when they may miss a pair within `r_comm`: a viewer at `own[i]` and a
    /// UAV seen at `seen[j]` (the positions of this tick). The UAVs are cut into ranges at `cuts`
    /// (as `World::split`), built side by side by `exec`; the lists do not depend on the cuts.
    pub fn refresh(&mut self, own: &[[f64; 2]], seen: &[[f64; 2]], r_comm: f64, cuts: &[usize], exec: &mut dyn Exec) {
        let skin = SKIN_FRACTION * r_comm;
        let half = (0.5 * skin - SLACK).max(0.0);
        let stale = self.own_ref.len() != own.len()
            || self.r_comm != r_comm
            || moved_beyond(own, &self.own_ref, half * half)
            || moved_beyond(seen, &self.seen_ref, half * half);
        if !stale {
            self.fresh = false;
            return;
        }
        let reach = r_comm + skin;
        self.grid.rebuild(seen.iter().copied(), reach / CELLS_PER_RADIUS);
        // Each new list keeps the order of the old one (last tick's distances) for the UAVs still
        // on it and appends the newcomers, which come in from the outer edge: nearly sorted, so
        // no tick pays a full sort but the first.
        let keep_order = self.start.len() == own.len() + 1;
        self.fresh = !keep_order;
        let n = own.len();
        let bounds: Vec<usize> = std::iter::once(0).chain(cuts.iter().copied()).chain([n]).collect();
        while self.parts.len() < bounds.len() - 1 {
            self.parts.push(Part::default());
        }
        {
            let (grid, old) = (&self.grid, keep_order.then_some((&self.start[..], &self.ids[..])));
            let mut jobs: Vec<_> = self
                .parts
                .iter_mut()
                .zip(bounds.windows(2))
                .map(|(part, w)| {
                    let range = w[0]..w[1];
                    move || part.build(grid, own, range.clone(), reach, old)
                })
                .collect();
            let mut refs: Vec<&mut (dyn FnMut() + Send)> = jobs.iter_mut().map(|j| j as _).collect();
            exec.run(&mut refs);
        }
        self.new_start.clear();
        self.new_ids.clear();
        for part in &self.parts[..bounds.len() - 1] {
            let base = self.new_ids.len() as u32;
            self.new_start.extend(part.starts.iter().map(|&s| base + s));
            self.new_ids.extend_from_slice(&part.ids);
        }
        self.new_start.push(self.new_ids.len() as u32);
        std::mem::swap(&mut self.start, &mut self.new_start);
        std::mem::swap(&mut self.ids, &mut self.new_ids);
        self.own_ref.clear();
        self.own_ref.extend_from_slice(own);
        self.seen_ref.clear();
        self.seen_ref.extend_from_slice(seen);
        self.r_comm = r_comm;
        self.rebuilds += 1;
    }
}
