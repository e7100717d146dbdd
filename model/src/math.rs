//! The vector library in one place, so it can change here.
pub type Vec2 = nalgebra::Vector2<f64>;
pub type Vec3 = nalgebra::Vector3<f64>;

/// Wraps an angle to [−π, π).
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    if (-PI..PI).contains(&a) { a } else { (a + PI).rem_euclid(2.0 * PI) - PI }
}

#[inline]
pub fn v2(a: [f64; 2]) -> Vec2 {
    Vec2::new(a[0], a[1])
}

#[inline]
pub fn v3(a: [f64; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

#[inline]
pub fn horizontal(a: [f64; 3]) -> Vec2 {
    Vec2::new(a[0], a[1])
}

/// The horizontal unit vector of heading ψ, (cos ψ, sin ψ) (from [`crate::trig::sin_cos`]).
#[inline]
pub fn heading_unit(psi: f64) -> Vec2 {
    let (s, c) = crate::trig::sin_cos(psi);
    Vec2::new(c, s)
}

/// The left normal of a horizontal vector (turned +90°).
#[inline]
pub fn left_normal(a: Vec2) -> Vec2 {
    Vec2::new(-a.y, a.x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_maps_into_half_open_range() {
        assert!((wrap_angle(PI + 0.1) - (-PI + 0.1)).abs() < 1e-12);
        assert!((wrap_angle(-PI - 0.1) - (PI - 0.1)).abs() < 1e-12);
        assert_eq!(wrap_angle(PI), -PI);
        assert!((wrap_angle(7.0 * PI + 0.25) - (-PI + 0.25)).abs() < 1e-9);
        assert_eq!(wrap_angle(0.3), 0.3);
    }
}
