//! Nodal volumes V_i of the quadrature ∮_C f = Σ_i V_i f_i.

use rayon::prelude::*;

use crate::csr::CsrRef;
use crate::error::{CoreError, Result};
use crate::kernel::{Kernel, PairKernel};
use crate::neighbours::dist_sq;

/// Shepard volumes V_i = 1 / Σ_j W(x_i − x_j), j over all neighbours including i itself
/// (units: length^d).
pub fn shepard_volumes<const D: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &Kernel,
) -> Result<Vec<f64>> {
    crate::with_fixed_kernel!(kernel, |k| shepard_volumes_with(points, nbrs, &k))
}

fn shepard_volumes_with<const D: usize, K: PairKernel>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &K,
) -> Result<Vec<f64>> {
    let density: Vec<f64> = (0..points.len())
        .into_par_iter()
        .map(|i| {
            let xi = &points[i];
            nbrs.row(i)
                .iter()
                .map(|&j| kernel.value_r2(dist_sq(xi, &points[j as usize])))
                .sum::<f64>()
        })
        .collect();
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
    Ok(density.into_par_iter().map(|s| 1.0 / s).collect())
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
