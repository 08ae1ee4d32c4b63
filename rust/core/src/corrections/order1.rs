//! The global least-norm correction of a gradient (theory §6), assembled node by node.
//!
//! ∇^c_i u = ∇_i u + Σ_{k∈N(i), k≠i} μ_ik (u_k − u_i − ∇_i u · (x_k − x_i)).
//! For node i with neighbour list N(i) (n_i entries, i itself included) let
//! L_i ((n_i − 1) × n_i) map the values u_{N(i)} to the residuals of the first-order
//! Taylor expansion, L_i[k, ·] = e_k − e_i − Σ_m (x_k − x_i)_m G_i[m, ·], with
//! G_i = A_{i,N(i)} / V_i the gradient row of node i, and Q_i = L_iᵀ L_i.
//! The constraints ∇^{c*}_j 1 = 0 read M μ^m = r^m, r^m_j = Γ^m_j − Σ_i A^m_ij, with
//! M_{j,(ik)} = V_i L_i[k, j], so that
//!
//! - M Mᵀ = Σ_i V_i² Q_i (scattered onto the rows and columns N(i)): [`normal_matrix`],
//! - the least-norm μ^m = Mᵀ y^m changes the coefficients of row i by
//!   ΔA^m_{i,N(i)} = V_i² Q_i y^m_{N(i)}: [`corrected_coefficients`].
//!
//! Any μ keeps linear consistency (L_i annihilates linear fields).

use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::csr::{Csr, CsrRef};

/// The blocks Q_i = L_iᵀ L_i, packed row-major one after the other.
pub struct GramBlocks {
    /// `offsets[i]` is where Q_i starts in `values`; Q_i has n_i² entries.
    pub offsets: Vec<usize>,
    pub values: Vec<f64>,
}

impl GramBlocks {
    fn block(&self, i: usize) -> &[f64] {
        &self.values[self.offsets[i]..self.offsets[i + 1]]
    }
}

/// Q_i for every node from the gradient coefficients A (nnz × D, aligned with `nbrs`).
pub fn gram_blocks<const D: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    coefficients: &[f64],
    volumes: &[f64],
) -> GramBlocks {
    let n = points.len();
    let sizes: Vec<usize> = (0..n).map(|i| nbrs.row(i).len().pow(2)).collect();
    let offsets = Csr::offsets_from_counts(&sizes);
    let mut values = vec![0.0; offsets[n]];
    Csr::par_rows_mut(&offsets, &mut values, 1, |i, out| {
        // `par_rows_mut` hands out block i as the "row" i of the packed array
        let row = nbrs.row(i);
        let m = row.len();
        let base = nbrs.offsets[i];
        let xi = &points[i];
        let mut l = DMatrix::<f64>::zeros(m.saturating_sub(1), m);
        let mut r = 0;
        for (b, &k) in row.iter().enumerate() {
            let k = k as usize;
            if k == i {
                continue;
            }
            for (a, _) in row.iter().enumerate() {
                let mut taylor = 0.0;
                for d in 0..D {
                    taylor += (points[k][d] - xi[d]) * coefficients[(base + a) * D + d];
                }
                l[(r, a)] = -taylor / volumes[i];
            }
            l[(r, b)] += 1.0;
            r += 1;
        }
        if let Some(s) = row.iter().position(|&k| k as usize == i) {
            for rr in 0..r {
                l[(rr, s)] -= 1.0;
            }
        }
        let q = l.transpose() * &l;
        for a in 0..m {
            for b in 0..m {
                out[a * m + b] = q[(a, b)];
            }
        }
    });
    GramBlocks { offsets, values }
}

/// The position of `j` in row `i` (rows are short).
#[inline]
fn slot(nbrs: CsrRef<'_>, i: usize, j: u32) -> usize {
    nbrs.row(i)
        .iter()
        .position(|&k| k == j)
        .expect("neighbour lists must be symmetric")
}

/// M Mᵀ = Σ_i V_i² S_iᵀ Q_i S_i as an N × N CSR matrix with sorted columns (symmetric,
/// positive semi-definite). Row j gathers, for every i ∈ N(j), row j of the block Q_i.
pub fn normal_matrix(nbrs: CsrRef<'_>, blocks: &GramBlocks, volumes: &[f64]) -> (Csr, Vec<f64>) {
    let n = nbrs.n_rows();
    let chunk = (n / (rayon::current_num_threads() * 32)).max(64);
    let starts: Vec<usize> = (0..n).step_by(chunk).collect();
    let parts: Vec<(Vec<usize>, Vec<u32>, Vec<f64>)> = starts
        .par_iter()
        .map(|&start| {
            let end = (start + chunk).min(n);
            let mut dense = vec![0.0; n];
            let mut touched: Vec<u32> = Vec::new();
            let mut marked = vec![false; n];
            let (mut counts, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
            for j in start..end {
                for &i in nbrs.row(j) {
                    let i = i as usize;
                    let row_i = nbrs.row(i);
                    let m = row_i.len();
                    let s = slot(nbrs, i, j as u32);
                    let q = &blocks.block(i)[s * m..(s + 1) * m];
                    let w = volumes[i] * volumes[i];
                    for (&l, &value) in row_i.iter().zip(q) {
                        let l_us = l as usize;
                        if !marked[l_us] {
                            marked[l_us] = true;
                            touched.push(l);
                        }
                        dense[l_us] += w * value;
                    }
                }
                touched.sort_unstable();
                counts.push(touched.len());
                for &l in &touched {
                    cols.push(l);
                    vals.push(dense[l as usize]);
                    dense[l as usize] = 0.0;
                    marked[l as usize] = false;
                }
                touched.clear();
            }
            (counts, cols, vals)
        })
        .collect();
    Csr::from_parts(parts)
}

/// A^c = A + ΔA with ΔA^m_{i,N(i)} = V_i² Q_i y^m_{N(i)}; `y` is (N × D), zero on the
/// nodes that carry no constraint. Returns the corrected coefficients (nnz × D).
pub fn corrected_coefficients<const D: usize>(
    nbrs: CsrRef<'_>,
    coefficients: &[f64],
    blocks: &GramBlocks,
    volumes: &[f64],
    y: &[[f64; D]],
) -> Vec<f64> {
    let mut out = coefficients.to_vec();
    Csr::par_rows_mut(nbrs.offsets, &mut out, D, |i, row_out| {
        let row = nbrs.row(i);
        let m = row.len();
        let q = blocks.block(i);
        let w = volumes[i] * volumes[i];
        for a in 0..m {
            let mut delta = [0.0; D];
            for (b, &l) in row.iter().enumerate() {
                let qab = q[a * m + b];
                for d in 0..D {
                    delta[d] += qab * y[l as usize][d];
                }
            }
            for d in 0..D {
                row_out[a * D + d] += w * delta[d];
            }
        }
    });
    out
}
