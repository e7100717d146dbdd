//! Obstacle geometry: vertical cylinders standing on the ground and axis-aligned boxes.
//! Distances to surfaces (3-D for the obstacle force, horizontal for temporary targets and
//! clearance), inside tests for penetrations, and segment queries.
use crate::math::{Vec2, Vec3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Obstacle {
    /// Centre (x, y), radius, height above the ground (z from 0 to `height`).
    Cylinder { center: Vec2, radius: f64, height: f64 },
    /// Axis-aligned box from `min` to `max`.
    Box { min: Vec3, max: Vec3 },
}

/// Distance from a point to an obstacle surface and the horizontal part of the unit
/// vector (X − obs)/ρ of docs/model.md Eq. 9.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceDistance {
    /// 3-D distance to the surface, 0 inside.
    pub rho: f64,
    /// Horizontal components of (X − obs)/ρ; inside, the outward normal of the nearest side.
    pub dir_h: Vec2,
}

impl Obstacle {
    /// 3-D distance to the surface and the direction of Eq. 9 (horizontal part).
    pub fn surface_distance(&self, p: Vec3) -> SurfaceDistance {
        match *self {
            Obstacle::Cylinder { center, radius, height } => {
                let q = Vec2::new(p.x - center.x, p.y - center.y);
                let dc = q.norm();
                let qhat = if dc > 1e-9 { q / dc } else { Vec2::new(1.0, 0.0) };
                let rho_h = dc - radius;
                if p.z > height {
                    let a = rho_h.max(0.0);
                    let dz = p.z - height;
                    let rho = (a * a + dz * dz).sqrt();
                    SurfaceDistance { rho, dir_h: if rho > 0.0 { qhat * (a / rho) } else { Vec2::zeros() } }
                } else {
                    SurfaceDistance { rho: rho_h.max(0.0), dir_h: qhat }
                }
            }
            Obstacle::Box { min, max } => {
                let c = Vec3::new(p.x.clamp(min.x, max.x), p.y.clamp(min.y, max.y), p.z.clamp(min.z, max.z));
                let d = p - c;
                let rho = d.norm();
                if rho > 0.0 {
                    SurfaceDistance { rho, dir_h: Vec2::new(d.x, d.y) / rho }
                } else {
                    SurfaceDistance { rho: 0.0, dir_h: box_inside_normal(min, max, Vec2::new(p.x, p.y)) }
                }
            }
        }
    }

    /// Signed horizontal distance from `p` to the footprint (negative inside).
    pub fn footprint_distance(&self, p: Vec2) -> f64 {
        match *self {
            Obstacle::Cylinder { center, radius, .. } => (p - center).norm() - radius,
            Obstacle::Box { min, max } => {
                let dx = (min.x - p.x).max(p.x - max.x);
                let dy = (min.y - p.y).max(p.y - max.y);
                if dx <= 0.0 && dy <= 0.0 { dx.max(dy) } else { (dx.max(0.0).powi(2) + dy.max(0.0).powi(2)).sqrt() }
            }
        }
    }

    /// Horizontal distance from the segment a→b to the footprint (0 if it crosses it).
    pub fn segment_footprint_distance(&self, a: Vec2, b: Vec2) -> f64 {
        match *self {
            Obstacle::Cylinder { center, radius, .. } => point_segment_distance(center, a, b) - radius,
            Obstacle::Box { .. } => {
                let (lo, hi) = self.footprint_rect();
                if segment_hits_rect(a, b, lo, hi) {
                    return 0.0;
                }
                let mut d = self.footprint_distance(a).min(self.footprint_distance(b));
                for c in rect_corners(lo, hi) {
                    d = d.min(point_segment_distance(c, a, b));
                }
                d
            }
        }
    }

    /// The point of the segment X → X + L·ĥ closest to the obstacle, as the parameter s ∈ [0, L]
    /// (docs/model.md §2, obstacle look-ahead).
    pub fn closest_on_ray(&self, x: Vec2, h: Vec2, len: f64) -> f64 {
        match *self {
            Obstacle::Cylinder { center, .. } => (center - x).dot(&h).clamp(0.0, len),
            Obstacle::Box { .. } => {
                let (lo, hi) = self.footprint_rect();
                if let Some(s) = ray_rect_entry(x, h, len, lo, hi) {
                    return s;
                }
                let mut best = (self.footprint_distance(x), 0.0);
                let end = self.footprint_distance(x + h * len);
                if end < best.0 {
                    best = (end, len);
                }
                for c in rect_corners(lo, hi) {
                    let s = (c - x).dot(&h).clamp(0.0, len);
                    let d = self.footprint_distance(x + h * s);
                    if d < best.0 {
                        best = (d, s);
                    }
                }
                best.1
            }
        }
    }

    /// How far the ray X + s·ĥ (s ≥ 0, ĥ a unit vector) runs before it comes within `margin` of
    /// the footprint: 0 if X already is that close, `len` if it never does before `len`. A box's
    /// footprint is grown by `margin` to a rectangle (its corners square, so the answer is at
    /// most the exact one).
    pub fn ray_clear_length(&self, x: Vec2, h: Vec2, margin: f64, len: f64) -> f64 {
        match *self {
            Obstacle::Cylinder { center, radius, .. } => {
                let q = x - center;
                let rho = radius + margin;
                let c = q.norm_squared() - rho * rho;
                if c <= 0.0 {
                    return 0.0;
                }
                let b = q.dot(&h);
                let disc = b * b - c;
                if b >= 0.0 || disc <= 0.0 {
                    return len;
                }
                (-b - disc.sqrt()).min(len)
            }
            Obstacle::Box { .. } => {
                let (lo, hi) = self.footprint_rect();
                let m = Vec2::new(margin, margin);
                ray_rect_entry(x, h, len, lo - m, hi + m).unwrap_or(len)
            }
        }
    }

    /// The horizontal point of the obstacle a look-ahead normal starts from: a cylinder's
    /// axis, a box's nearest point to `q`.
    pub fn anchor_h(&self, q: Vec2) -> Vec2 {
        match *self {
            Obstacle::Cylinder { center, .. } => center,
            Obstacle::Box { min, max } => Vec2::new(q.x.clamp(min.x, max.x), q.y.clamp(min.y, max.y)),
        }
    }

    /// Centre of the footprint.
    pub fn center_h(&self) -> Vec2 {
        match *self {
            Obstacle::Cylinder { center, .. } => center,
            Obstacle::Box { min, max } => Vec2::new(0.5 * (min.x + max.x), 0.5 * (min.y + max.y)),
        }
    }

    /// Half-width of the footprint along the unit vector `n` (a cylinder's radius).
    pub fn half_width(&self, n: Vec2) -> f64 {
        match *self {
            Obstacle::Cylinder { radius, .. } => radius,
            Obstacle::Box { min, max } => 0.5 * ((max.x - min.x) * n.x.abs() + (max.y - min.y) * n.y.abs()),
        }
    }

    /// The r_o of docs/model.md §4 (Blocked): a cylinder's radius, 0 for a box.
    pub fn blocking_radius(&self) -> f64 {
        match *self {
            Obstacle::Cylinder { radius, .. } => radius,
            Obstacle::Box { .. } => 0.0,
        }
    }

    /// Strictly inside the solid (a penetration).
    pub fn contains(&self, p: Vec3) -> bool {
        match *self {
            Obstacle::Cylinder { center, radius, height } => {
                p.z > 0.0 && p.z < height && (p.x - center.x).powi(2) + (p.y - center.y).powi(2) < radius * radius
            }
            Obstacle::Box { min, max } => {
                p.x > min.x && p.x < max.x && p.y > min.y && p.y < max.y && p.z > min.z && p.z < max.z
            }
        }
    }

    /// Top of the obstacle.
    pub fn top(&self) -> f64 {
        match *self {
            Obstacle::Cylinder { height, .. } => height,
            Obstacle::Box { max, .. } => max.z,
        }
    }

    /// Horizontal bounding rectangle (min, max).
    pub fn footprint_rect(&self) -> (Vec2, Vec2) {
        match *self {
            Obstacle::Cylinder { center, radius, .. } => {
                (center - Vec2::new(radius, radius), center + Vec2::new(radius, radius))
            }
            Obstacle::Box { min, max } => (Vec2::new(min.x, min.y), Vec2::new(max.x, max.y)),
        }
    }
}

fn box_inside_normal(min: Vec3, max: Vec3, p: Vec2) -> Vec2 {
    let faces = [
        (p.x - min.x, Vec2::new(-1.0, 0.0)),
        (max.x - p.x, Vec2::new(1.0, 0.0)),
        (p.y - min.y, Vec2::new(0.0, -1.0)),
        (max.y - p.y, Vec2::new(0.0, 1.0)),
    ];
    let mut best = faces[0];
    for f in &faces[1..] {
        if f.0 < best.0 {
            best = *f;
        }
    }
    best.1
}

fn rect_corners(lo: Vec2, hi: Vec2) -> [Vec2; 4] {
    [lo, Vec2::new(hi.x, lo.y), hi, Vec2::new(lo.x, hi.y)]
}

/// Distance from point `c` to the segment a→b.
pub fn point_segment_distance(c: Vec2, a: Vec2, b: Vec2) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared().max(1e-12);
    let t = ((c - a).dot(&ab) / l2).clamp(0.0, 1.0);
    (a + ab * t - c).norm()
}

/// Slab test: the first parameter s ∈ [0, len] where x + s·h is inside the rectangle.
fn ray_rect_entry(x: Vec2, h: Vec2, len: f64, lo: Vec2, hi: Vec2) -> Option<f64> {
    let mut t0: f64 = 0.0;
    let mut t1: f64 = len;
    for k in 0..2 {
        let (o, d, a, b) = (x[k], h[k], lo[k], hi[k]);
        if d.abs() < 1e-12 {
            if o < a || o > b {
                return None;
            }
        } else {
            let (mut ta, mut tb) = ((a - o) / d, (b - o) / d);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return None;
            }
        }
    }
    Some(t0)
}

fn segment_hits_rect(a: Vec2, b: Vec2, lo: Vec2, hi: Vec2) -> bool {
    let d = b - a;
    let len = d.norm();
    if len < 1e-12 {
        return a.x >= lo.x && a.x <= hi.x && a.y >= lo.y && a.y <= hi.y;
    }
    ray_rect_entry(a, d / len, len, lo, hi).is_some()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cyl() -> Obstacle {
        Obstacle::Cylinder { center: Vec2::new(10.0, 0.0), radius: 5.0, height: 100.0 }
    }

    #[test]
    fn cylinder_distance_beside_and_above() {
        let s = cyl().surface_distance(Vec3::new(0.0, 0.0, 50.0));
        assert!((s.rho - 5.0).abs() < 1e-12);
        assert!((s.dir_h - Vec2::new(-1.0, 0.0)).norm() < 1e-12);
        // Above the top, 3 m out and 4 m up: ρ = 5, horizontal part of the unit vector = 3/5.
        let s = cyl().surface_distance(Vec3::new(18.0, 0.0, 104.0));
        assert!((s.rho - 5.0).abs() < 1e-12);
        assert!((s.dir_h - Vec2::new(0.6, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn box_distance_and_inside_normal() {
        let b = Obstacle::Box { min: Vec3::new(0.0, 0.0, 0.0), max: Vec3::new(10.0, 20.0, 50.0) };
        let s = b.surface_distance(Vec3::new(13.0, 24.0, 10.0));
        assert!((s.rho - 5.0).abs() < 1e-12);
        assert!((s.dir_h - Vec2::new(0.6, 0.8)).norm() < 1e-12);
        let s = b.surface_distance(Vec3::new(9.0, 10.0, 10.0));
        assert_eq!(s.rho, 0.0);
        assert_eq!(s.dir_h, Vec2::new(1.0, 0.0));
        assert!(b.contains(Vec3::new(9.0, 10.0, 10.0)));
        assert!(!b.contains(Vec3::new(9.0, 10.0, 60.0)));
        assert!((b.footprint_distance(Vec2::new(5.0, 19.0)) + 1.0).abs() < 1e-12);
    }

    #[test]
    fn segment_queries() {
        let c = cyl();
        assert!((c.segment_footprint_distance(Vec2::new(0.0, 7.0), Vec2::new(20.0, 7.0)) - 2.0).abs() < 1e-12);
        let b = Obstacle::Box { min: Vec3::new(0.0, 0.0, 0.0), max: Vec3::new(10.0, 10.0, 50.0) };
        assert_eq!(b.segment_footprint_distance(Vec2::new(-5.0, 5.0), Vec2::new(15.0, 5.0)), 0.0);
        assert!((b.segment_footprint_distance(Vec2::new(-5.0, 13.0), Vec2::new(15.0, 13.0)) - 3.0).abs() < 1e-12);
        // Diagonal segment moving away from the corner (10, 0): the closest point is its start.
        let d = b.segment_footprint_distance(Vec2::new(12.0, -2.0), Vec2::new(20.0, 6.0));
        assert!((d - 8.0_f64.sqrt()).abs() < 1e-9, "{d}");
    }

    #[test]
    fn clear_length_of_a_ray() {
        // Cylinder at (10, 0), r = 5, margin 2: the ray along x enters the grown circle at 3.
        let c = cyl();
        let x = Vec2::new(1.0, 0.0);
        assert!((c.ray_clear_length(Vec2::zeros(), x, 2.0, 50.0) - 3.0).abs() < 1e-12);
        // Passing 6 m beside the axis: clear with margin 0.5, not with margin 2.
        assert_eq!(c.ray_clear_length(Vec2::new(0.0, 6.0), x, 0.5, 50.0), 50.0);
        let s = c.ray_clear_length(Vec2::new(0.0, 6.0), x, 2.0, 50.0);
        assert!((s - (10.0 - (49.0f64 - 36.0).sqrt())).abs() < 1e-12, "{s}");
        // Moving away, and starting within the margin.
        assert_eq!(c.ray_clear_length(Vec2::zeros(), -x, 2.0, 50.0), 50.0);
        assert_eq!(c.ray_clear_length(Vec2::new(4.0, 0.0), x, 2.0, 50.0), 0.0);
        // A box grown by the margin; capped at the length.
        let b = Obstacle::Box { min: Vec3::new(20.0, -5.0, 0.0), max: Vec3::new(30.0, 5.0, 50.0) };
        assert!((b.ray_clear_length(Vec2::zeros(), x, 3.0, 50.0) - 17.0).abs() < 1e-12);
        assert_eq!(b.ray_clear_length(Vec2::zeros(), x, 3.0, 10.0), 10.0);
        assert_eq!(b.ray_clear_length(Vec2::new(0.0, 9.0), x, 3.0, 50.0), 50.0);
    }

    #[test]
    fn closest_point_on_ray() {
        let c = cyl();
        let s = c.closest_on_ray(Vec2::new(0.0, 3.0), Vec2::new(1.0, 0.0), 50.0);
        assert!((s - 10.0).abs() < 1e-12);
        let b = Obstacle::Box { min: Vec3::new(20.0, -5.0, 0.0), max: Vec3::new(30.0, 5.0, 50.0) };
        assert!((b.closest_on_ray(Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), 50.0) - 20.0).abs() < 1e-12);
        let s = b.closest_on_ray(Vec2::new(0.0, 8.0), Vec2::new(1.0, 0.0), 50.0);
        let d = b.footprint_distance(Vec2::new(s, 8.0));
        assert!((d - 3.0).abs() < 1e-12);
    }
}
