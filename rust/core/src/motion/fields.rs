//! The built-in velocity fields of the advection studies, evaluated in parallel and
//! vectorised: the stages of an advection step evaluate them once each, in the core,
//! where the NumPy form (four sines or cosines per node, one thread) would cost a good
//! part of a stage. The formulas are those of `compatcloud.motion.advect.taylor_green` and
//! `taylor_green_3d`, with the branch-free [`sin_cos`] (within 1–2 ulp of libm's).

use rayon::prelude::*;

use crate::points::{cast_dim, cast_dim_mut};
use crate::simd::{builds, Simd};

/// Nodes per parallel task.
const CHUNK: usize = 4096;

/// A built-in field the core evaluates: what the fused advection stages
/// ([`crate::motion::moving::MovingCloud::rate`]) fill per chunk of nodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Field {
    /// The Taylor–Green field of [`taylor_green_2d`] (D = 2) or [`taylor_green_3d`]
    /// (D = 3) with `cells` cells per unit length.
    TaylorGreen { cells: f64 },
}

impl Field {
    /// The field called `name` ("taylor_green") with `cells` cells per unit length.
    pub fn from_name(name: &str, cells: u32) -> crate::error::Result<Self> {
        let invalid =
            |argument, message| crate::error::CoreError::InvalidArgument { argument, message };
        if name != "taylor_green" {
            return Err(invalid(
                "field",
                format!("unknown field {name:?}; the core evaluates \"taylor_green\""),
            ));
        }
        if cells == 0 {
            return Err(invalid("cells", "must be a positive integer, got 0".into()));
        }
        Ok(Field::TaylorGreen {
            cells: f64::from(cells),
        })
    }

    /// out[i] = v(points[i]) (lengths per unit time); D is 2 or 3. Serial: the callers
    /// run it on chunks in parallel.
    pub fn fill<const D: usize>(&self, points: &[[f64; D]], out: &mut [[f64; D]]) {
        match *self {
            Field::TaylorGreen { cells } => {
                let k = cells * std::f64::consts::PI;
                match D {
                    2 => fill_dispatch::<2>(k, cast_dim(points), cast_dim_mut(out)),
                    _ => fill_dispatch::<3>(k, cast_dim(points), cast_dim_mut(out)),
                }
            }
        }
    }
}

/// [`fill_taylor_green`] in the widest build the CPU runs (eight lanes of sin_cos with
/// AVX-512, four with AVX2).
fn fill_dispatch<const D: usize>(k: f64, points: &[[f64; D]], out: &mut [[f64; D]]) {
    fill_taylor_green_in(Simd::detect(), k, points, out)
}

builds! {
    /// [`fill_taylor_green`] in the build `simd` names.
    [avx512, avx2] fn fill_taylor_green_in[const D: usize][D](
        k: f64,
        points: &[[f64; D]],
        out: &mut [[f64; D]],
    ) -> () = fill_taylor_green;
}

/// The Taylor–Green field of wavenumber k at `points` (D = 2 or 3), branch-free so that
/// it vectorises; the rare points beyond the range of [`sin_cos`] are done again with
/// std's sine and cosine.
#[inline(always)]
fn fill_taylor_green<const D: usize>(k: f64, points: &[[f64; D]], out: &mut [[f64; D]]) {
    for (p, o) in points.iter().zip(out.iter_mut()) {
        // (a plain loop: `array::from_fn` over the (sin, cos) pairs was not inlined, a
        // call per point, and the loop did not vectorise)
        let (mut s, mut c) = ([0.0; D], [0.0; D]);
        for a in 0..D {
            (s[a], c[a]) = sin_cos(k * p[a]);
        }
        *o = taylor_green_of(&s, &c);
    }
    let outside = |x: f64| {
        let a = (k * x).abs();
        a.is_nan() || a > SIN_COS_RANGE
    };
    // (the chunk is scanned first: the loop below alone was if-converted, libm's sincos
    // called for every point, 1.5 ms instead of 0.35 at 10⁵ nodes)
    if !points.as_flattened().iter().any(|&x| outside(x)) {
        return;
    }
    for (p, o) in points.iter().zip(out.iter_mut()) {
        if p.iter().any(|&x| outside(x)) {
            let s: [f64; D] = std::array::from_fn(|a| (k * p[a]).sin());
            let c: [f64; D] = std::array::from_fn(|a| (k * p[a]).cos());
            *o = taylor_green_of(&s, &c);
        }
    }
}

/// The Taylor–Green field from sin kx_a and cos kx_a.
#[inline(always)]
fn taylor_green_of<const D: usize>(s: &[f64; D], c: &[f64; D]) -> [f64; D] {
    let mut v = [0.0; D];
    if D == 2 {
        v[0] = s[0] * c[1];
        v[1] = -(c[0] * s[1]);
    } else {
        v[0] = s[0] * c[1] * c[2];
        v[1] = c[0] * s[1] * c[2];
        v[2] = -2.0 * c[0] * c[1] * s[2];
    }
    v
}

/// |x| up to which [`sin_cos`] holds (beyond it, and for NaN and ±∞, std's).
pub const SIN_COS_RANGE: f64 = 1.0e5;

/// (sin x, cos x) for |x| ≤ [`SIN_COS_RANGE`], branch-free: x = n π/2 + r with n the
/// nearest integer to 2x/π and r by Cody and Waite's four-part π/2 (fdlibm's
/// constants: each n·part of 33 bits exact for |n| < 2²⁰), then fdlibm's kernels on
/// |r| ≤ π/4 (degree-13 and -14 minimax polynomials), and the quadrant n mod 4 by
/// swapping and negating. Within 1 ulp of the correctly rounded values for
/// |x| ≤ 100, 2 ulp to 10⁵ (tested against std); outside the range, not meaningful.
#[inline(always)]
// (fdlibm's constants as it prints them)
#[allow(clippy::excessive_precision)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    const S: [f64; 6] = [
        -1.666_666_666_666_663_243_48e-1,
        8.333_333_333_322_489_461_24e-3,
        -1.984_126_982_985_794_931_34e-4,
        2.755_731_370_707_006_767_89e-6,
        -2.505_076_025_340_686_341_95e-8,
        1.589_690_995_211_550_102_21e-10,
    ];
    const C: [f64; 6] = [
        4.166_666_666_666_660_190_37e-2,
        -1.388_888_888_887_410_957_49e-3,
        2.480_158_728_947_672_941_78e-5,
        -2.755_731_435_139_066_330_35e-7,
        2.087_572_321_298_174_827_90e-9,
        -1.135_964_755_778_819_482_65e-11,
    ];
    const PIO2_1: f64 = 1.570_796_326_734_125_614_17;
    const PIO2_2: f64 = 6.077_100_506_303_965_976_60e-11;
    const PIO2_3: f64 = 2.022_266_248_711_166_455_80e-21;
    const PIO2_3T: f64 = 8.478_427_660_368_899_569_97e-32;
    // 1.5·2⁵²: adding it rounds to an integer, held in the low bits of the sum
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let t = x * std::f64::consts::FRAC_2_PI + SHIFTER;
    let quadrant = t.to_bits();
    let n = t - SHIFTER;
    // (near a multiple of π/2 the first three differences are exact and the fourth part
    // keeps r to an ulp)
    let r = (((x - n * PIO2_1) - n * PIO2_2) - n * PIO2_3) - n * PIO2_3T;
    let z = r * r;
    let sin_r = r + z * r * (S[0] + z * (S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5])))));
    let poly = z * (C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5])))));
    let half = 0.5 * z;
    let w = 1.0 - half;
    let cos_r = w + (((1.0 - w) - half) + z * poly);
    let (s, c) = if quadrant & 1 == 1 {
        (cos_r, sin_r)
    } else {
        (sin_r, cos_r)
    };
    // sin(r + nπ/2): ±sin r or ±cos r, negative for n mod 4 = 2, 3; cos: for 1, 2
    let sign_s = (quadrant & 2) << 62;
    let sign_c = (quadrant.wrapping_add(1) & 2) << 62;
    (
        f64::from_bits(s.to_bits() ^ sign_s),
        f64::from_bits(c.to_bits() ^ sign_c),
    )
}

/// v = (sin kx cos ky, −cos kx sin ky), k = cells·π: divergence-free, |v| ≤ 1, v·n = 0
/// on the lines x, y = m/cells (lengths in domain units, v in lengths per unit time).
pub fn taylor_green_2d(points: &[[f64; 2]], cells: f64) -> Vec<[f64; 2]> {
    in_parallel(points, Field::TaylorGreen { cells })
}

/// v = (sin kx cos ky cos kz, cos kx sin ky cos kz, −2 cos kx cos ky sin kz), k =
/// cells·π: divergence-free, v·n = 0 on the planes x, y, z = m/cells, |v| ≤ 2.
pub fn taylor_green_3d(points: &[[f64; 3]], cells: f64) -> Vec<[f64; 3]> {
    in_parallel(points, Field::TaylorGreen { cells })
}

/// `field` at every point, by chunks in parallel.
fn in_parallel<const D: usize>(points: &[[f64; D]], field: Field) -> Vec<[f64; D]> {
    let mut out = vec![[0.0; D]; points.len()];
    out.par_chunks_mut(CHUNK)
        .zip(points.par_chunks(CHUNK))
        .for_each(|(o, p)| field.fill(p, o));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Lcg;

    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64).abs_diff(b.to_bits() as i64)
    }

    /// sin_cos against std's (glibc's, correctly rounded in practice): within 1 ulp for
    /// |x| ≤ 100, 2 ulp to the end of its range; exact at 0 and at the quadrant edges'
    /// signs; beyond the range the fields fall back to std.
    #[test]
    fn sin_cos_is_within_an_ulp_or_two_of_std() {
        let mut rng = Lcg::new(11);
        for (range, most) in [(1.0, 1), (7.0, 1), (100.0, 1), (SIN_COS_RANGE, 2)] {
            for _ in 0..200_000 {
                let x = (2.0 * rng.uniform() - 1.0) * range;
                let (s, c) = sin_cos(x);
                assert!(
                    ulps(s, x.sin()) <= most,
                    "sin {x:e}: {s:e} vs {:e}",
                    x.sin()
                );
                assert!(
                    ulps(c, x.cos()) <= most,
                    "cos {x:e}: {c:e} vs {:e}",
                    x.cos()
                );
            }
        }
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        // near the multiples of π/2, where r = x − nπ/2 cancels
        for m in 1..200 {
            for x in [
                m as f64 * std::f64::consts::FRAC_PI_2,
                std::f64::consts::PI * (m as f64 / 8.0),
            ] {
                let (s, c) = sin_cos(x);
                assert!(ulps(s, x.sin()) <= 1 && ulps(c, x.cos()) <= 1, "{x}");
            }
        }
        let (s, c) = sin_cos(std::f64::consts::PI);
        assert!(s.abs() < 1e-15 && c == -1.0);
        // the field beyond the range, and at NaN, is std's
        let far = [[3.0e5, -7.0e5], [f64::NAN, 0.25]];
        let v = taylor_green_2d(&far, 1.0);
        let k = std::f64::consts::PI;
        let (x, y) = (k * far[0][0], k * far[0][1]);
        assert_eq!(v[0], [x.sin() * y.cos(), -(x.cos() * y.sin())]);
        assert!(v[1][0].is_nan() && v[1][1].is_nan());
    }

    /// Every build of the fill gives the same bits (the AVX2 and AVX-512 ones against the
    /// portable).
    #[test]
    fn the_fill_is_the_same_in_every_build() {
        the_fill_is_the_same_in_every_build_in::<2>();
        the_fill_is_the_same_in_every_build_in::<3>();
    }

    fn the_fill_is_the_same_in_every_build_in<const D: usize>() {
        let mut rng = Lcg::new(12);
        let points: Vec<[f64; D]> = (0..1001)
            .map(|_| std::array::from_fn(|_| 3.0 * rng.uniform() - 1.0))
            .collect();
        let k = 2.0 * std::f64::consts::PI;
        let mut portable = vec![[0.0; D]; points.len()];
        fill_taylor_green(k, &points, &mut portable);
        let mut best = vec![[0.0; D]; points.len()];
        fill_dispatch(k, &points, &mut best);
        assert_eq!(portable, best, "{D}D");
        for simd in Simd::available() {
            let mut built = vec![[0.0; D]; points.len()];
            fill_taylor_green_in(simd, k, &points, &mut built);
            assert_eq!(portable, built, "{D}D, {simd:?}");
        }
    }

    /// v·n = 0 on the walls of the unit square and cube, and the divergence (central
    /// differences) vanishes to the truncation error.
    #[test]
    fn taylor_green_fields_are_tangent_to_the_walls_and_divergence_free() {
        let mut rng = Lcg::new(3);
        for _ in 0..200 {
            let t = rng.uniform();
            let v = taylor_green_2d(&[[0.0, t], [1.0, t], [t, 0.0], [t, 1.0]], 1.0);
            assert!(v[0][0].abs() < 1e-15 && v[1][0].abs() < 1e-15);
            assert!(v[2][1].abs() < 1e-15 && v[3][1].abs() < 1e-15);
            let p = [rng.uniform(), rng.uniform(), rng.uniform()];
            let e = 1e-5;
            let div2: f64 = (0..2)
                .map(|a| {
                    let (mut q, mut r) = ([p[0], p[1]], [p[0], p[1]]);
                    q[a] += e;
                    r[a] -= e;
                    (taylor_green_2d(&[q], 2.0)[0][a] - taylor_green_2d(&[r], 2.0)[0][a])
                        / (2.0 * e)
                })
                .sum();
            let div3: f64 = (0..3)
                .map(|a| {
                    let (mut q, mut r) = (p, p);
                    q[a] += e;
                    r[a] -= e;
                    (taylor_green_3d(&[q], 1.0)[0][a] - taylor_green_3d(&[r], 1.0)[0][a])
                        / (2.0 * e)
                })
                .sum();
            assert!(div2.abs() < 1e-8 && div3.abs() < 1e-8, "{div2:e} {div3:e}");
        }
    }
}
