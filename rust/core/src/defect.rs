//! The compatibility defect ∇*1, matrix-free (SPEC §4).
//!
//! With V_i ∇*_i f = Σ_j (−A_ji + δ_ij Γ_i) f_j, the dual gradient of the constant is
//! ∇*_i 1 = (Γ_i − Σ_j A_ji)/V_i. The column sums are gathered row by row from the
//! (symmetric) neighbour lists, no matrix is assembled:
//!
//! - SPH:   ∇*_i 1 = Γ_i/V_i + Σ_j V_j ∇W_ij
//! - R0:    ∇*_i 1 = Γ_i/V_i + 2 Σ_j V_j ∇W_ij
//! - R1:    ∇*_i 1 = Γ_i/V_i + Σ_j V_j (B_i + B_j) ∇W_ij
//! - MLS:   ∇*_i 1 = (Γ_i − Σ_j V_j W_ij G_j [1, (x_i − x_j)/h])/V_i
//! - Adami: ∇*_i 1 = (Γ_i + Σ_j (V_i² + V_j²) ∇W_ij)/V_i
//!
//! Units: 1/length.

use nalgebra::SVector;
use rayon::prelude::*;

use crate::csr::CsrRef;
use crate::gradient::{diff, Family};
use crate::kernel::{Kernel, PairKernel};
use crate::neighbours::dist_sq;
use crate::renormalisation::NodeMatrices;

/// ∇*_i 1 for every node, `D` values per node.
pub fn defect<const D: usize, const P: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &Kernel,
    volumes: &[f64],
    surface: &[[f64; D]],
    family: Family,
    mats: &NodeMatrices<D, P>,
) -> Vec<[f64; D]> {
    crate::with_fixed_kernel!(kernel, |k| defect_with(
        points, nbrs, &k, volumes, surface, family, mats
    ))
}

fn defect_with<const D: usize, const P: usize, K: PairKernel>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &K,
    volumes: &[f64],
    surface: &[[f64; D]],
    family: Family,
    mats: &NodeMatrices<D, P>,
) -> Vec<[f64; D]> {
    (0..points.len())
        .into_par_iter()
        .map(|i| {
            let xi = &points[i];
            let vi = volumes[i];
            let row = nbrs.row(i);
            let mut sum = SVector::<f64, D>::zeros();
            match (family, mats) {
                (Family::Sph, _) | (Family::R0, _) => {
                    for &j in row {
                        let r = diff(xi, &points[j as usize]);
                        sum += r * (volumes[j as usize] * kernel.grad_factor_r2(r.norm_squared()));
                    }
                    if family == Family::R0 {
                        sum *= 2.0;
                    }
                }
                (Family::R1, NodeMatrices::R1(b)) => {
                    let bi = &b[i];
                    for &j in row {
                        let j = j as usize;
                        let r = diff(xi, &points[j]);
                        sum += (bi + b[j])
                            * r
                            * (volumes[j] * kernel.grad_factor_r2(r.norm_squared()));
                    }
                }
                (Family::Adami, _) => {
                    for &j in row {
                        let j = j as usize;
                        let r = diff(xi, &points[j]);
                        sum += r
                            * ((vi * vi + volumes[j] * volumes[j])
                                * kernel.grad_factor_r2(r.norm_squared()));
                    }
                    sum /= vi;
                }
                (Family::Mls, NodeMatrices::Mls(g)) => {
                    let inv_h = 1.0 / kernel.h();
                    for &j in row {
                        let j = j as usize;
                        let xj = &points[j];
                        let w = kernel.value_r2(dist_sq(xi, xj));
                        let p = SVector::<f64, P>::from_fn(|k, _| {
                            if k == 0 {
                                1.0
                            } else {
                                (xi[k - 1] - xj[k - 1]) * inv_h
                            }
                        });
                        sum -= g[j] * p * (volumes[j] * w);
                    }
                    sum /= vi;
                }
                _ => unreachable!("node matrices are checked by the caller"),
            }
            let mut out = [0.0; D];
            for k in 0..D {
                out[k] = surface[i][k] / vi + sum[k];
            }
            out
        })
        .collect()
}
