//! A uniform grid over horizontal positions, rebuilt every tick without allocating, so finding
//! each UAV's neighbours costs O(k) instead of O(N).

#[derive(Debug, Default, Clone)]
pub struct Grid {
    cell: f64,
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
        self.nx = ((x1 - x0) / self.cell).floor() as i64 + 1;
        self.ny = ((y1 - y0) / self.cell).floor() as i64 + 1;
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

    fn coords(&self, p: [f64; 2]) -> (i64, i64) {
        let cx = ((p[0] - self.x0) / self.cell).floor() as i64;
        let cy = ((p[1] - self.y0) / self.cell).floor() as i64;
        (cx, cy)
    }

    fn cell_index(&self, p: [f64; 2]) -> usize {
        let (cx, cy) = self.coords(p);
        (cy.clamp(0, self.ny - 1) * self.nx + cx.clamp(0, self.nx - 1)) as usize
    }

    /// Calls `f(index, dx, dy, d²)` for every point within `radius` of `p` (strictly), with
    /// (dx, dy) = point − p.
    pub fn for_each_within(&self, p: [f64; 2], radius: f64, mut f: impl FnMut(u32, f64, f64, f64)) {
        let r2 = radius * radius;
        self.for_each_run(p, radius, |items, xs, ys| {
            for k in 0..items.len() {
                let (dx, dy) = (xs[k] - p[0], ys[k] - p[1]);
                let d2 = dx * dx + dy * dy;
                if d2 < r2 {
                    f(items[k], dx, dy, d2);
                }
            }
        });
    }

    /// Calls `f` with every point index in the cells within `radius` of `p` (a superset of the
    /// points within `radius`).
    pub fn for_each_near(&self, p: [f64; 2], radius: f64, mut f: impl FnMut(u32)) {
        self.for_each_run(p, radius, |items, _, _| items.iter().for_each(|&i| f(i)));
    }

    fn for_each_run(&self, p: [f64; 2], radius: f64, mut f: impl FnMut(&[u32], &[f64], &[f64])) {
        if self.nx == 0 {
            return;
        }
        let r = (radius / self.cell).ceil() as i64;
        let (cx, cy) = self.coords(p);
        let (xa, xb) = ((cx - r).max(0), (cx + r).min(self.nx - 1));
        let (ya, yb) = ((cy - r).max(0), (cy + r).min(self.ny - 1));
        for y in ya..=yb {
            let row = y * self.nx;
            if xa > xb {
                continue;
            }
            let a = self.start[(row + xa) as usize] as usize;
            let b = self.start[(row + xb + 1) as usize] as usize;
            f(&self.items[a..b], &self.px[a..b], &self.py[a..b]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_every_point_within_the_radius() {
        let pts: Vec<[f64; 2]> =
            (0..500).map(|k| [((k * 7919) % 1000) as f64 * 3.1, ((k * 104729) % 997) as f64 * 2.7]).collect();
        let mut g = Grid::default();
        g.rebuild(pts.iter().copied(), 250.0);
        for q in [[0.0, 0.0], [1500.0, 1300.0], [3100.0, 2700.0], [-400.0, 800.0]] {
            let mut found = vec![];
            g.for_each_near(q, 250.0, |i| found.push(i));
            for (i, p) in pts.iter().enumerate() {
                let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
                if d < 250.0 {
                    assert!(found.contains(&(i as u32)), "missed {i} at {d}");
                }
            }
        }
    }
}
