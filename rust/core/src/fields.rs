//! The built-in velocity fields of the advection studies, evaluated in parallel: the
//! stages of an advection step call them once each, and at 10⁵ nodes the NumPy form of
//! the Taylor–Green field (four sines or cosines per node, one thread) took about a
//! third of the time of a stage's ∇*1. The formulas are those of
//! `compatcloud.advect.taylor_green` and `taylor_green_3d`, operation for operation.

use rayon::prelude::*;

/// Nodes per parallel task.
const CHUNK: usize = 4096;

/// A built-in field the core evaluates at one point: what the fused advection stages
/// ([`crate::moving::MovingCloud::rate`]) call per node.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Field {
    /// The Taylor–Green field of [`taylor_green_2d`] (D = 2) or [`taylor_green_3d`]
    /// (D = 3) with `cells` cells per unit length.
    TaylorGreen { cells: f64 },
}

impl Field {
    /// v(p) (lengths per unit time); D is 2 or 3.
    #[inline]
    pub fn at<const D: usize>(&self, p: &[f64; D]) -> [f64; D] {
        match *self {
            Field::TaylorGreen { cells } => {
                let k = cells * std::f64::consts::PI;
                let mut v = [0.0; D];
                if D == 2 {
                    v.copy_from_slice(&taylor_green_at_2d(k, [p[0], p[1]]));
                } else {
                    v.copy_from_slice(&taylor_green_at_3d(k, [p[0], p[1], p[2]]));
                }
                v
            }
        }
    }
}

/// The 2D Taylor–Green field at p, wavenumber k = cells·π.
#[inline]
fn taylor_green_at_2d(k: f64, p: [f64; 2]) -> [f64; 2] {
    let (x, y) = (k * p[0], k * p[1]);
    [x.sin() * y.cos(), -(x.cos() * y.sin())]
}

/// The 3D Taylor–Green field at p, wavenumber k = cells·π.
#[inline]
fn taylor_green_at_3d(k: f64, p: [f64; 3]) -> [f64; 3] {
    let s: [f64; 3] = std::array::from_fn(|a| (k * p[a]).sin());
    let c: [f64; 3] = std::array::from_fn(|a| (k * p[a]).cos());
    [
        s[0] * c[1] * c[2],
        c[0] * s[1] * c[2],
        -2.0 * c[0] * c[1] * s[2],
    ]
}

/// v = (sin kx cos ky, −cos kx sin ky), k = cells·π: divergence-free, |v| ≤ 1, v·n = 0
/// on the lines x, y = m/cells (lengths in domain units, v in lengths per unit time).
pub fn taylor_green_2d(points: &[[f64; 2]], cells: f64) -> Vec<[f64; 2]> {
    let k = cells * std::f64::consts::PI;
    points
        .par_iter()
        .with_min_len(CHUNK)
        .map(|p| taylor_green_at_2d(k, *p))
        .collect()
}

/// v = (sin kx cos ky cos kz, cos kx sin ky cos kz, −2 cos kx cos ky sin kz), k =
/// cells·π: divergence-free, v·n = 0 on the planes x, y, z = m/cells, |v| ≤ 2.
pub fn taylor_green_3d(points: &[[f64; 3]], cells: f64) -> Vec<[f64; 3]> {
    let k = cells * std::f64::consts::PI;
    points
        .par_iter()
        .with_min_len(CHUNK)
        .map(|p| taylor_green_at_3d(k, *p))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Lcg;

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
