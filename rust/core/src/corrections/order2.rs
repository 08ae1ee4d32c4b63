//! The order-2 least-norm correction: a gradient whose rows are exact for quadratic
//! fields and whose dual is exact for linear fields on the constrained nodes, with the
//! nodal volumes as unknowns too.
//!
//! Rows (every node i, every p ∈ P2): Σ_j A^d_ij p(x_j) = V_i ∂_d p(x_i). With the
//! monomials P_i (n_i × m, m = 1 + D + D(D+1)/2) of y = (x_j − x_i)/h at the neighbours of
//! i, c_d = ∂_d of those monomials at x_i (e_{1+d}/h), and the kernel metric
//! Ω_i = diag(W_ij / W(0)), the row constraint reads P_iᵀ a^d_i = V_i c_d. Its solutions
//! are a^d_i = V_i g^d_i + z with
//!
//! - g^d_i = Ω_i P_i F_i c_d, F_i = (P_iᵀ Ω_i P_i)⁻¹: the gradient of the kernel-weighted
//!   quadratic least-squares fit (quadratic MLS), the start of the correction;
//! - z ∈ null(P_iᵀ); the least change in the metric Ω⁻¹ that moves a row by t is
//!   z = Π_i t with Π_i = Ω_i − Ω_i P_i F_i P_iᵀ Ω_i ([`QuadraticBlocks`]).
//!
//! The row constraints are so eliminated node by node. The dual constraints, on each
//! constrained node j, component d and p ∈ P1 centred at x_j (1, (x − x_j)_m / h):
//! Σ_i A^d_ij p(x_i) + V_j ∂_d p(x_j) = Γ_jd p(x_j); they are (d + 1) d per node, linear
//! in the changes (ΔV, z) jointly. Unknown k = (j d + d) (d + 1) + p, in the order of the
//! constrained nodes. The least change, with ‖z‖²_{Ω⁻¹} + Σ_i ω_i ΔV_i² as the norm
//! (ω_i = (1 + κ) ‖g_i‖²_{Ω⁻¹}; as ΔA_i = ΔV_i g_i + z with g_i ⊥ z in the metric, that
//! is Σ_i ‖ΔA_i‖²_{Ω⁻¹} + κ ‖g_i‖²_{Ω⁻¹} ΔV_i²), is
//!
//!   S y = r,  S = J_A Π J_Aᵀ + J_V ω⁻¹ J_Vᵀ  ([`system`]),
//!   t^d_ij = Σ_p p_j(x_i) y_(j,d,p),  ΔV_i = (J_Vᵀ y)_i / ω_i,
//!   A^d_i = (V_i + ΔV_i) g^d_i + Π_i t^d_i  ([`apply`]),
//!
//! where J_A maps a change of the coefficients onto the dual constraints (entry (i, j) of
//! component d enters constraint (j, d, p) with weight p_j(x_i)) and J_V the change of
//! the volumes: ΔV_i moves row i along g_i and enters its own constraints (i, d, 1 + d)
//! with weight 1/h.

use nalgebra::{DMatrix, SymmetricEigen};
use rayon::prelude::*;

use crate::csr::{Csr, CsrRef};
use crate::error::{CoreError, Result};
use crate::operators::kernel::Kernel;
use crate::operators::stencil::StencilArrays;

/// The number of monomials of degree ≤ 2 in `d` dimensions.
pub const fn quadratic_terms(d: usize) -> usize {
    1 + d + d * (d + 1) / 2
}

/// The monomials 1, y_a, y_a y_b (a ≤ b) of y, then y_a y_b y_c (a ≤ b ≤ c) if `out`
/// has room for the cubic ones.
fn monomials<const D: usize>(y: &[f64; D], out: &mut [f64]) {
    out[0] = 1.0;
    out[1..=D].copy_from_slice(y);
    let mut k = D + 1;
    for a in 0..D {
        for b in a..D {
            out[k] = y[a] * y[b];
            k += 1;
        }
    }
    if out.len() < polynomial_terms(D, 3) {
        return;
    }
    for a in 0..D {
        for b in a..D {
            for c in b..D {
                out[k] = y[a] * y[b] * y[c];
                k += 1;
            }
        }
    }
}

/// The local pieces of every row: the quadratic stencils g_i, the blocks Π_i and
/// ‖g_i‖²_{Ω⁻¹} = Σ_d c_dᵀ F_i c_d.
pub struct QuadraticBlocks {
    /// g^d_ij, (nnz × D), aligned with the neighbour lists.
    pub stencils: Vec<f64>,
    /// `offsets[i]` is where Π_i (n_i × n_i, row-major) starts in `projectors`.
    pub offsets: Vec<usize>,
    pub projectors: Vec<f64>,
    /// ‖g_i‖²_{Ω⁻¹} (N).
    pub stencil_norms: Vec<f64>,
}

impl QuadraticBlocks {
    fn projector(&self, i: usize) -> &[f64] {
        &self.projectors[self.offsets[i]..self.offsets[i + 1]]
    }
}

/// What one node's fit gives: its stencil (n_i × D), Π_i (n_i²) and ‖g_i‖².
type NodeFit = (Vec<f64>, Vec<f64>, f64);

/// The number of monomials of degree ≤ `degree` (0 to 3) in `d` dimensions.
pub const fn polynomial_terms(d: usize, degree: usize) -> usize {
    match degree {
        0 => 1,
        1 => 1 + d,
        2 => quadratic_terms(d),
        _ => quadratic_terms(d) + d * (d + 1) * (d + 2) / 6,
    }
}

/// A kernel-weighted least-squares fit at a node over its neighbours: the monomials P
/// (n × m) of y = (x_j − x_i)/h, ΩP and F = (Pᵀ Ω P)⁻¹ (m × m).
pub(crate) struct Fit {
    pub p: DMatrix<f64>,
    pub op: DMatrix<f64>,
    pub f: DMatrix<f64>,
}

const FIT_NAMES: [&str; 4] = ["constant", "linear", "quadratic", "cubic"];

/// The kernel-weighted fit of degree `degree` (0 to 3) at node i over `row`, or why
/// it is degenerate: fewer neighbours than monomials, or a moment matrix Pᵀ Ω P whose
/// condition number exceeds `max_condition`.
pub(crate) fn polynomial_fit<const D: usize>(
    points: &[[f64; D]],
    row: &[u32],
    i: usize,
    kernel: &Kernel,
    degree: usize,
    max_condition: f64,
) -> std::result::Result<Fit, String> {
    let m = polynomial_terms(D, degree);
    let n = row.len();
    let name = FIT_NAMES[degree.min(3)];
    if n < m {
        return Err(format!(
            "{n} neighbour(s), a {name} fit in {D}D needs at least {m}"
        ));
    }
    let h = kernel.h();
    let w0 = kernel.value_r2(0.0);
    let mut p = DMatrix::<f64>::zeros(n, m);
    let mut omega = vec![0.0; n];
    let mut mono = vec![0.0; polynomial_terms(D, degree.max(2))];
    for (a, &j) in row.iter().enumerate() {
        let xj = &points[j as usize];
        let mut y = [0.0; D];
        let mut r2 = 0.0;
        for d in 0..D {
            let delta = xj[d] - points[i][d];
            y[d] = delta / h;
            r2 += delta * delta;
        }
        omega[a] = kernel.value_r2(r2) / w0;
        monomials(&y, &mut mono);
        for b in 0..m {
            p[(a, b)] = mono[b];
        }
    }
    let mut op = p.clone();
    for a in 0..n {
        for b in 0..m {
            op[(a, b)] *= omega[a];
        }
    }
    let moments = p.transpose() * &op;
    let eigen = SymmetricEigen::new(moments);
    let (low, high) = eigen
        .eigenvalues
        .iter()
        .fold((f64::INFINITY, 0.0_f64), |(lo, hi), &e| {
            (lo.min(e), hi.max(e))
        });
    if low.is_nan() || low <= 0.0 || high > max_condition * low {
        let cause = match degree {
            0 => "its neighbours carry no weight",
            1 => "its neighbours lie too close to a line or plane",
            2 => "its neighbours lie too close to a conic",
            _ => "its neighbours lie too close to a cubic curve or surface",
        };
        return Err(format!(
            "the moment matrix of the {name} fit over its {n} neighbours has condition \
             number {:.3e} ({cause})",
            high / low.max(f64::MIN_POSITIVE)
        ));
    }
    let inverse_eigen = eigen.eigenvalues.map(|e| 1.0 / e);
    let f = &eigen.eigenvectors
        * DMatrix::from_diagonal(&inverse_eigen)
        * eigen.eigenvectors.transpose();
    Ok(Fit { p, op, f })
}

/// The kernel-weighted quadratic fit at node i: the weighted monomials ΩP (n_i × m) and
/// F = (Pᵀ Ω P)⁻¹ (m × m), or why it is degenerate.
fn quadratic_fit<const D: usize>(
    points: &[[f64; D]],
    row: &[u32],
    i: usize,
    kernel: &Kernel,
    max_condition: f64,
) -> std::result::Result<(DMatrix<f64>, DMatrix<f64>), String> {
    let fit = polynomial_fit(points, row, i, kernel, 2, max_condition)?;
    Ok((fit.op, fit.f))
}

/// The stencil g^d_ij = (ΩP F)_{j, 1+d} / h (n_i × D, row-major) of a fit.
fn fit_stencil<const D: usize>(opf: &DMatrix<f64>, h: f64) -> Vec<f64> {
    let n = opf.nrows();
    let mut stencil = vec![0.0; n * D];
    for a in 0..n {
        for d in 0..D {
            stencil[a * D + d] = opf[(a, 1 + d)] / h;
        }
    }
    stencil
}

/// The stencil, the projector Π_i = Ω − ΩP F (ΩP)ᵀ and ‖g_i‖² of node i's fit.
fn node_fit<const D: usize>(
    points: &[[f64; D]],
    row: &[u32],
    i: usize,
    kernel: &Kernel,
    max_condition: f64,
) -> std::result::Result<NodeFit, String> {
    let (op, f) = quadratic_fit(points, row, i, kernel, max_condition)?;
    let (n, m) = op.shape();
    let h = kernel.h();
    let opf = &op * &f;
    let stencil = fit_stencil::<D>(&opf, h);
    let mut projector = vec![0.0; n * n];
    for a in 0..n {
        // Ω_aa is the weight of neighbour a: ΩP's constant column
        let omega = op[(a, 0)];
        for b in 0..n {
            let mut s = 0.0;
            for k in 0..m {
                s += opf[(a, k)] * op[(b, k)];
            }
            projector[a * n + b] = if a == b { omega - s } else { -s };
        }
    }
    let norm = (0..D).map(|d| f[(1 + d, 1 + d)]).sum::<f64>() / (h * h);
    Ok((stencil, projector, norm))
}

/// The quadratic MLS stencils g^d_ij (nnz × D) of every node whose fit exists, and
/// whether it does (N): rows of the nodes without a fit are zero.
pub fn quadratic_stencils<const D: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &Kernel,
    max_condition: f64,
) -> (Vec<f64>, Vec<bool>) {
    let n = points.len();
    let h = kernel.h();
    let fits: Vec<Option<Vec<f64>>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let (op, f) = quadratic_fit(points, nbrs.row(i), i, kernel, max_condition).ok()?;
            Some(fit_stencil::<D>(&(&op * &f), h))
        })
        .collect();
    let mut stencils = Vec::with_capacity(nbrs.nnz() * D);
    for (i, fit) in fits.iter().enumerate() {
        match fit {
            Some(stencil) => stencils.extend_from_slice(stencil),
            None => stencils.resize(stencils.len() + nbrs.row(i).len() * D, 0.0),
        }
    }
    (stencils, fits.iter().map(Option::is_some).collect())
}

/// [`QuadraticBlocks`] of every node; a node whose quadratic fit is singular or worse
/// conditioned than `max_condition` is a `DegenerateNodes` error naming all of them.
pub fn quadratic_blocks<const D: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &Kernel,
    max_condition: f64,
) -> Result<QuadraticBlocks> {
    let n = points.len();
    let fits: Vec<std::result::Result<NodeFit, String>> = (0..n)
        .into_par_iter()
        .map(|i| node_fit(points, nbrs.row(i), i, kernel, max_condition))
        .collect();
    let bad: Vec<usize> = (0..n).filter(|&i| fits[i].is_err()).collect();
    if let Some(&first) = bad.first() {
        let detail = fits[first].clone().err().unwrap_or_default();
        return Err(CoreError::DegenerateNodes {
            operator: "order-2 correction",
            nodes: bad,
            first,
            detail,
        });
    }
    let sizes: Vec<usize> = (0..n).map(|i| nbrs.row(i).len().pow(2)).collect();
    let offsets = Csr::offsets_from_counts(&sizes);
    let mut stencils = Vec::with_capacity(nbrs.nnz() * D);
    let mut projectors = Vec::with_capacity(offsets[n]);
    let mut stencil_norms = Vec::with_capacity(n);
    for (stencil, projector, norm) in fits.into_iter().flatten() {
        stencils.extend_from_slice(&stencil);
        projectors.extend_from_slice(&projector);
        stencil_norms.push(norm);
    }
    Ok(QuadraticBlocks {
        stencils,
        offsets,
        projectors,
        stencil_norms,
    })
}

/// The values p_j(x_i) of the P1 basis centred at x_j: 1, (x_i − x_j)_m / h.
#[inline]
fn dual_basis<const D: usize>(xi: &[f64; D], xj: &[f64; D], h: f64) -> [f64; 4] {
    let mut out = [1.0, 0.0, 0.0, 0.0];
    for m in 0..D {
        out[1 + m] = (xi[m] - xj[m]) / h;
    }
    out
}

/// The weights of J_V's column i at constraint node j (slot `s` of j in row i):
/// v[(d, p)] = p_j(x_i) g^d_i[s] + δ_ij δ_{p, 1+d} / h, in the order d (d + 1) + p.
#[inline]
fn volume_column<const D: usize>(
    basis: &[f64; 4],
    stencil: &[f64],
    own: bool,
    h: f64,
    out: &mut [f64],
) {
    for d in 0..D {
        for p in 0..=D {
            out[d * (D + 1) + p] = basis[p] * stencil[d];
        }
        if own {
            out[d * (D + 1) + 1 + d] += 1.0 / h;
        }
    }
}

/// The position of `j` in row `i`.
#[inline]
fn slot(row: &[u32], j: u32) -> usize {
    row.iter()
        .position(|&k| k == j)
        .expect("neighbour lists must be symmetric")
}

/// The constrained nodes of the order-2 correction and the weights of its volume term:
/// `index[j]` is the position of node j among the constrained ones (`u32::MAX` for a
/// free node), `weights` are the ω_i (N).
#[derive(Clone, Copy, Debug)]
pub struct Constrained<'a> {
    pub index: &'a [u32],
    pub weights: &'a [f64],
}

/// S = J_A Π J_Aᵀ + J_V ω⁻¹ J_Vᵀ over the `constrained` nodes, as a CSR of order
/// (constrained nodes) × D (D + 1) with sorted columns (symmetric, positive
/// semi-definite).
pub fn system<const D: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    blocks: &QuadraticBlocks,
    constrained: Constrained<'_>,
    h: f64,
) -> (Csr, Vec<f64>) {
    let Constrained {
        index,
        weights: volume_weights,
    } = constrained;
    let c = D * (D + 1);
    // one side of a pair in row i: node j at slot s, its P1 basis values p_j(x_i) and its
    // column of J_V
    let side = |i: usize, s: usize, j: usize| {
        let base = nbrs.offsets[i];
        let basis = dual_basis(&points[i], &points[j], h);
        let mut volume = [0.0; 12];
        let stencil = &blocks.stencils[(base + s) * D..(base + s + 1) * D];
        volume_column::<D>(&basis, stencil, i == j, h, &mut volume[..c]);
        (basis, volume)
    };
    type Side<'a> = (usize, &'a ([f64; 4], [f64; 12]));
    let pair = |i: usize, (s, (bj, vj)): Side<'_>, (t, (bk, vk)): Side<'_>, block: &mut [f64]| {
        let ni = nbrs.row(i).len();
        let wi = 1.0 / volume_weights[i];
        for a in 0..c {
            let va = vj[a] * wi;
            for b in 0..c {
                block[a * c + b] += va * vk[b];
            }
        }
        let pij = blocks.projector(i)[s * ni + t];
        for d in 0..D {
            for p in 0..=D {
                let row = (d * (D + 1) + p) * c + d * (D + 1);
                for q in 0..=D {
                    block[row + q] += pij * bj[p] * bk[q];
                }
            }
        }
    };
    assemble(nbrs, index, c, side, pair)
}

/// T = the block of J_A Π J_Aᵀ of one component (every component's is the same, and
/// J_A Π J_Aᵀ couples no two): T_{(j,p),(k,q)} = Σ_i Π_i[j, k] p_j(x_i) q_k(x_i), of order
/// (constrained nodes) × (D + 1), as [`system`] orders one component's unknowns. S is
/// I_D ⊗ T plus the volumes' term J_V ω⁻¹ J_Vᵀ, so T's factor preconditions S.
pub fn row_system<const D: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    blocks: &QuadraticBlocks,
    index: &[u32],
    h: f64,
) -> (Csr, Vec<f64>) {
    let c = D + 1;
    let side = |i: usize, _: usize, j: usize| dual_basis(&points[i], &points[j], h);
    let pair =
        |i: usize, (s, bj): (usize, &[f64; 4]), (t, bk): (usize, &[f64; 4]), block: &mut [f64]| {
            let ni = nbrs.row(i).len();
            let pij = blocks.projector(i)[s * ni + t];
            for p in 0..c {
                for q in 0..c {
                    block[p * c + q] += pij * bj[p] * bk[q];
                }
            }
        };
    assemble(nbrs, index, c, side, pair)
}

/// The symmetric CSR of a system of `c` unknowns per constrained node whose (j, k)
/// block sums `pair(i, (s, &side(i, s, j)), (t, &side(i, t, k)), block)` over the rows i
/// holding both j and k (at slots s and t); `side` is computed once per row and node of
/// the pair. Columns sorted.
fn assemble<S, F, G>(nbrs: CsrRef<'_>, index: &[u32], c: usize, side: F, pair: G) -> (Csr, Vec<f64>)
where
    F: Fn(usize, usize, usize) -> S + Sync,
    G: Fn(usize, (usize, &S), (usize, &S), &mut [f64]) + Sync,
{
    let n = index.len();
    let nodes: Vec<usize> = (0..n).filter(|&j| index[j] != u32::MAX).collect();
    let chunk = (nodes.len() / (rayon::current_num_threads() * 32)).max(16);
    let parts: Vec<(Vec<usize>, Vec<u32>, Vec<f64>)> = nodes
        .par_chunks(chunk)
        .map(|chunk_nodes| {
            let mut local = vec![u32::MAX; n];
            let mut touched: Vec<u32> = Vec::new();
            let mut acc: Vec<f64> = Vec::new();
            let (mut counts, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
            for &j in chunk_nodes {
                for &i in nbrs.row(j) {
                    let i = i as usize;
                    let row_i = nbrs.row(i);
                    let s = slot(row_i, j as u32);
                    let own = side(i, s, j);
                    for (t, &k) in row_i.iter().enumerate() {
                        let k_us = k as usize;
                        if index[k_us] == u32::MAX {
                            continue;
                        }
                        if local[k_us] == u32::MAX {
                            local[k_us] = touched.len() as u32;
                            touched.push(k);
                            acc.resize(acc.len() + c * c, 0.0);
                        }
                        let block = &mut acc[local[k_us] as usize * c * c..][..c * c];
                        pair(i, (s, &own), (t, &side(i, t, k_us)), block);
                    }
                }
                let mut order: Vec<(u32, usize)> = touched
                    .iter()
                    .enumerate()
                    .map(|(slot, &k)| (index[k as usize], slot))
                    .collect();
                order.sort_unstable();
                for a in 0..c {
                    counts.push(order.len() * c);
                    for &(kk, slot) in &order {
                        let block = &acc[slot * c * c..][..c * c];
                        for b in 0..c {
                            cols.push(kk * c as u32 + b as u32);
                            vals.push(block[a * c + b]);
                        }
                    }
                }
                for &k in &touched {
                    local[k as usize] = u32::MAX;
                }
                touched.clear();
                acc.clear();
            }
            (counts, cols, vals)
        })
        .collect();
    Csr::from_parts(parts)
}

/// The corrected coefficients (nnz × D) and volumes (N) for the multipliers `y`
/// (constrained nodes × D (D + 1), zero-based as in [`system`]) from the volumes
/// `volumes` of the start V g.
pub fn apply<const D: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    blocks: &QuadraticBlocks,
    constrained: Constrained<'_>,
    (volumes, y): (&[f64], &[f64]),
    h: f64,
) -> (Vec<f64>, Vec<f64>) {
    let Constrained {
        index,
        weights: volume_weights,
    } = constrained;
    let c = D * (D + 1);
    let n = points.len();
    let new_volumes: Vec<f64> = (0..n)
        .into_par_iter()
        .map(|i| {
            let base = nbrs.offsets[i];
            let t = multiplier_terms(points, nbrs.row(i), i, index, y, h);
            let stencil = &blocks.stencils[base * D..][..t.len()];
            let mut sum: f64 = stencil.iter().zip(&t).map(|(g, t)| g * t).sum();
            let k = index[i];
            if k != u32::MAX {
                let yi = &y[k as usize * c..][..c];
                sum += (0..D).map(|d| yi[d * (D + 1) + 1 + d]).sum::<f64>() / h;
            }
            volumes[i] + sum / volume_weights[i]
        })
        .collect();
    let mut coefficients = vec![0.0; nbrs.nnz() * D];
    Csr::par_rows_mut(nbrs.offsets, &mut coefficients, D, |i, out| {
        let m = nbrs.row(i).len();
        let base = nbrs.offsets[i];
        let t = multiplier_terms(points, nbrs.row(i), i, index, y, h);
        let pi = blocks.projector(i);
        for a in 0..m {
            for d in 0..D {
                let mut s = new_volumes[i] * blocks.stencils[(base + a) * D + d];
                for b in 0..m {
                    s += pi[a * m + b] * t[b * D + d];
                }
                out[a * D + d] = s;
            }
        }
    });
    (coefficients, new_volumes)
}

/// t_{a,d} = Σ_p p_j(x_i) y_{j,d,p} for the neighbours j = row[a] of node i that carry
/// dual constraints (zero for the others): the multipliers' pull on row i's entries,
/// (n_i × D, row-major).
fn multiplier_terms<const D: usize>(
    points: &[[f64; D]],
    row: &[u32],
    i: usize,
    index: &[u32],
    y: &[f64],
    h: f64,
) -> Vec<f64> {
    let c = D * (D + 1);
    let mut t = vec![0.0; row.len() * D];
    for (a, &j) in row.iter().enumerate() {
        let k = index[j as usize];
        if k == u32::MAX {
            continue;
        }
        let bj = dual_basis(&points[i], &points[j as usize], h);
        let yj = &y[k as usize * c..][..c];
        for d in 0..D {
            t[a * D + d] = (0..=D).map(|p| bj[p] * yj[d * (D + 1) + p]).sum();
        }
    }
    t
}

/// The order-2 correction of one cloud: the local blocks, computed once, and the
/// global system and its application for any choice of constrained nodes and volume
/// weights (the flat arrays of a caller; `dim` = 2 or 3).
pub struct QuadraticCorrection {
    points: Vec<f64>,
    dim: usize,
    offsets: Vec<usize>,
    indices: Vec<u32>,
    h: f64,
    blocks: QuadraticBlocks,
}

fn invalid(argument: &'static str, message: String) -> CoreError {
    CoreError::InvalidArgument { argument, message }
}

/// [`quadratic_stencils`] on flat points of dimension `dim` (2 or 3).
pub fn stencils_where_fitted(
    stencil: &StencilArrays<'_>,
    max_condition: f64,
) -> Result<(Vec<f64>, Vec<bool>)> {
    crate::by_dim!(stencil.dim(), |D, P| Ok(quadratic_stencils::<D>(
        stencil.points::<D>()?,
        stencil.nbrs(),
        stencil.kernel(),
        max_condition
    )))
}

impl QuadraticCorrection {
    /// The local blocks of every node (see [`quadratic_blocks`]).
    pub fn new(stencil: &StencilArrays<'_>, max_condition: f64) -> Result<Self> {
        let (dim, nbrs, kernel) = (stencil.dim(), stencil.nbrs(), stencil.kernel());
        let blocks = crate::by_dim!(dim, |D, P| quadratic_blocks::<D>(
            stencil.points::<D>()?,
            nbrs,
            kernel,
            max_condition
        ))?;
        Ok(Self {
            points: stencil.flat_points().to_vec(),
            dim,
            offsets: nbrs.offsets.to_vec(),
            indices: nbrs.indices.to_vec(),
            h: kernel.h(),
            blocks,
        })
    }

    fn nbrs(&self) -> CsrRef<'_> {
        CsrRef {
            offsets: &self.offsets,
            indices: &self.indices,
        }
    }

    fn n(&self) -> usize {
        self.points.len() / self.dim
    }

    /// The quadratic stencils g^d_ij (nnz × D).
    pub fn stencils(&self) -> &[f64] {
        &self.blocks.stencils
    }

    /// ‖g_i‖²_{Ω⁻¹} (N).
    pub fn stencil_norms(&self) -> &[f64] {
        &self.blocks.stencil_norms
    }

    /// The number of constrained nodes of `index`, after checking it and `weights`.
    fn check(&self, index: &[u32], weights: &[f64]) -> Result<usize> {
        let n = self.n();
        if index.len() != n || weights.len() != n {
            return Err(invalid(
                "index",
                format!(
                    "index and weights need {n} entries, got {} and {}",
                    index.len(),
                    weights.len()
                ),
            ));
        }
        let count = index.iter().filter(|&&k| k != u32::MAX).count();
        let mut seen = vec![false; count];
        for (j, &k) in index.iter().enumerate() {
            if k == u32::MAX {
                continue;
            }
            if k as usize >= count || seen[k as usize] {
                return Err(invalid(
                    "index",
                    format!("node {j}: position {k} is not a permutation of 0..{count}"),
                ));
            }
            seen[k as usize] = true;
        }
        if let Some(i) = weights.iter().position(|w| !(w.is_finite() && *w > 0.0)) {
            return Err(invalid(
                "weights",
                format!("weights[{i}] = {} must be positive and finite", weights[i]),
            ));
        }
        Ok(count)
    }

    /// S of [`system`] as a CSR with sorted columns.
    pub fn system(&self, index: &[u32], weights: &[f64]) -> Result<(Csr, Vec<f64>)> {
        self.check(index, weights)?;
        let (nbrs, blocks, h) = (self.nbrs(), &self.blocks, self.h);
        crate::by_dim!(self.dim, |D, P| Ok(system::<D>(
            crate::points::as_points::<D>(&self.points)?,
            nbrs,
            blocks,
            Constrained { index, weights },
            h
        )))
    }

    /// T of [`row_system`] as a CSR with sorted columns.
    pub fn row_system(&self, index: &[u32]) -> Result<(Csr, Vec<f64>)> {
        self.check(index, &vec![1.0; self.n()])?;
        let (nbrs, blocks, h) = (self.nbrs(), &self.blocks, self.h);
        crate::by_dim!(self.dim, |D, P| Ok(row_system::<D>(
            crate::points::as_points::<D>(&self.points)?,
            nbrs,
            blocks,
            index,
            h
        )))
    }

    /// The corrected (coefficients, volumes) of [`apply`].
    pub fn apply(
        &self,
        index: &[u32],
        weights: &[f64],
        volumes: &[f64],
        y: &[f64],
    ) -> Result<(Vec<f64>, Vec<f64>)> {
        let count = self.check(index, weights)?;
        let n = self.n();
        if volumes.len() != n {
            return Err(invalid(
                "volumes",
                format!("expected {n} volumes, got {}", volumes.len()),
            ));
        }
        crate::error::check_finite("volumes", volumes, 1)?;
        let c = self.dim * (self.dim + 1);
        if y.len() != count * c {
            return Err(invalid(
                "y",
                format!(
                    "expected {} multipliers ({count} nodes × {c}), got {}",
                    count * c,
                    y.len()
                ),
            ));
        }
        crate::error::check_finite("y", y, c)?;
        let (nbrs, blocks, h) = (self.nbrs(), &self.blocks, self.h);
        crate::by_dim!(self.dim, |D, P| Ok(apply::<D>(
            crate::points::as_points::<D>(&self.points)?,
            nbrs,
            blocks,
            Constrained { index, weights },
            (volumes, y),
            h
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The checked 2D stencil of these arrays, without volumes.
    fn lists<'a>(points: &'a [f64], nbrs: CsrRef<'a>, kernel: &'a Kernel) -> StencilArrays<'a> {
        StencilArrays::new(points, 2, nbrs, kernel, None).unwrap()
    }
    use crate::operators::kernel::KernelKind;
    use crate::testing::Lcg;

    /// A jittered lattice of the unit square, n spacings a side: (points, boundary flags).
    fn square(n: usize, seed: u64) -> (Vec<f64>, Vec<bool>) {
        let mut rng = Lcg::new(seed);
        let dx = 1.0 / n as f64;
        let (mut points, mut boundary) = (Vec::new(), Vec::new());
        for a in 0..=n {
            for b in 0..=n {
                let on_wall = a == 0 || b == 0 || a == n || b == n;
                let jitter = |r: &mut Lcg| {
                    if on_wall {
                        0.0
                    } else {
                        0.5 * dx * (r.uniform() - 0.5)
                    }
                };
                points.push(a as f64 * dx + jitter(&mut rng));
                points.push(b as f64 * dx + jitter(&mut rng));
                boundary.push(on_wall);
            }
        }
        (points, boundary)
    }

    fn setup(n: usize) -> (Vec<f64>, Vec<bool>, Csr, Kernel, QuadraticCorrection) {
        let (points, boundary) = square(n, 7);
        let h = 1.3 / n as f64;
        let nbrs = crate::neighbours::search::neighbours(&points, 2, 2.0 * h).unwrap();
        let kernel = Kernel::new(KernelKind::WendlandC2, h, 2).unwrap();
        let qc = QuadraticCorrection::new(&lists(&points, nbrs.view(), &kernel), 1e12).unwrap();
        (points, boundary, nbrs, kernel, qc)
    }

    fn monomial_values(x: &[f64; 2]) -> ([f64; 6], [[f64; 6]; 2]) {
        let v = [1.0, x[0], x[1], x[0] * x[0], x[0] * x[1], x[1] * x[1]];
        let dx = [0.0, 1.0, 0.0, 2.0 * x[0], x[1], 0.0];
        let dy = [0.0, 0.0, 1.0, 0.0, x[0], 2.0 * x[1]];
        (v, [dx, dy])
    }

    /// The stencils g_i differentiate every quadratic exactly at every node, boundary
    /// nodes (one-sided supports) included; Π_i is symmetric and annihilates P2.
    #[test]
    fn stencils_are_exact_on_quadratics_and_projectors_annihilate_them() {
        let (points, _, nbrs, _, qc) = setup(9);
        let pts = crate::points::as_points::<2>(&points).unwrap();
        for i in 0..pts.len() {
            let row = nbrs.row(i);
            let base = nbrs.offsets[i];
            let (_, grads) = monomial_values(&pts[i]);
            for k in 0..6 {
                for d in 0..2 {
                    let sum: f64 = row
                        .iter()
                        .enumerate()
                        .map(|(a, &j)| {
                            qc.blocks.stencils[(base + a) * 2 + d]
                                * monomial_values(&pts[j as usize]).0[k]
                        })
                        .sum();
                    assert!((sum - grads[d][k]).abs() < 1e-9, "node {i} monomial {k}");
                }
            }
            let pi = qc.blocks.projector(i);
            let m = row.len();
            for a in 0..m {
                for b in 0..m {
                    assert!((pi[a * m + b] - pi[b * m + a]).abs() < 1e-13);
                }
                for k in 0..6 {
                    let sum: f64 = (0..m)
                        .map(|b| pi[a * m + b] * monomial_values(&pts[row[b] as usize]).0[k])
                        .sum();
                    assert!(sum.abs() < 1e-10, "node {i}: Π P ≠ 0");
                }
            }
        }
    }

    /// The stencils fitted node by node are the blocks' stencils where every fit
    /// exists; a node whose support is too small for a quadratic fit gets a zero row and
    /// `false`, the others keep theirs.
    #[test]
    fn stencils_where_fitted_match_the_blocks_and_mark_the_degenerate_nodes() {
        let (points, _, nbrs, kernel, qc) = setup(9);
        let (stencils, fitted) =
            stencils_where_fitted(&lists(&points, nbrs.view(), &kernel), 1e12).unwrap();
        assert!(fitted.iter().all(|&f| f));
        assert_eq!(stencils, qc.blocks.stencils);
        // node 0 keeps only itself and one neighbour: no quadratic fit there
        let mut offsets = vec![0usize];
        let mut indices: Vec<u32> = Vec::new();
        for i in 0..nbrs.offsets.len() - 1 {
            let row = nbrs.row(i);
            let keep = if i == 0 { &row[..2] } else { row };
            indices.extend_from_slice(keep);
            offsets.push(indices.len());
        }
        let cut = CsrRef {
            offsets: &offsets,
            indices: &indices,
        };
        let (stencils, fitted) =
            stencils_where_fitted(&lists(&points, cut, &kernel), 1e12).unwrap();
        assert!(!fitted[0] && fitted[1..].iter().all(|&f| f));
        assert!(stencils[..4].iter().all(|&g| g == 0.0));
        assert_eq!(stencils[4..], qc.blocks.stencils[2 * nbrs.row(0).len()..]);
    }

    /// Without the volumes' term (ω → ∞) S is I_D ⊗ T: T on the diagonal block of every
    /// component and nothing between two components.
    #[test]
    fn the_row_system_is_every_components_block_of_the_rows_part() {
        let (points, boundary, _, _, qc) = setup(8);
        let mut index = vec![u32::MAX; boundary.len()];
        let mut k = 0;
        for (j, &on_boundary) in boundary.iter().enumerate() {
            if !on_boundary {
                index[j] = k;
                k += 1;
            }
        }
        let (full, full_values) = qc.system(&index, &vec![1e300; points.len() / 2]).unwrap();
        let (rows, row_values) = qc.row_system(&index).unwrap();
        let dense = |csr: &Csr, values: &[f64], size: usize| {
            let mut out = vec![0.0; size * size];
            for r in 0..size {
                for e in csr.offsets[r]..csr.offsets[r + 1] {
                    out[r * size + csr.indices[e] as usize] = values[e];
                }
            }
            out
        };
        let m = k as usize;
        let (s, t) = (
            dense(&full, &full_values, m * 6),
            dense(&rows, &row_values, m * 3),
        );
        let scale = t.iter().fold(0.0f64, |a, &v| a.max(v.abs()));
        for a in 0..m * 6 {
            for b in 0..m * 6 {
                let (ca, cb) = ((a / 3) % 2, (b / 3) % 2);
                let expected = if ca == cb {
                    t[((a / 6) * 3 + a % 3) * m * 3 + (b / 6) * 3 + b % 3]
                } else {
                    0.0
                };
                assert!(
                    (s[a * m * 6 + b] - expected).abs() <= 1e-13 * scale,
                    "{a} {b}"
                );
            }
        }
    }

    /// The whole correction on a jittered square: S is symmetric, and the corrected
    /// (A, V) meet every dual constraint at interior nodes (computed here directly from
    /// the coefficients) while the rows stay exact on P2.
    #[test]
    fn the_correction_meets_the_dual_constraints() {
        let n = 8;
        let (points, boundary, nbrs, kernel, qc) = setup(n);
        let pts = crate::points::as_points::<2>(&points).unwrap();
        let count = pts.len();
        let mut index = vec![u32::MAX; count];
        let mut k = 0;
        for j in 0..count {
            if !boundary[j] {
                index[j] = k;
                k += 1;
            }
        }
        let volumes = vec![1.0 / count as f64; count];
        let weights: Vec<f64> = qc.stencil_norms().iter().map(|g| 101.0 * g).collect();
        let h = kernel.h();
        // r = b − J(A⁰, V⁰) with A⁰ = V⁰ g
        let start: Vec<f64> = (0..nbrs.indices.len() * 2)
            .map(|e| volumes[0] * qc.stencils()[e])
            .collect();
        let duals = |a: &[f64], v: &[f64]| {
            let mut c = vec![0.0; k as usize * 6];
            for i in 0..count {
                for (s, &j) in nbrs.row(i).iter().enumerate() {
                    let kj = index[j as usize];
                    if kj == u32::MAX {
                        continue;
                    }
                    let basis = dual_basis(&pts[i], &pts[j as usize], h);
                    for d in 0..2 {
                        for p in 0..3 {
                            c[kj as usize * 6 + d * 3 + p] +=
                                a[(nbrs.offsets[i] + s) * 2 + d] * basis[p];
                        }
                    }
                }
            }
            for j in 0..count {
                if index[j] != u32::MAX {
                    for d in 0..2 {
                        c[index[j] as usize * 6 + d * 3 + 1 + d] += v[j] / h;
                    }
                }
            }
            c
        };
        let target: Vec<f64> = duals(&start, &volumes).iter().map(|c| -c).collect();
        let (csr, values) = qc.system(&index, &weights).unwrap();
        let largest = values.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        for r in 0..csr.n_rows() {
            for (e, &c) in csr.row(r).iter().enumerate() {
                let c = c as usize;
                let back = csr.row(c).iter().position(|&q| q as usize == r).unwrap();
                let other = values[csr.offsets[c] + back];
                assert!((values[csr.offsets[r] + e] - other).abs() < 1e-14 * largest);
            }
        }
        let factor =
            crate::corrections::spd::Cholesky::factor(&csr.offsets, &csr.indices, &values).unwrap();
        let mut y = target.clone();
        factor.solve(&mut y).unwrap();
        let (a, v) = qc.apply(&index, &weights, &volumes, &y).unwrap();
        let met = duals(&a, &v);
        let scale = target.iter().fold(0.0_f64, |m, t| m.max(t.abs()));
        for value in met {
            assert!(
                value.abs() < 1e-9 * scale,
                "a dual constraint is not met: {value}"
            );
        }
        for i in 0..count {
            let (_, grads) = monomial_values(&pts[i]);
            for kk in 0..6 {
                for d in 0..2 {
                    let sum: f64 = nbrs
                        .row(i)
                        .iter()
                        .enumerate()
                        .map(|(s, &j)| {
                            a[(nbrs.offsets[i] + s) * 2 + d]
                                * monomial_values(&pts[j as usize]).0[kk]
                        })
                        .sum();
                    assert!((sum - v[i] * grads[d][kk]).abs() < 1e-9 * v[i], "row {i}");
                }
            }
        }
    }
}
