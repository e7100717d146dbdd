//! Sine, cosine and arc tangent built from IEEE 754's basic operations only (+, −, ×, ÷, which
//! every conforming machine rounds the same way), in a fixed order and without fused
//! multiply-adds (Rust never fuses on its own). So a trajectory is the same bits on every machine.
//! The platform's libm does not give that: glibc chooses FMA builds of `sin`, `cos` and `atan2`
//! at run time, and `columba sim` on `paper` gave another `trajectory_hash` with them switched
//! off (`GLIBC_TUNABLES=glibc.cpu.hwcaps=-FMA,-AVX2`); other libms (musl, macOS) differ more.
//!
//! Accuracy, measured by the tests against glibc's libm: sin, cos and atan2 within 2 ulps of it,
//! sin and cos up to |x| = 2^20·π/2. On the tests' samples of the model's range (|x| ≤ 4π), 82%
//! of sin and 81% of cos values have libm's bits, the rest but 0.03% are 1 ulp off; atan2: 92%
//! the same, 8% 1 ulp (`cargo test --release -p columba-core trig -- --nocapture` prints the
//! counts). Beyond 2^20·π/2 the argument is first reduced by an exact `% 2π` (2π rounded to f64),
//! which stays deterministic but loses accuracy as |x| grows.
use std::f64::consts::{FRAC_2_PI, FRAC_PI_2, FRAC_PI_4, PI, TAU};

/// π/2 in three parts: the first two have 33 significant bits, so k·part is exact for
/// |k| < 2^20 (Cody–Waite reduction); the third is the rest, rounded.
const PIO2_1: f64 = 1.570_796_326_734_125_6;
const PIO2_2: f64 = 6.077_100_506_303_966e-11;
const PIO2_3: f64 = 2.022_266_248_795_950_6e-21;
/// Where k·PIO2_1 stops being exact.
const REDUCE_MAX: f64 = 1_048_576.0 * FRAC_PI_2;
/// 1.5·2^52: (x + ROUND) − ROUND is x rounded to the nearest integer (ties to even), |x| < 2^51.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// 1/n!, exact n! (n ≤ 18 fits f64's 53 bits) and one correctly rounded division.
const fn inv_factorial(n: u32) -> f64 {
    let mut f = 1.0;
    let mut k = 2;
    while k <= n {
        f *= k as f64;
        k += 1;
    }
    1.0 / f
}

// Taylor coefficients. On |r| ≤ π/4 the first omitted term is below 3·10⁻¹⁸ (cos, r¹⁸/18!) and
// 10⁻¹⁹ (sin, r¹⁹/19!) of the result: far below half an ulp.
const S: [f64; 8] = [
    -inv_factorial(3),
    inv_factorial(5),
    -inv_factorial(7),
    inv_factorial(9),
    -inv_factorial(11),
    inv_factorial(13),
    -inv_factorial(15),
    inv_factorial(17),
];
const C: [f64; 7] = [
    inv_factorial(4),
    -inv_factorial(6),
    inv_factorial(8),
    -inv_factorial(10),
    inv_factorial(12),
    -inv_factorial(14),
    inv_factorial(16),
];

/// (sin x, cos x).
///
/// For |x| ≤ π (the model's wrapped angles) from a table: x = t_i + r with t_i the f64 nearest
/// i·π/128 (the multiples of π/2 among them are exactly FRAC_PI_2, PI, …, so the results keep
/// their relative accuracy next to the zeros) and r = x − t_i exact (Sterbenz), |r| ≤ π/256;
/// then sin x = S_i + (S_i·(cos r − 1) + C_i·sin r) and cos x = C_i + (C_i·(cos r − 1) − S_i·sin r)
/// with short Taylor series in r. That is a short chain of operations, which matters more than
/// their count in the dynamics' substeps. Elsewhere: Cody–Waite reduction by π/2 and Taylor
/// series on [−π/4, π/4] ([`sin_cos_wide`]), which also builds the table.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x == 0.0 || x.is_nan() || x.abs() > TABLE_REACH {
        // (±0 goes there too: the sum below would lose the sign of −0.)
        return sin_cos_wide(x);
    }
    let i = (x * INV_STEP + ROUND) - ROUND;
    let [t, s0, c0] = TABLE[(i as i64 + TABLE_HALF as i64) as usize];
    let r = x - t;
    let z = r * r;
    // On |r| ≤ π/256 the first omitted terms (r⁹/9!, r⁸/8!) are below 10⁻¹⁹.
    let sr = r + (r * z) * (-inv_factorial(3) + z * (inv_factorial(5) - z * inv_factorial(7)));
    let cm1 = z * (-0.5 + z * (inv_factorial(4) - z * inv_factorial(6)));
    (s0 + (s0 * cm1 + c0 * sr), c0 + (c0 * cm1 - s0 * sr))
}

/// π/128 (PI/128 is exact: a power of two) and its inverse.
const STEP: f64 = PI / 128.0;
const INV_STEP: f64 = 128.0 / PI;
const TABLE_HALF: usize = 128;
/// Where the table ends: past it, i would leave [−128, 128].
const TABLE_REACH: f64 = 128.25 * STEP;
/// (t_i, sin t_i, cos t_i) with t_i = i·STEP rounded, i = −128..=128, built at compile time by
/// [`sin_cos_wide`].
const TABLE: [[f64; 3]; 2 * TABLE_HALF + 1] = {
    let mut t = [[0.0; 3]; 2 * TABLE_HALF + 1];
    let mut k = 0;
    while k < t.len() {
        let x = (k as f64 - TABLE_HALF as f64) * STEP;
        let (s, c) = sin_cos_wide(x);
        t[k] = [x, s, c];
        k += 1;
    }
    t
};

/// (sin x, cos x) for any x: Cody–Waite reduction to r ∈ [−π/4, π/4] and a quadrant, then
/// Taylor series.
const fn sin_cos_wide(x: f64) -> (f64, f64) {
    if x == 0.0 {
        // (±0: the sum below would lose the sign of −0.)
        return (x, 1.0);
    }
    // (NaN and ±∞ fall through to NaN: their k is NaN.)
    let x = if x.abs() <= REDUCE_MAX { x } else { x % TAU };
    let k = (x * FRAC_2_PI + ROUND) - ROUND;
    let r = ((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_3;
    let (s, c) = kernels(r);
    match (k as i64) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// sin r and cos r for |r| ≤ π/4 (a little beyond is as accurate).
const fn kernels(r: f64) -> (f64, f64) {
    let z = r * r;
    let ps = S[0] + z * (S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * (S[5] + z * (S[6] + z * S[7]))))));
    let s = r + (r * z) * ps;
    let pc = C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * (C[5] + z * C[6])))));
    // cos r = 1 − z/2 + z²·pc, with the rounding error of w = 1 − z/2 added back ((1 − w) is
    // exact: w ∈ [0.69, 1]).
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let c = w + (((1.0 - w) - hz) + (z * z) * pc);
    (s, c)
}

/// The four bases of the octant-reduced arc tangent for c = k/8, k = 0..8, in two parts (value
/// rounded, and the rest): atan c, π/2 − atan c, π/2 + atan c, π − atan c.
const BASE_HI: [[f64; 9]; 4] = [
    [
        0.0,
        0.124_354_994_546_761_44,
        0.244_978_663_126_864_14,
        0.358_770_670_270_572_25,
        0.463_647_609_000_806_1,
        0.558_599_315_343_562_4,
        0.643_501_108_793_284_4,
        0.718_829_999_621_624_5,
        FRAC_PI_4,
    ],
    [
        FRAC_PI_2,
        1.446_441_332_248_135,
        1.325_817_663_668_032_6,
        1.212_025_656_524_324_4,
        1.107_148_717_794_090_4,
        1.012_197_011_451_334_1,
        0.927_295_218_001_612_2,
        0.851_966_327_173_272_1,
        FRAC_PI_4,
    ],
    [
        FRAC_PI_2,
        1.695_151_321_341_658,
        1.815_774_989_921_760_8,
        1.929_566_997_065_468_7,
        2.034_443_935_795_702_7,
        2.129_395_642_138_459,
        2.214_297_435_588_181,
        2.289_626_326_416_521,
        2.356_194_490_192_345,
    ],
    [
        PI,
        3.017_237_659_043_032,
        2.896_613_990_462_929,
        2.782_821_983_319_221,
        2.677_945_044_588_987,
        2.582_993_338_246_230_7,
        2.498_091_544_796_509,
        2.422_762_653_968_168_6,
        2.356_194_490_192_345,
    ],
];
const BASE_LO: [[f64; 9]; 4] = [
    [
        0.0,
        -3.125_324_142_453_938_3e-18,
        1.069_875_561_873_445_1e-17,
        -2.462_381_558_263_863_5e-17,
        2.269_877_745_296_168_7e-17,
        -5.455_630_548_591_626_4e-18,
        1.583_478_505_144_428_6e-17,
        -2.147_838_844_445_698_3e-17,
        3.061_616_997_868_383e-17,
    ],
    [
        6.123_233_995_736_766e-17,
        9.211_323_971_545_052e-17,
        -8.824_429_373_951_136e-17,
        3.034_500_430_874_847e-17,
        9.404_471_373_566_38e-17,
        6.668_797_050_595_929e-17,
        4.539_755_490_592_337_4e-17,
        -2.831_157_406_069_101e-17,
        3.061_616_997_868_383e-17,
    ],
    [
        6.123_233_995_736_766e-17,
        3.035_144_019_928_480_5e-17,
        -1.133_563_127_078_463e-17,
        9.211_967_560_598_685e-17,
        2.841_996_617_907_152e-17,
        5.577_670_940_877_603e-17,
        1.880_894_274_713_276e-16,
        3.975_395_151_291_068e-17,
        9.184_850_993_605_148e-17,
    ],
    [
        1.224_646_799_147_353_2e-16,
        -6.869_902_525_221_314e-17,
        1.950_326_511_428_876e-16,
        9.157_734_426_611_613e-17,
        1.552_770_536_930_314_7e-16,
        1.279_203_104_633_269_4e-16,
        -4.392_407_599_224_622e-18,
        1.439_430_683_591_923e-16,
        9.184_850_993_605_148e-17,
    ],
];

/// The angle of (x, y) in [−π, π], with the conventions of C's `atan2` for zeros, infinities
/// and NaN.
///
/// With t = min(|x|, |y|)/max(|x|, |y|) ∈ [0, 1], c = k/8 the nearest eighth and
/// u = (t − c)/(1 + t·c) (|u| ≤ 1/16; t − c is exact, Sterbenz): atan t = atan c + atan u, so the
/// angle is one of the four bases for c plus or minus atan u, summed with one rounding that
/// matters. atan u is its Taylor series to u¹³ (the first omitted term is below 10⁻¹⁸ of the
/// result).
#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    if x.is_nan() || y.is_nan() {
        return x + y;
    }
    let (ax, ay) = (x.abs(), y.abs());
    let a = if ay == 0.0 {
        // (y = ±0: +0 for x ≥ +0, π for x ≤ −0.)
        if x.is_sign_negative() { PI } else { 0.0 }
    } else if ax == f64::INFINITY {
        match (ay == f64::INFINITY, x < 0.0) {
            (true, true) => 3.0 * FRAC_PI_4,
            (true, false) => FRAC_PI_4,
            (false, true) => PI,
            (false, false) => 0.0,
        }
    } else if ay == f64::INFINITY || ax == 0.0 {
        FRAC_PI_2
    } else {
        let steep = ay > ax;
        let t = if steep { ax / ay } else { ay / ax };
        let k = (t * 8.0 + 0.5) as usize;
        let c = k as f64 * 0.125;
        let u = (t - c) / (1.0 + t * c);
        let z = u * u;
        let p =
            -1.0 / 3.0 + z * (1.0 / 5.0 + z * (-1.0 / 7.0 + z * (1.0 / 9.0 + z * (-1.0 / 11.0 + z * (1.0 / 13.0)))));
        let atan_u = u + (u * z) * p;
        // Base: atan c (x > 0, flat), π/2 − atan c (x > 0, steep), π/2 + atan c (x < 0, steep),
        // π − atan c (x < 0, flat); atan u adds where atan c does.
        let q = match (x < 0.0, steep) {
            (false, false) => 0,
            (false, true) => 1,
            (true, true) => 2,
            (true, false) => 3,
        };
        let d = if q == 0 || q == 2 { atan_u } else { -atan_u };
        BASE_HI[q][k] + (BASE_LO[q][k] + d)
    };
    a.copysign(y)
}

/// √(x² + y²) as one fixed sequence of operations (for the moderate magnitudes of the model:
/// it overflows above about 10¹⁵⁴, which `f64::hypot` avoids at the price of platform code).
#[inline]
pub fn hypot(x: f64, y: f64) -> f64 {
    (x * x + y * y).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The distance in ulps (0 for equal bits, NaN for NaN).
    fn ulps(a: f64, b: f64) -> u64 {
        if a == b {
            return 0;
        }
        let key = |v: f64| {
            let b = v.to_bits() as i64;
            if b < 0 { i64::MIN - b } else { b }
        };
        key(a).abs_diff(key(b))
    }

    /// The largest distance in ulps and where, and how many results are 0, 1, 2 and more ulps
    /// from libm.
    fn worst(f: impl Fn(f64) -> (f64, f64), xs: impl Iterator<Item = f64>) -> (u64, f64, [usize; 4]) {
        let mut w = (0, 0.0, [0; 4]);
        for x in xs {
            let (a, b) = f(x);
            let d = ulps(a, b);
            w.2[d.min(3) as usize] += 1;
            if d > w.0 {
                (w.0, w.1) = (d, x);
            }
        }
        w
    }

    /// The share of results with libm's bits.
    fn same_share(h: [usize; 4]) -> f64 {
        h[0] as f64 / h.iter().sum::<usize>() as f64
    }

    /// Arguments of the model's range (|x| ≤ 4π, and small), with the multiples of π/2 there
    /// and next to them, where the reduction cancels most.
    fn model_range() -> Vec<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut xs: Vec<f64> = (-400_000..=400_000).map(|k| k as f64 * 1e-5 * PI).collect();
        xs.extend((0..200_000).map(|_| rng.random_range(-4.0 * PI..4.0 * PI)));
        xs.extend((0..100_000).map(|_| rng.random_range(-1e-3..1e-3)));
        xs.extend((-8..=8).flat_map(|k| {
            let m = k as f64 * FRAC_PI_2;
            [m, f64::from_bits(m.to_bits() + 1), f64::from_bits(m.to_bits().wrapping_sub(1))]
        }));
        xs
    }

    #[test]
    fn sin_and_cos_are_within_two_ulps_of_libm_on_the_models_range() {
        let xs = model_range();
        let s = worst(|x| (sin_cos(x).0, x.sin()), xs.iter().copied());
        let c = worst(|x| (sin_cos(x).1, x.cos()), xs.iter().copied());
        // (`cargo test --release -p columba-core trig -- --nocapture` prints the distribution.)
        println!("sin: results 0, 1, 2, >2 ulps from libm: {:?}; cos: {:?}", s.2, c.2);
        // (The table's values carry up to 1 ulp, the sum half an ulp more.)
        assert!(s.0 <= 2, "sin: {} ulps at {}", s.0, s.1);
        assert!(c.0 <= 2, "cos: {} ulps at {}", c.0, c.1);
        assert!(same_share(s.2) > 0.6 && same_share(c.2) > 0.6, "{:?} {:?}", s.2, c.2);
    }

    #[test]
    fn sin_and_cos_are_within_two_ulps_of_libm_up_to_the_exact_reduction() {
        // (Far out, r carries the rounding of two subtractions of the size of r.)
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let xs: Vec<f64> = (0..300_000).map(|_| rng.random_range(-REDUCE_MAX..REDUCE_MAX)).collect();
        let s = worst(|x| (sin_cos(x).0, x.sin()), xs.iter().copied());
        let c = worst(|x| (sin_cos(x).1, x.cos()), xs.iter().copied());
        assert!(s.0 <= 2, "sin: {} ulps at {}", s.0, s.1);
        assert!(c.0 <= 2, "cos: {} ulps at {}", c.0, c.1);
    }

    #[test]
    fn sin_and_cos_special_values() {
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        assert!(sin_cos(-0.0).0.is_sign_negative());
        assert!(sin_cos(FRAC_PI_2).1.abs() < 1e-16);
        assert_eq!(sin_cos(FRAC_PI_2).0, 1.0);
        assert_eq!(sin_cos(PI).1, -1.0);
        assert_eq!(sin_cos(-PI).1, -1.0);
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let (s, c) = sin_cos(x);
            assert!(s.is_nan() && c.is_nan(), "{x}");
        }
        // Beyond the exact reduction: deterministic, still on the unit circle.
        for x in [3e6, -1e12, 1e300] {
            let (s, c) = sin_cos(x);
            assert!((s * s + c * c - 1.0).abs() < 1e-15, "{x}");
        }
    }

    #[test]
    fn atan2_is_within_two_ulps_of_libm() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut pairs: Vec<(f64, f64)> =
            (0..400_000).map(|_| (rng.random_range(-100.0..100.0), rng.random_range(-100.0..100.0))).collect();
        // Every direction on a fine circle, the octant borders, and wide magnitude ratios.
        pairs.extend((0..100_000).map(|k| sin_cos(k as f64 * TAU / 100_000.0)));
        pairs.extend((0..100_000).map(|_| {
            let e: f64 = rng.random_range(-300.0..300.0);
            (rng.random_range(-1.0..1.0) * 10f64.powf(e), rng.random_range(-1.0..1.0))
        }));
        for v in [1.0, 1e-300, 1e300, 0.5] {
            pairs.extend([(v, v), (-v, v), (v, -v), (-v, -v)]);
        }
        let mut w = (0, (0.0, 0.0));
        let mut h = [0; 4];
        for &(y, x) in &pairs {
            let d = ulps(atan2(y, x), y.atan2(x));
            h[d.min(3) as usize] += 1;
            if d > w.0 {
                w = (d, (y, x));
            }
        }
        println!("atan2: results 0, 1, 2, >2 ulps from libm: {h:?}");
        // (The rounding of min/max alone is up to 0.7 ulp of the result: a few in 10⁵ land 2
        // ulps from libm, whose atan2 carries the quotient in more precision.)
        assert!(w.0 <= 2, "atan2: {} ulps at {:?}", w.0, w.1);
        assert!(same_share(h) > 0.8, "{h:?}");
    }

    #[test]
    fn atan2_special_values_follow_c() {
        let inf = f64::INFINITY;
        let cases = [
            (0.0, 1.0),
            (-0.0, 1.0),
            (0.0, 0.0),
            (-0.0, 0.0),
            (0.0, -0.0),
            (-0.0, -0.0),
            (0.0, -1.0),
            (-0.0, -1.0),
            (1.0, 0.0),
            (-1.0, -0.0),
            (inf, inf),
            (inf, -inf),
            (-inf, inf),
            (-inf, -inf),
            (1.0, inf),
            (-1.0, inf),
            (1.0, -inf),
            (-1.0, -inf),
            (inf, 1.0),
            (-inf, -1.0),
        ];
        for (y, x) in cases {
            let (a, b) = (atan2(y, x), y.atan2(x));
            assert_eq!(a.to_bits(), b.to_bits(), "atan2({y}, {x}) = {a}, libm {b}");
        }
        assert!(atan2(f64::NAN, 1.0).is_nan() && atan2(1.0, f64::NAN).is_nan());
    }

    #[test]
    fn hypot_is_the_euclidean_norm() {
        assert_eq!(hypot(3.0, 4.0), 5.0);
        assert_eq!(hypot(-3.0, 0.0), 3.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..10_000 {
            let (x, y): (f64, f64) = (rng.random_range(-1e3..1e3), rng.random_range(-1e3..1e3));
            assert!(ulps(hypot(x, y), x.hypot(y)) <= 1);
        }
    }
}
