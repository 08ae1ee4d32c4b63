//! The local corrections: compatibility without a global system, by giving the weak form
//! two gradients (Petrov–Galerkin, docs/theory.md §11).
//!
//! - The trial gradient A (applied to u) has rows exact on P_k: at every node i, for the
//!   monomials P_i (n_i × m) of y = (x_j − x_i)/h of degree ≤ k over the neighbours of i,
//!   P_iᵀ a^d_i = V_i c_d with c_d = ∂_d of those monomials at x_i (e_{1+d}/h). Each row
//!   is changed alone, by the least change in the kernel metric Ω_i⁻¹
//!   (Ω_i = diag(W_ij / W(0))): a^d_i ← a^d_i + Ω_i P_i F_i (V_i c_d − P_iᵀ a^d_i),
//!   F_i = (P_iᵀ Ω_i P_i)⁻¹ ([`exact_rows`]). Where a cubic row is asked and the support
//!   holds no well-conditioned cubic fit, the row is made exact on P2.
//!
//! - The test gradient Â (applied to the test functions δ_j) has columns whose dual is
//!   exact on P_{k−1} at the constrained nodes j: with Q_j the monomials of
//!   (x_i − x_j)/h of degree ≤ k − 1 over the neighbours i of j (the lists are
//!   symmetric), Q_jᵀ â^d_·j = Γ_jd e_0 − V_j c_d. Each column is changed alone, the same
//!   way ([`exact_columns`]).
//!
//! For u ∈ P_k, V_i⁻¹ (A^d u)_i = ∂_d u(x_i), a polynomial of degree k − 1 that the test
//! gradient's dual integrates exactly, so K = Σ_d Â_dᵀ V⁻¹ A_d reproduces u at every
//! constrained node (the patch test of degree k). Both passes are parallel over the nodes,
//! with d·m (rows) and d·(1 + d (k − 1)) (columns) conditions per node.

use nalgebra::DVector;
use rayon::prelude::*;
use std::sync::Mutex;

use crate::correction2::{polynomial_fit, polynomial_terms, Fit};
use crate::csr::{Csr, CsrRef};
use crate::error::{CoreError, Result};
use crate::kernel::Kernel;

/// `values + ΩP F (target − Pᵀ values)`: the least change of `values` (n) in the metric
/// Ω⁻¹ after which Pᵀ values = target (m), written back into `values` (stride `stride`,
/// offset `component`).
fn meet(fit: &Fit, values: &mut [f64], stride: usize, component: usize, target: &[f64]) {
    let (n, m) = fit.p.shape();
    let mut residual = DVector::<f64>::from_column_slice(target);
    for a in 0..n {
        let v = values[a * stride + component];
        for b in 0..m {
            residual[b] -= fit.p[(a, b)] * v;
        }
    }
    let multipliers = &fit.f * residual;
    for a in 0..n {
        let mut change = 0.0;
        for b in 0..m {
            change += fit.op[(a, b)] * multipliers[b];
        }
        values[a * stride + component] += change;
    }
}

/// The nodes whose fit failed (with the first one's reason) as a `DegenerateNodes` error.
fn degenerate(operator: &'static str, failures: Mutex<Vec<(usize, String)>>) -> Result<()> {
    let mut failures = failures.into_inner().unwrap_or_else(|e| e.into_inner());
    if failures.is_empty() {
        return Ok(());
    }
    failures.sort_unstable_by_key(|f| f.0);
    let (first, detail) = failures[0].clone();
    Err(CoreError::DegenerateNodes {
        operator,
        nodes: failures.into_iter().map(|f| f.0).collect(),
        first,
        detail,
    })
}

/// The coefficients (nnz × D) with every row i made exact on P_`degree(i)` (1 to 3) for
/// the volumes `volumes`: Σ_j A^d_ij p(x_j) = V_i ∂_d p(x_i) for every p of degree ≤
/// `degree(i)`; a cubic row whose fit is singular or worse conditioned than
/// `max_condition` is made exact on P2. A node whose fit is degenerate otherwise is a
/// `DegenerateNodes` error naming all of them.
pub fn exact_rows<const D: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &Kernel,
    volumes: &[f64],
    coefficients: &[f64],
    degree: &(dyn Fn(usize) -> usize + Sync),
    max_condition: f64,
) -> Result<Vec<f64>> {
    let h = kernel.h();
    let mut out = coefficients.to_vec();
    let failures = Mutex::new(Vec::new());
    Csr::par_rows_mut(nbrs.offsets, &mut out, D, |i, row| {
        let degree = degree(i);
        let fit = polynomial_fit(points, nbrs.row(i), i, kernel, degree, max_condition);
        let fit = match fit {
            Err(_) if degree == 3 => {
                polynomial_fit(points, nbrs.row(i), i, kernel, 2, max_condition)
            }
            fit => fit,
        };
        match fit {
            Ok(fit) => {
                let m = fit.p.ncols();
                let mut target = vec![0.0; m];
                for d in 0..D {
                    target.fill(0.0);
                    target[1 + d] = volumes[i] / h;
                    meet(&fit, row, D, d, &target);
                }
            }
            Err(detail) => failures.lock().unwrap().push((i, detail)),
        }
    });
    degenerate("the rows of the local correction", failures)?;
    Ok(out)
}

/// For every stored pair p = (i, j), the position of (j, i): the permutation that
/// transposes an array aligned with symmetric neighbour lists (an involution). An
/// `InvalidArgument` error when a pair has no mirror.
pub fn transpose_slots(nbrs: CsrRef<'_>) -> Result<Vec<usize>> {
    let n = nbrs.n_rows();
    let rows: Vec<Result<Vec<usize>>> = (0..n)
        .into_par_iter()
        .map(|i| {
            nbrs.row(i)
                .iter()
                .map(|&j| {
                    let other = nbrs.row(j as usize);
                    let found = other
                        .binary_search(&(i as u32))
                        .ok()
                        .filter(|&s| other[s] == i as u32)
                        .or_else(|| other.iter().position(|&k| k == i as u32));
                    match found {
                        Some(s) => Ok(nbrs.offsets[j as usize] + s),
                        None => Err(CoreError::InvalidArgument {
                            argument: "neighbours",
                            message: format!(
                                "the lists are not symmetric: row {i} names node {j}, \
                                 row {j} does not name node {i}"
                            ),
                        }),
                    }
                })
                .collect()
        })
        .collect();
    let mut slots = Vec::with_capacity(nbrs.nnz());
    for row in rows {
        slots.extend(row?);
    }
    Ok(slots)
}

/// The coefficients (nnz × D) with the column of every constrained node j
/// (`constrained[j]`) changed so that its dual is exact on P_`degree` (0 or 1):
/// Σ_i Â^d_ij p(x_i) = Γ_jd p(x_j) − V_j ∂_d p(x_j) for every p of degree ≤ `degree`
/// (for degree 0, Σ_i Â^d_ij = Γ_jd: ∇̂*1 = 0). The other columns are kept. A
/// constrained node whose fit is singular or worse conditioned than `max_condition` is a
/// `DegenerateNodes` error naming all of them.
#[allow(clippy::too_many_arguments)]
pub fn exact_columns<const D: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &Kernel,
    volumes: &[f64],
    surface: &[[f64; D]],
    constrained: &[bool],
    coefficients: &[f64],
    degree: usize,
    max_condition: f64,
) -> Result<Vec<f64>> {
    let h = kernel.h();
    let m = polynomial_terms(D, degree);
    let mirror = transpose_slots(nbrs)?;
    // column j's values and changes in the order of row j's list (the transposed layout)
    let mut change = vec![0.0; coefficients.len()];
    let failures = Mutex::new(Vec::new());
    Csr::par_rows_mut(nbrs.offsets, &mut change, D, |j, column| {
        if !constrained[j] {
            return;
        }
        let fit = match polynomial_fit(points, nbrs.row(j), j, kernel, degree, max_condition) {
            Ok(fit) => fit,
            Err(detail) => {
                failures.lock().unwrap().push((j, detail));
                return;
            }
        };
        let base = nbrs.offsets[j];
        for (a, value) in column.iter_mut().enumerate() {
            *value = coefficients[mirror[base + a / D] * D + a % D];
        }
        let start = column.to_vec();
        let mut target = vec![0.0; m];
        for d in 0..D {
            target.fill(0.0);
            target[0] = surface[j][d];
            if degree >= 1 {
                target[1 + d] = -volumes[j] / h;
            }
            meet(&fit, column, D, d, &target);
        }
        for (value, old) in column.iter_mut().zip(start) {
            *value -= old;
        }
    });
    degenerate("the columns of the local correction", failures)?;
    let mut out = coefficients.to_vec();
    out.par_chunks_mut(D).enumerate().for_each(|(q, entry)| {
        let back = mirror[q] * D;
        for d in 0..D {
            entry[d] += change[back + d];
        }
    });
    Ok(out)
}

/// The quadratic-fit residual stabilisation of every node: G_i = Ω_i P_i L_i (n_i × m,
/// row-major, F_i = L_i L_iᵀ), the kernel weights ω_i (n_i) and the weight
/// c_i = V_i / (h² Σ_j ω_ij), so that Π_i = Ω_i − G_i G_iᵀ and
///
///   E_s(u) = Σ_i c_i u_iᵀ Π_i u_i = Σ_i c_i Σ_j ω_ij (u_j − q_i(x_j))²,
///
/// q_i the kernel-weighted quadratic least-squares fit of u over the support of i
/// (u_i here: the values on the support). E_s vanishes on quadratics, is positive on
/// whatever a quadratic does not fit, and couples no nodes that a support does not hold
/// together: its matrix has the pattern of the nodal Laplacian.
pub struct FitStabilisation {
    offsets: Vec<usize>,
    factors: Vec<f64>,
    weights: Vec<f64>,
    scale: Vec<f64>,
    terms: usize,
}

/// [`FitStabilisation`] of every node; a node without a well-conditioned quadratic fit is
/// a `DegenerateNodes` error naming all of them.
pub fn fit_stabilisation<const D: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &Kernel,
    volumes: &[f64],
    max_condition: f64,
) -> Result<FitStabilisation> {
    let h = kernel.h();
    let m = polynomial_terms(D, 2);
    let n = points.len();
    let failures = Mutex::new(Vec::new());
    let mut factors = vec![0.0; nbrs.nnz() * m];
    let mut weights = vec![0.0; nbrs.nnz()];
    Csr::par_rows_mut(nbrs.offsets, &mut factors, m, |i, out| {
        let fit = polynomial_fit(points, nbrs.row(i), i, kernel, 2, max_condition);
        let lower = fit
            .as_ref()
            .ok()
            .and_then(|fit| fit.f.clone().cholesky().map(|c| c.l()));
        match (fit, lower) {
            (Ok(fit), Some(lower)) => {
                let g = &fit.op * lower;
                for a in 0..g.nrows() {
                    for b in 0..m {
                        out[a * m + b] = g[(a, b)];
                    }
                }
            }
            (Err(detail), _) => failures.lock().unwrap().push((i, detail)),
            (Ok(_), None) => failures.lock().unwrap().push((
                i,
                "the inverse moment matrix is not positive definite".into(),
            )),
        }
    });
    degenerate("the fit stabilisation", failures)?;
    let w0 = kernel.value_r2(0.0);
    Csr::par_rows_mut(nbrs.offsets, &mut weights, 1, |i, out| {
        for (w, &j) in out.iter_mut().zip(nbrs.row(i)) {
            let r2: f64 = (0..D)
                .map(|d| (points[j as usize][d] - points[i][d]).powi(2))
                .sum();
            *w = kernel.value_r2(r2) / w0;
        }
    });
    let scale = (0..n)
        .into_par_iter()
        .map(|i| {
            let total: f64 = weights[nbrs.offsets[i]..nbrs.offsets[i + 1]].iter().sum();
            volumes[i] / (h * h * total)
        })
        .collect();
    Ok(FitStabilisation {
        offsets: nbrs.offsets.to_vec(),
        factors,
        weights,
        scale,
        terms: m,
    })
}

impl FitStabilisation {
    /// c_i Π_i[s, t] of node i at the slots s, t of its support.
    #[inline]
    fn entry(&self, i: usize, s: usize, t: usize) -> f64 {
        let (m, base) = (self.terms, self.offsets[i]);
        let gs = &self.factors[(base + s) * m..][..m];
        let gt = &self.factors[(base + t) * m..][..m];
        let dot: f64 = gs.iter().zip(gt).map(|(a, b)| a * b).sum();
        let own = if s == t { self.weights[base + s] } else { 0.0 };
        self.scale[i] * (own - dot)
    }
}

/// The nodal diffusion matrix K = Σ_d (Â^d)ᵀ V⁻¹ A^d + α H_s (N × N, rows sorted) of a
/// trial gradient A and a test gradient Â (both (nnz × D) on symmetric lists), with the
/// fit stabilisation H_s = ∇²E_s of [`FitStabilisation`] when given:
///
///   K_kl = Σ_{i ∋ k, l} ( Σ_d Â^d_ik A^d_il / V_i + α c_i Π_i[k, l] ),
///
/// a sum over the supports holding both k and l: the pattern of nodes within two
/// supports of each other. Row k gathers over the supports i ∋ k.
pub fn diffusion_matrix<const D: usize>(
    nbrs: CsrRef<'_>,
    trial: &[f64],
    test: &[f64],
    volumes: &[f64],
    stabilisation: Option<(&FitStabilisation, f64)>,
) -> Result<(Csr, Vec<f64>)> {
    let n = nbrs.n_rows();
    let mirror = transpose_slots(nbrs)?;
    let chunk = (n / (rayon::current_num_threads() * 32)).max(16);
    let rows: Vec<usize> = (0..n).collect();
    let parts: Vec<(Vec<usize>, Vec<u32>, Vec<f64>)> = rows
        .par_chunks(chunk)
        .map(|chunk_rows| {
            let mut local = vec![u32::MAX; n];
            let mut touched: Vec<u32> = Vec::new();
            let mut acc: Vec<f64> = Vec::new();
            let (mut counts, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
            for &k in chunk_rows {
                for (p, _) in nbrs.row(k).iter().enumerate() {
                    // the support i holds k at slot s: entry (i, k) is the mirror of (k, i)
                    let q = mirror[nbrs.offsets[k] + p];
                    let i = nbrs.row(k)[p] as usize;
                    let base = nbrs.offsets[i];
                    let s = q - base;
                    let tk = &test[q * D..][..D];
                    for (t, &l) in nbrs.row(i).iter().enumerate() {
                        let al = &trial[(base + t) * D..][..D];
                        let mut value = (0..D).map(|d| tk[d] * al[d]).sum::<f64>() / volumes[i];
                        if let Some((blocks, alpha)) = stabilisation {
                            value += alpha * blocks.entry(i, s, t);
                        }
                        if local[l as usize] == u32::MAX {
                            local[l as usize] = touched.len() as u32;
                            touched.push(l);
                            acc.push(0.0);
                        }
                        acc[local[l as usize] as usize] += value;
                    }
                }
                let mut order: Vec<(u32, usize)> = touched
                    .iter()
                    .enumerate()
                    .map(|(slot, &l)| (l, slot))
                    .collect();
                order.sort_unstable();
                counts.push(order.len());
                for &(l, slot) in &order {
                    cols.push(l);
                    vals.push(acc[slot]);
                }
                for &l in &touched {
                    local[l as usize] = u32::MAX;
                }
                touched.clear();
                acc.clear();
            }
            (counts, cols, vals)
        })
        .collect();
    Ok(Csr::from_parts(parts))
}
