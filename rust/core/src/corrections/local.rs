//! The local corrections: compatibility without a global system, by giving the weak form
//! two gradients (Petrov–Galerkin, docs/theory.md §10).
//!
//! - The trial gradient A (applied to u) has rows exact on P_k: at every node i, for the
//!   monomials P_i (n_i × m) of y = (x_j − x_i)/h of degree ≤ k over the neighbours of i,
//!   P_iᵀ a^d_i = V_i c_d with c_d = ∂_d of those monomials at x_i (e_{1+d}/h). Each row
//!   is changed alone, by the least change in the kernel metric Ω_i⁻¹
//!   (Ω_i = diag(W_ij / W(0))): a^d_i ← a^d_i + Ω_i P_i F_i (V_i c_d − P_iᵀ a^d_i),
//!   F_i = (P_iᵀ Ω_i P_i)⁻¹ ([`exact_rows`]).
//!
//! - The test gradient Â (applied to the test functions δ_j) has columns whose dual is
//!   exact on P_{k−1} at the constrained nodes j: with Q_j the monomials of
//!   (x_i − x_j)/h of degree ≤ k − 1 over the neighbours i of j (the lists are
//!   symmetric), Q_jᵀ â^d_·j = Γ_jd e_0 − V_j c_d. Each column is changed alone, the same
//!   way ([`exact_columns`]).
//!
//!   For u ∈ P_k, V_i⁻¹ (A^d u)_i = ∂_d u(x_i), a polynomial of degree k − 1 that the
//!   test gradient's dual integrates exactly, so K = Σ_d Â_dᵀ V⁻¹ A_d reproduces u at
//!   every constrained node (the patch test of degree k).
//!
//! - Or the test columns make the rows of K exact on P_k directly, whatever the trial
//!   rows (exact on P1): (K q)_j = −V_j Δq(x_j) for the monomials q of degree ≤ k
//!   centred at x_j ([`laplacian_columns`]); the order-2 local correction, with k = 4 away
//!   from the walls and 3 at them.
//!
//! Every pass is parallel over the nodes, each node with its own small dense solve.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rayon::prelude::*;
use std::sync::Mutex;

use crate::corrections::order2::{polynomial_fit, polynomial_terms, Fit};
use crate::csr::{Csr, CsrRef};
use crate::error::{CoreError, Result};
use crate::operators::kernel::Kernel;
use crate::operators::stencil::Stencil;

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

/// The coefficients (nnz × D) with every row i made exact on P_`degree` (1 or 2) for
/// the volumes `volumes`: Σ_j A^d_ij p(x_j) = V_i ∂_d p(x_i) for every p of degree ≤
/// `degree`. A node whose fit is singular or worse conditioned than `max_condition` is
/// a `DegenerateNodes` error naming all of them.
pub fn exact_rows<const D: usize>(
    stencil: &Stencil<'_, D>,
    coefficients: &[f64],
    degree: usize,
    max_condition: f64,
) -> Result<Vec<f64>> {
    let Stencil {
        points,
        nbrs,
        kernel,
        volumes,
    } = *stencil;
    let h = kernel.h();
    let mut out = coefficients.to_vec();
    let failures = Mutex::new(Vec::new());
    Csr::par_rows_mut(nbrs.offsets, &mut out, D, |i, row| {
        match polynomial_fit(points, nbrs.row(i), i, kernel, degree, max_condition) {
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
pub fn exact_columns<const D: usize>(
    stencil: &Stencil<'_, D>,
    (surface, constrained): (&[[f64; D]], &[bool]),
    coefficients: &[f64],
    degree: usize,
    max_condition: f64,
) -> Result<Vec<f64>> {
    let Stencil {
        points,
        nbrs,
        kernel,
        volumes,
    } = *stencil;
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

/// The polynomial-fit residual stabilisation of every node: G_i = Ω_i^½ Q_i (n_i × m_i,
/// row-major, Ω_i^½ P_i = Q_i R_i), the kernel weights ω_i (n_i) and the weight
/// c_i = V_i / (h² Σ_j ω_ij), so that Π_i = Ω_i − G_i G_iᵀ and
///
///   E_s(u) = Σ_i c_i u_iᵀ Π_i u_i = Σ_i c_i Σ_j ω_ij (u_j − q_i(x_j))²,
///
/// q_i the kernel-weighted least-squares fit of degree k_i of u over the support of i
/// (u_i here: the values on the support). E_s vanishes on quadratics (every k_i ≥ 2),
/// its rows vanish on cubics where only cubic fits reach them, it is positive on
/// whatever the fits do not reproduce, and couples no nodes that a support does not hold
/// together: its matrix has the pattern of the nodal Laplacian.
pub struct FitStabilisation {
    nodes: Vec<NodeTerm>,
}

/// The term of one node in [`FitStabilisation`]: G (n_i × m row-major), ω (n_i), c_i and
/// the fit's degree (0 and empty where the node adds no term).
#[derive(Default)]
struct NodeTerm {
    degree: u8,
    terms: usize,
    block: Vec<f64>,
    weights: Vec<f64>,
    scale: f64,
}

/// The fit degrees asked of [`fit_stabilisation`]: `interior` at an interior node,
/// `wall` at a boundary node (both at least 2, so that E_s vanishes on quadratics).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FitDegrees {
    pub interior: usize,
    pub wall: usize,
}

/// The lowest fit degree of a stabilisation term: below it E_s would not vanish on
/// quadratics and the quadratic patch test would fail.
const LEAST_FIT_DEGREE: usize = 2;

/// [`FitStabilisation`] of every node, the fit of node i of degree `degrees.interior` or
/// `degrees.wall` (`boundary[i]`), lowered one degree at a time down to 2 where the fit
/// is singular, worse conditioned than `max_condition` or leaves no residual (n_i ≤ m).
/// A boundary node without a quadratic fit (a corner, a support in one face) adds no
/// term (degree 0); an interior node without one is a `DegenerateNodes` error naming all
/// of them.
pub fn fit_stabilisation<const D: usize>(
    stencil: &Stencil<'_, D>,
    boundary: &[bool],
    degrees: FitDegrees,
    max_condition: f64,
) -> Result<FitStabilisation> {
    let Stencil {
        points,
        nbrs,
        kernel,
        volumes,
    } = *stencil;
    let h = kernel.h();
    let n = points.len();
    let asked = |i: usize| {
        if boundary[i] {
            degrees.wall
        } else {
            degrees.interior
        }
    };
    let failures = Mutex::new(Vec::new());
    let nodes = (0..n)
        .into_par_iter()
        .map(|i| {
            let row = nbrs.row(i);
            match stabilisation_fit(points, row, i, kernel, asked(i), max_condition) {
                Ok((degree, fit)) => node_term(degree, &fit, volumes[i], h),
                Err(reason) => {
                    if !boundary[i] {
                        failures.lock().unwrap().push((i, reason));
                    }
                    NodeTerm::default()
                }
            }
        })
        .collect();
    degenerate("the fit stabilisation", failures)?;
    Ok(FitStabilisation { nodes })
}

/// The term of a node of volume `volume` from its fit of degree `degree`: G of
/// [`weighted_basis`], the fit's kernel weights ω (the first column of ΩP, P's being 1)
/// and c = V / (h² Σ_j ω_j).
fn node_term(degree: usize, fit: &Fit, volume: f64, h: f64) -> NodeTerm {
    let g = weighted_basis(fit);
    let m = g.ncols();
    let block = (0..g.nrows())
        .flat_map(|a| (0..m).map(move |b| (a, b)))
        .map(|(a, b)| g[(a, b)])
        .collect();
    let weights: Vec<f64> = (0..fit.op.nrows()).map(|a| fit.op[(a, 0)]).collect();
    let total: f64 = weights.iter().sum();
    NodeTerm {
        degree: degree as u8,
        terms: m,
        block,
        weights,
        scale: volume / (h * h * total),
    }
}

/// G = Ω^½ Q with Ω^½ P = Q R (thin QR, Q n × m): G Gᵀ = Ω P F Pᵀ Ω, F = (Pᵀ Ω P)⁻¹, so
/// that Π = Ω − G Gᵀ. The QR keeps Π p = 0 for every p of the fit's degree to rounding
/// even where the moment matrix is ill-conditioned (the Cholesky factor of F would lose
/// cond(F)·ε).
fn weighted_basis(fit: &Fit) -> DMatrix<f64> {
    // P's first column is 1, so ΩP's first column is ω
    let root: Vec<f64> = (0..fit.p.nrows()).map(|a| fit.op[(a, 0)].sqrt()).collect();
    let mut scaled = fit.p.clone();
    for (a, r) in root.iter().enumerate() {
        scaled.row_mut(a).scale_mut(*r);
    }
    let mut q = scaled.qr().q();
    for (a, r) in root.iter().enumerate() {
        q.row_mut(a).scale_mut(*r);
    }
    q
}

/// (k, the fit) of the highest degree k from `asked` down to [`LEAST_FIT_DEGREE`] that
/// is well conditioned and leaves a residual (n_i > m), or why none is.
fn stabilisation_fit<const D: usize>(
    points: &[[f64; D]],
    row: &[u32],
    i: usize,
    kernel: &Kernel,
    asked: usize,
    max_condition: f64,
) -> std::result::Result<(usize, Fit), String> {
    let mut reason = String::new();
    for degree in (LEAST_FIT_DEGREE..=asked.max(LEAST_FIT_DEGREE)).rev() {
        if row.len() <= polynomial_terms(D, degree) {
            reason = format!(
                "{} neighbour(s) leave no residual to a degree-{degree} fit in {D}D",
                row.len()
            );
            continue;
        }
        match polynomial_fit(points, row, i, kernel, degree, max_condition) {
            Ok(fit) => return Ok((degree, fit)),
            Err(detail) => reason = detail,
        }
    }
    Err(reason)
}

impl FitStabilisation {
    /// c_i Π_i[s, t] of node i at the slots s, t of its support (0 where i adds no term).
    #[inline]
    fn entry(&self, i: usize, s: usize, t: usize) -> f64 {
        let node = &self.nodes[i];
        let m = node.terms;
        if m == 0 {
            return 0.0;
        }
        let gs = &node.block[s * m..][..m];
        let gt = &node.block[t * m..][..m];
        let dot: f64 = gs.iter().zip(gt).map(|(a, b)| a * b).sum();
        let own = if s == t { node.weights[s] } else { 0.0 };
        node.scale * (own - dot)
    }

    /// The degree of every node's fit (0: the node adds no term).
    pub fn degrees(&self) -> Vec<u8> {
        self.nodes.iter().map(|node| node.degree).collect()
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

/// The exponents β of the monomials y^β of degree 0 ..= `degree` in D dimensions,
/// graded (degree 0 first).
fn exponents<const D: usize>(degree: usize) -> Vec<[usize; D]> {
    fn fill<const D: usize>(
        axis: usize,
        left: usize,
        current: &mut [usize; D],
        out: &mut Vec<[usize; D]>,
    ) {
        if axis == D - 1 {
            current[axis] = left;
            out.push(*current);
            return;
        }
        for k in (0..=left).rev() {
            current[axis] = k;
            fill(axis + 1, left - k, current, out);
        }
    }
    let mut out = Vec::new();
    for total in 0..=degree {
        fill(0, total, &mut [0; D], &mut out);
    }
    out
}

fn binomial(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

/// For every exponent p of `exponents`, the terms of the shift
/// ((y + s))^p = Σ_{β ≤ p} C(p, β) s^(p − β) y^β: (index of β, C(p, β), p − β).
fn shift_terms<const D: usize>(exponents: &[[usize; D]]) -> Vec<Vec<(usize, f64, [usize; D])>> {
    exponents
        .iter()
        .map(|p| {
            exponents
                .iter()
                .enumerate()
                .filter(|(_, b)| (0..D).all(|e| b[e] <= p[e]))
                .map(|(index, b)| {
                    let coefficient = (0..D).map(|e| binomial(p[e], b[e])).product();
                    let mut rest = [0; D];
                    for e in 0..D {
                        rest[e] = p[e] - b[e];
                    }
                    (index, coefficient, rest)
                })
                .collect()
        })
        .collect()
}

/// The powers y_e^t of every coordinate for t ≤ `top` (≤ MAX_LAPLACIAN_DEGREE): row t.
fn coordinate_powers<const D: usize>(
    y: &[f64; D],
    top: usize,
) -> [[f64; D]; MAX_LAPLACIAN_DEGREE + 1] {
    let mut powers = [[1.0; D]; MAX_LAPLACIAN_DEGREE + 1];
    for t in 1..=top {
        for e in 0..D {
            powers[t][e] = powers[t - 1][e] * y[e];
        }
    }
    powers
}

/// y^β for every exponent of `exponents` (of degree ≤ MAX_LAPLACIAN_DEGREE).
fn monomial_values<const D: usize>(y: &[f64; D], exponents: &[[usize; D]], out: &mut [f64]) {
    let top = exponents.last().map_or(0, |b| b.iter().sum());
    let powers = coordinate_powers(y, top);
    for (value, b) in out.iter_mut().zip(exponents) {
        *value = (0..D).map(|e| powers[b[e]][e]).product();
    }
}

/// The highest degree of the nodal Laplacian's rows [`laplacian_columns`] makes exact.
pub const MAX_LAPLACIAN_DEGREE: usize = 4;

/// The degrees of the nodal Laplacian's rows asked of [`laplacian_columns`]: `interior`
/// at a node whose support holds no boundary node, `wall` at one whose support does, and
/// `least`, the degree below which no row is lowered when its fit is ill-conditioned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LaplacianDegrees {
    pub interior: usize,
    pub wall: usize,
    pub least: usize,
}

/// The test coefficients Â (nnz × D) whose column at every constrained node j makes the
/// row j of the nodal Laplacian K = Σ_d (Â^d)ᵀ V⁻¹ A^d exact on P_k:
///
///   Σ_i Σ_d Â^d_ij g^d_i(q) = −V_j Δq(x_j)  for q = ((x − x_j)/h)^p, 1 ≤ |p| ≤ k,
///
/// with g^d_i(q) = V_i⁻¹ Σ_l A^d_il q(x_l) the trial gradient of q at i (computed from
/// the moments V_i⁻¹ Σ_l A^d_il ((x_l − x_i)/h)^β of the trial rows and the shift to x_j).
/// The trial rows must be exact on P1 (then q = 1 needs no condition). Each column is
/// changed alone, by the least change in the kernel metric Ω⁻¹ over its D·n_j entries:
/// Â_j ← Â_j + Ω C_jᵀ (C_j Ω C_jᵀ)⁻¹ (t_j − C_j Â_j). k is `degrees.interior`, or
/// `degrees.wall` where the support of j holds a node that is not constrained; where the
/// conditions' matrix C_j Ω C_jᵀ (scaled to a unit diagonal) is singular or worse
/// conditioned than `max_condition`, k is lowered one degree at a time down to
/// `degrees.least`, below which the node is a `DegenerateNodes` error. Returns Â and the
/// degree k of every node (0 where not constrained).
pub fn laplacian_columns<const D: usize>(
    stencil: &Stencil<'_, D>,
    constrained: &[bool],
    trial: &[f64],
    degrees: LaplacianDegrees,
    max_condition: f64,
) -> Result<(Vec<f64>, Vec<u8>)> {
    let Stencil {
        points,
        nbrs,
        kernel,
        volumes,
    } = *stencil;
    let h = kernel.h();
    let w0 = kernel.value_r2(0.0);
    let top = degrees.interior.max(degrees.wall);
    let all = exponents::<D>(top);
    let shifts = shift_terms(&all);
    let terms = all.len();
    let n = nbrs.n_rows();
    // moments[(i D + d) terms + β] = V_i⁻¹ Σ_l A^d_il ((x_l − x_i)/h)^β
    let mut moments = vec![0.0; n * D * terms];
    moments
        .par_chunks_mut(D * terms)
        .enumerate()
        .for_each(|(i, out)| {
            let mut mono = vec![0.0; terms];
            for (slot, &l) in nbrs.row(i).iter().enumerate() {
                let mut y = [0.0; D];
                for e in 0..D {
                    y[e] = (points[l as usize][e] - points[i][e]) / h;
                }
                monomial_values(&y, &all, &mut mono);
                for d in 0..D {
                    let a = trial[(nbrs.offsets[i] + slot) * D + d] / volumes[i];
                    for (m, value) in mono.iter().enumerate() {
                        out[d * terms + m] += a * value;
                    }
                }
            }
        });
    let mirror = transpose_slots(nbrs)?;
    let mut change = vec![0.0; trial.len()];
    let failures = Mutex::new(Vec::new());
    let lowered = Mutex::new(Vec::new());
    let asked = |j: usize| {
        if nbrs.row(j).iter().any(|&i| !constrained[i as usize]) {
            degrees.wall
        } else {
            degrees.interior
        }
    };
    Csr::par_rows_mut(nbrs.offsets, &mut change, D, |j, column| {
        if !constrained[j] {
            return;
        }
        let row = nbrs.row(j);
        let base = nbrs.offsets[j];
        let start: Vec<f64> = (0..row.len() * D)
            .map(|a| trial[mirror[base + a / D] * D + a % D])
            .collect();
        let omega: Vec<f64> = row
            .iter()
            .map(|&i| {
                let r2: f64 = (0..D)
                    .map(|e| (points[i as usize][e] - points[j][e]).powi(2))
                    .sum();
                kernel.value_r2(r2) / w0
            })
            .collect();
        let conditions = ColumnConditions {
            points,
            moments: &moments,
            exponents: &all,
            shifts: &shifts,
            h,
        };
        let first = asked(j);
        let mut degree = first;
        loop {
            match conditions.least_change(
                (row, j),
                (&start, &omega),
                volumes[j],
                degree,
                max_condition,
            ) {
                Ok(delta) => {
                    column.copy_from_slice(&delta);
                    if degree < first {
                        lowered.lock().unwrap().push((j, degree as u8));
                    }
                    return;
                }
                Err(detail) if degree <= degrees.least => {
                    failures.lock().unwrap().push((j, detail));
                    return;
                }
                Err(_) => degree -= 1,
            }
        }
    });
    degenerate("the columns of the local correction", failures)?;
    let mut reached: Vec<u8> = (0..n)
        .map(|j| if constrained[j] { asked(j) as u8 } else { 0 })
        .collect();
    for (j, degree) in lowered.into_inner().unwrap_or_else(|e| e.into_inner()) {
        reached[j] = degree;
    }
    let mut out = trial.to_vec();
    out.par_chunks_mut(D).enumerate().for_each(|(q, entry)| {
        let back = mirror[q] * D;
        for d in 0..D {
            entry[d] += change[back + d];
        }
    });
    Ok((out, reached))
}

/// What the column conditions of [`laplacian_columns`] are made of: the trial rows'
/// moments (N·D × |exponents|), the exponents up to the highest degree and their shifts.
struct ColumnConditions<'a, const D: usize> {
    points: &'a [[f64; D]],
    moments: &'a [f64],
    exponents: &'a [[usize; D]],
    shifts: &'a [Vec<(usize, f64, [usize; D])>],
    h: f64,
}

impl<const D: usize> ColumnConditions<'_, D> {
    /// C_j (m × D·n_j, layout a·D + d): entry (p, (a, d)) = g^d_i(((x − x_j)/h)^p) for the
    /// neighbour i = row[a], by the shift of the moments of row i from x_i to x_j.
    fn matrix(&self, row: &[u32], j: usize, conditions: &[usize]) -> DMatrix<f64> {
        let terms = self.exponents.len();
        let top = self.exponents.last().map_or(0, |b| b.iter().sum::<usize>());
        let mut c = DMatrix::<f64>::zeros(conditions.len(), row.len() * D);
        for (a, &i) in row.iter().enumerate() {
            let i = i as usize;
            let y: [f64; D] =
                std::array::from_fn(|e| (self.points[i][e] - self.points[j][e]) / self.h);
            let powers = coordinate_powers(&y, top);
            for (q, &p) in conditions.iter().enumerate() {
                let mut g = [0.0; D];
                for &(b, coefficient, rest) in &self.shifts[p] {
                    let mut shift = coefficient;
                    for e in 0..D {
                        shift *= powers[rest[e]][e];
                    }
                    for (d, value) in g.iter_mut().enumerate() {
                        *value += shift * self.moments[(i * D + d) * terms + b];
                    }
                }
                for (d, value) in g.into_iter().enumerate() {
                    c[(q, a * D + d)] = value;
                }
            }
        }
        c
    }

    /// The least change (metric Ω⁻¹) of column j, `start` (D·n_j), after which
    /// C_j Â_j = t_j on P_`degree`, t = −V_j Δq(x_j) (−2 V_j / h² for the pure squares):
    /// the change (D·n_j), or why the conditions are degenerate.
    fn least_change(
        &self,
        (row, j): (&[u32], usize),
        (start, omega): (&[f64], &[f64]),
        volume: f64,
        degree: usize,
        max_condition: f64,
    ) -> std::result::Result<Vec<f64>, String> {
        let conditions: Vec<usize> = (0..self.exponents.len())
            .filter(|&p| (1..=degree).contains(&self.exponents[p].iter().sum::<usize>()))
            .collect();
        let m = conditions.len();
        if row.len() * D < m {
            return Err(format!(
                "{} neighbour(s), too few for the {m} conditions of a Laplacian exact on                  P{degree} in {D}D",
                row.len()
            ));
        }
        let c = self.matrix(row, j, &conditions);
        let weight = |col: usize| omega[col / D];
        let mut target = DVector::<f64>::zeros(m);
        for (q, &p) in conditions.iter().enumerate() {
            let b = &self.exponents[p];
            if b.iter().sum::<usize>() == 2 && b.contains(&2) {
                target[q] = -2.0 * volume / (self.h * self.h);
            }
        }
        let residual = target - &c * DVector::from_column_slice(start);
        let mut weighted = c.clone();
        for col in 0..weighted.ncols() {
            let w = weight(col);
            weighted.column_mut(col).scale_mut(w);
        }
        let gram = &weighted * c.transpose();
        let scale: Vec<f64> = (0..m).map(|q| gram[(q, q)].max(0.0).sqrt()).collect();
        if scale.iter().any(|&s| s.is_nan() || s <= 0.0) {
            return Err(format!(
                "a condition of the Laplacian exact on P{degree} is void over its {}                  neighbours",
                row.len()
            ));
        }
        let scaled = DMatrix::from_fn(m, m, |a, b| gram[(a, b)] / (scale[a] * scale[b]));
        let eigen = SymmetricEigen::new(scaled);
        let (low, high) = eigen
            .eigenvalues
            .iter()
            .fold((f64::INFINITY, 0.0_f64), |(lo, hi), &e| {
                (lo.min(e), hi.max(e))
            });
        if low.is_nan() || low <= 0.0 || high > max_condition * low {
            return Err(format!(
                "the conditions of a Laplacian exact on P{degree} over its {} neighbours \
                 have condition number {:.3e} (its neighbours lie too close to a curve or \
                 surface of that degree)",
                row.len(),
                high / low.max(f64::MIN_POSITIVE)
            ));
        }
        // y = G⁻¹ r with G = Σ (Σ⁻¹ G Σ⁻¹) Σ: y = Σ⁻¹ E Λ⁻¹ Eᵀ Σ⁻¹ r
        let mut rhs = residual;
        for q in 0..m {
            rhs[q] /= scale[q];
        }
        let mut y = &eigen.eigenvectors
            * DMatrix::from_diagonal(&eigen.eigenvalues.map(|e| 1.0 / e))
            * (eigen.eigenvectors.transpose() * rhs);
        for q in 0..m {
            y[q] /= scale[q];
        }
        Ok((weighted.transpose() * y).iter().copied().collect())
    }
}
