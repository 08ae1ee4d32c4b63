//! Nodal volumes V_i of the quadrature ∮_C f = Σ_i V_i f_i.

use rayon::prelude::*;

use crate::csr::CsrRef;
use crate::error::{CoreError, Result};
use crate::operators::kernel::{Kernel, PairKernel};
use crate::points::dist_sq;
use crate::simd::lanes::{for_chunks, total, LANES};
use crate::simd::{builds, Simd};

/// Shepard volumes V_i = 1 / Σ_j W(x_i − x_j), j over all neighbours including i itself
/// (units: length^d).
pub fn shepard_volumes<const D: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &Kernel,
) -> Result<Vec<f64>> {
    Ok(shepard_and_closest(points, nbrs, kernel)?.0)
}

/// [`shepard_volumes`] and, from the same pass, [`min_pair_distance`].
pub fn shepard_and_closest<const D: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &Kernel,
) -> Result<(Vec<f64>, f64)> {
    shepard_and_closest_in(Simd::detect(), points, nbrs, kernel)
}

/// [`shepard_and_closest`] in the build `simd` names (one the CPU runs).
pub fn shepard_and_closest_in<const D: usize>(
    simd: Simd,
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &Kernel,
) -> Result<(Vec<f64>, f64)> {
    crate::with_fixed_kernel!(kernel, |k| shepard_with(simd, points, nbrs, &k))
}

fn shepard_with<const D: usize, K: PairKernel>(
    simd: Simd,
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &K,
) -> Result<(Vec<f64>, f64)> {
    let (density, closest): (Vec<f64>, Vec<f64>) = (0..points.len())
        .into_par_iter()
        .map(|i| shepard_row_in(simd, points, nbrs.row(i), i, kernel))
        .unzip();
    if let Some(i) = density.iter().position(|&s| s.is_nan() || s <= 0.0) {
        return Err(CoreError::DegenerateNodes {
            operator: "shepard volumes",
            nodes: density
                .iter()
                .enumerate()
                .filter(|(_, &s)| s.is_nan() || s <= 0.0)
                .map(|(k, _)| k)
                .collect(),
            first: i,
            detail: format!(
                "Σ_j W_ij = {}: its neighbour list must contain the node itself",
                density[i]
            ),
        });
    }
    let closest = closest.into_par_iter().reduce(|| f64::INFINITY, f64::min);
    Ok((
        density.into_par_iter().map(|s| 1.0 / s).collect(),
        closest.sqrt(),
    ))
}

/// (Σ_j W_ij, min_{j≠i} |x_i − x_j|²) over one row.
#[inline(always)]
fn shepard_row<const D: usize, K: PairKernel>(
    points: &[[f64; D]],
    row: &[u32],
    i: usize,
    kernel: &K,
) -> (f64, f64) {
    let mut sum = [0.0; LANES];
    let mut closest = [f64::INFINITY; LANES];
    for_chunks(&points[i], points, row, i, |js, _, r2| {
        for l in 0..LANES {
            sum[l] += kernel.value_r2(r2[l]);
            closest[l] = closest[l].min(if js[l] != i { r2[l] } else { f64::INFINITY });
        }
    });
    (
        total(&sum),
        closest.iter().copied().fold(f64::INFINITY, f64::min),
    )
}

builds! {
    /// [`shepard_row`] in the build `simd` names.
    [avx2] fn shepard_row_in[const D: usize, K: PairKernel][D, K](
        points: &[[f64; D]],
        row: &[u32],
        i: usize,
        kernel: &K,
    ) -> (f64, f64) = shepard_row;
}

/// The smallest distance between two distinct nodes of the neighbour lists
/// (+∞ when no node has another neighbour).
pub fn min_pair_distance<const D: usize>(points: &[[f64; D]], nbrs: CsrRef<'_>) -> f64 {
    (0..points.len())
        .into_par_iter()
        .map(|i| {
            nbrs.row(i)
                .iter()
                .filter(|&&j| j as usize != i)
                .map(|&j| dist_sq(&points[i], &points[j as usize]))
                .fold(f64::INFINITY, f64::min)
        })
        .reduce(|| f64::INFINITY, f64::min)
        .sqrt()
}
