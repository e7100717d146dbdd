//! A uniform grid over horizontal positions, rebuilt without allocating, so finding each UAV's
//! neighbours costs O(k) instead of O(N) (it builds the candidate lists of `verlet.rs`).
//!
//! Cells are a fraction of the query radius and a query visits, row by row, only the run of
//! cells that can meet the disc, so it reads little more than the disc's own points. The
//! points of a row run are contiguous (cell order), stored as structure of arrays.

/// Cells per query radius: a query scans about the disc plus a band of one cell around it.
pub const CELLS_PER_RADIUS: f64 = 4.0;

#[derive(Debug, Default, Clone)]
pub struct Grid {
    cell: f64,
    inv_cell: f64,
    x0: f64,
    y0: f64,
    nx: i64,
    ny: i64,
    /// Start of each cell's run in `items` (len nx·ny + 1).
    start: Vec<u32>,
    items: Vec<u32>,
    /// Positions in `items` order, so a query reads memory sequentially.
    px: Vec<f64>,
    py: Vec<f64>,
    cell_of: Vec<u32>,
    fill: Vec<u32>,
}

impl Grid {
    /// Rebuilds the grid over `pts` with square cells of side `cell`.
    pub fn rebuild(&mut self, pts: impl ExactSizeIterator<Item = [f64; 2]> + Clone, cell: f64) {
        let n = pts.len();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in pts.clone() {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
        if n == 0 {
            (x0, y0, x1, y1) = (0.0, 0.0, 0.0, 0.0);
        }
        self.cell = cell;
        self.x0 = x0;
        self.y0 = y0;
        // Cap the number of cells so a far outlier cannot blow the grid up.
        let span = ((x1 - x0).max(y1 - y0) / cell).ceil() as i64 + 1;
        let cap = (4 * n as i64 + 16).max(64);
        if span * span > cap * cap {
            self.cell = (x1 - x0).max(y1 - y0).max(1.0) / (cap as f64 - 1.0);
        }
        self.inv_cell = 1.0 / self.cell;
        self.nx = ((x1 - x0) * self.inv_cell) as i64 + 1;
        self.ny = ((y1 - y0) * self.inv_cell) as i64 + 1;
        let cells = (self.nx * self.ny) as usize;
        self.start.clear();
        self.start.resize(cells + 1, 0);
        self.cell_of.clear();
        for p in pts.clone() {
            let c = self.cell_index(p);
            self.cell_of.push(c as u32);
            self.start[c + 1] += 1;
        }
        for c in 0..cells {
            self.start[c + 1] += self.start[c];
        }
        self.items.clear();
        self.items.resize(n, 0);
        self.px.clear();
        self.px.resize(n, 0.0);
        self.py.clear();
        self.py.resize(n, 0.0);
        self.fill.clear();
        self.fill.extend_from_slice(&self.start[..cells]);
        for (i, (&c, p)) in self.cell_of.iter().zip(pts).enumerate() {
            let slot = self.fill[c as usize] as usize;
            self.items[slot] = i as u32;
            self.px[slot] = p[0];
            self.py[slot] = p[1];
            self.fill[c as usize] += 1;
        }
    }

    /// The clamped cell coordinate of `v` (truncation is the floor for t ≥ 0; t < 0 clamps to 0).
    #[inline]
    fn coord(&self, v: f64, v0: f64, n: i64) -> i64 {
        let t = (v - v0) * self.inv_cell;
        if t < 0.0 { 0 } else { (t as i64).min(n - 1) }
    }

    fn cell_index(&self, p: [f64; 2]) -> usize {
        (self.coord(p[1], self.y0, self.ny) * self.nx + self.coord(p[0], self.x0, self.nx)) as usize
    }

    /// Calls `f(index, dx, dy, d²)` for every point within `radius` of `p` (strictly), with
    /// (dx, dy) = point − p.
    pub fn for_each_within(&self, p: [f64; 2], radius: f64, mut f: impl FnMut(u32, f64, f64, f64)) {
        let r2 = radius * radius;
        self.for_each_run_within(p, radius, |items, xs, ys| {
            for k in 0..items.len() {
                let (dx, dy) = (xs[k] - p[0], ys[k] - p[1]);
                let d2 = dx * dx + dy * dy;
                if d2 < r2 {
                    f(items[k], dx, dy, d2);
                }
            }
        });
    }

    /// Calls `f(indices, xs, ys)` with runs of points that together hold every point
    /// within `radius` of `p` (and some farther ones): one run per grid row that meets the disc,
    /// clipped to the cells of that row that can meet it.
    #[inline]
    fn for_each_run_within(&self, p: [f64; 2], radius: f64, mut f: impl FnMut(&[u32], &[f64], &[f64])) {
        if self.nx == 0 {
            return;
        }
        // A little slack so rounding in the cell bounds can only widen the runs.
        let slack = 1e-6 * (self.cell + radius) + 1e-9;
        let rs = radius + slack;
        let r2 = rs * rs;
        let ya = self.coord(p[1] - rs, self.y0, self.ny);
        let yb = self.coord(p[1] + rs, self.y0, self.ny);
        for y in ya..=yb {
            // Vertical gap from p to the row's band (edge rows are open to the outside).
            let lo = if y == 0 { f64::NEG_INFINITY } else { self.y0 + y as f64 * self.cell - slack };
            let hi = if y == self.ny - 1 { f64::INFINITY } else { self.y0 + (y + 1) as f64 * self.cell + slack };
            let gap = (lo - p[1]).max(p[1] - hi).max(0.0);
            let rest = r2 - gap * gap;
            if rest < 0.0 {
                continue;
            }
            let half = rest.sqrt() + slack;
            let xa = self.coord(p[0] - half, self.x0, self.nx);
            let xb = self.coord(p[0] + half, self.x0, self.nx);
            let row = y * self.nx;
            let a = self.start[(row + xa) as usize] as usize;
            let b = self.start[(row + xb + 1) as usize] as usize;
            if a < b {
                f(&self.items[a..b], &self.px[a..b], &self.py[a..b]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts() -> Vec<[f64; 2]> {
        (0..500).map(|k| [((k * 7919) % 1000) as f64 * 3.1, ((k * 104729) % 997) as f64 * 2.7]).collect()
    }

    #[test]
    fn finds_every_point_within_the_radius() {
        let pts = pts();
        let mut g = Grid::default();
        g.rebuild(pts.iter().copied(), 250.0);
        for q in [[0.0, 0.0], [1500.0, 1300.0], [3100.0, 2700.0], [-400.0, 800.0]] {
            let mut found = vec![];
            g.for_each_within(q, 250.0, |i, _, _, _| found.push(i));
            for (i, p) in pts.iter().enumerate() {
                let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
                if d < 250.0 {
                    assert!(found.contains(&(i as u32)), "missed {i} at {d}");
                }
            }
        }
    }

    #[test]
    fn small_cells_find_exactly_the_disc() {
        let pts = pts();
        for cell in [250.0 / CELLS_PER_RADIUS, 17.0, 1000.0] {
            let mut g = Grid::default();
            g.rebuild(pts.iter().copied(), cell);
            for q in [[0.0, 0.0], [1500.0, 1300.0], [3100.0, 2700.0], [-400.0, 800.0], [62.5, 125.0]] {
                let mut found = vec![];
                g.for_each_within(q, 250.0, |i, _, _, _| found.push(i));
                found.sort();
                let want: Vec<u32> = (0..pts.len() as u32)
                    .filter(|&i| {
                        let p = pts[i as usize];
                        (p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) < 250.0 * 250.0
                    })
                    .collect();
                assert_eq!(found, want, "cell {cell} at {q:?}");
            }
        }
    }
}
