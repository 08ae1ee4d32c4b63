//! Per-node matrices of the linearly exact gradients ([`NodeMatrices`]): the moments they
//! invert (R1's B_i⁻¹, MLS's M_i), the R1 renormalisation B_i and the MLS inverse moments
//! G_i computed from them, with the detection of nodes where they do not exist.
//!
//! A node is degenerate when it has too few neighbours (R1: fewer than d others; MLS:
//! fewer than d + 1 points with W > 0, itself included) or when its matrix is singular
//! or badly conditioned: cond₁ = ‖M‖₁ ‖M⁻¹‖₁ above `max_condition` (the matrices are
//! dimensionless: B_i⁻¹ is, and the MLS moments are built on (x_j − x_i)/h).

use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

use crate::csr::CsrRef;
use crate::error::{CoreError, Result};
use crate::operators::families::{Family, NodeKind};
use crate::operators::kernel::PairKernel;
use crate::operators::node_matrices::NodeMatrices;
use crate::operators::stencil::Stencil;
use crate::points::dist_sq;
use crate::simd::lanes::{for_chunks, total, LANES};
use crate::simd::{builds, Simd};

/// Default bound on the condition number of B_i⁻¹ and of the MLS moment matrix.
pub const DEFAULT_MAX_CONDITION: f64 = 1e10;

impl<const D: usize, const P: usize> NodeMatrices<D, P> {
    /// Rebuilds from row-major values as produced by [`Self::to_row_major`], checking the length.
    pub fn from_row_major(family: Family, values: &[f64], n: usize) -> Result<Self> {
        let expect = match family.node_kind() {
            NodeKind::R1 => D * D,
            NodeKind::Mls => D * P,
            NodeKind::None => 0,
        };
        if values.len() != n * expect {
            return Err(CoreError::InvalidArgument {
                argument: "node_matrices",
                message: format!(
                    "{family:?} needs {} values ({n} nodes × {expect}), got {}",
                    n * expect,
                    values.len()
                ),
            });
        }
        crate::error::check_finite("node_matrices", values, expect.max(1))?;
        Ok(match family.node_kind() {
            NodeKind::R1 => Self::R1(
                values
                    .par_chunks(expect)
                    .map(SMatrix::<f64, D, D>::from_row_slice)
                    .collect(),
            ),
            NodeKind::Mls => Self::Mls(
                values
                    .par_chunks(expect)
                    .map(SMatrix::<f64, D, P>::from_row_slice)
                    .collect(),
            ),
            NodeKind::None => Self::None,
        })
    }
}

/// What went wrong at one node.
pub(crate) enum Failure {
    TooFew(usize, usize),
    Condition(f64),
}

fn norm1<const R: usize>(m: &SMatrix<f64, R, R>) -> f64 {
    m.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// Inverts `m`, or reports its condition number when it is (nearly) singular.
pub(crate) fn checked_inverse<const R: usize>(
    m: SMatrix<f64, R, R>,
    max_condition: f64,
) -> std::result::Result<SMatrix<f64, R, R>, Failure> {
    match m.try_inverse() {
        Some(inv) => {
            let cond = norm1(&m) * norm1(&inv);
            if cond.is_finite() && cond <= max_condition {
                Ok(inv)
            } else {
                Err(Failure::Condition(cond))
            }
        }
        None => Err(Failure::Condition(f64::INFINITY)),
    }
}

/// Computes the node matrices of `family` (nothing for SPH, R0, Adami).
pub fn node_matrices<const D: usize, const P: usize>(
    stencil: &Stencil<'_, D>,
    family: Family,
    max_condition: f64,
) -> Result<NodeMatrices<D, P>> {
    let Stencil {
        points,
        nbrs,
        kernel,
        volumes,
    } = *stencil;
    crate::with_fixed_kernel!(kernel, |k| node_matrices_with(
        points,
        nbrs,
        &k,
        volumes,
        family,
        max_condition
    ))
}

fn node_matrices_with<const D: usize, const P: usize, K: PairKernel>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &K,
    volumes: &[f64],
    family: Family,
    max_condition: f64,
) -> Result<NodeMatrices<D, P>> {
    debug_assert_eq!(P, D + 1);
    let n = points.len();
    match family.node_kind() {
        NodeKind::R1 => Ok(NodeMatrices::R1(r1_inverses(n, max_condition, |i| {
            r1_moment(points, nbrs.row(i), i, kernel, volumes)
        })?)),
        NodeKind::Mls => {
            let inv_h = 1.0 / kernel.h();
            let g = compute_or_report(
                n,
                "MLS moment matrix",
                "points in the kernel support, itself included",
                |i| {
                    let (moment, support) = mls_moment::<D, P, K>(points, nbrs.row(i), i, kernel);
                    if support < D + 1 {
                        return Err(Failure::TooFew(support, D + 1));
                    }
                    checked_inverse(moment, max_condition)
                        .map(|inv| inv.fixed_rows::<D>(1).into_owned() * inv_h)
                },
            )?;
            Ok(NodeMatrices::Mls(g))
        }
        NodeKind::None => Ok(NodeMatrices::None),
    }
}

/// B_i at every node from `moment(i)` = (B_i⁻¹, the number of neighbours other than i):
/// fewer than d neighbours, or a singular or badly conditioned B_i⁻¹, is an error
/// naming every such node (by the index `moment` is called with).
pub(crate) fn r1_inverses<const D: usize>(
    n: usize,
    max_condition: f64,
    moment: impl Fn(usize) -> (SMatrix<f64, D, D>, usize) + Sync,
) -> Result<Vec<SMatrix<f64, D, D>>> {
    compute_or_report(
        n,
        "R1 renormalisation B_i",
        "neighbours other than itself",
        |i| {
            let (m, others) = moment(i);
            if others < D {
                return Err(Failure::TooFew(others, D));
            }
            checked_inverse(m, max_condition)
        },
    )
}

/// Evaluates `compute` at every node in parallel; on any failure, reports every failing
/// node (the failures are recomputed: the error path is rare and may be slow).
pub(crate) fn compute_or_report<const R: usize, const C: usize, F>(
    n: usize,
    operator: &'static str,
    counted: &str,
    compute: F,
) -> Result<Vec<SMatrix<f64, R, C>>>
where
    F: Fn(usize) -> std::result::Result<SMatrix<f64, R, C>, Failure> + Sync,
{
    // (collected in parallel straight into place: no serial zeroing pass first)
    let failed = std::sync::atomic::AtomicBool::new(false);
    let out: Vec<SMatrix<f64, R, C>> = (0..n)
        .into_par_iter()
        .map(|i| {
            compute(i).unwrap_or_else(|_| {
                failed.store(true, std::sync::atomic::Ordering::Relaxed);
                SMatrix::zeros()
            })
        })
        .collect();
    if !failed.into_inner() {
        return Ok(out);
    }
    let failures: Vec<(usize, Failure)> = (0..n)
        .into_par_iter()
        .filter_map(|i| compute(i).err().map(|f| (i, f)))
        .collect();
    let (first, reason) = &failures[0];
    let detail = match reason {
        Failure::TooFew(have, need) => format!("too few neighbours: {have} {counted}, needs at least {need}"),
        Failure::Condition(c) => format!(
            "singular or badly conditioned matrix, condition number {c:.3e}; its neighbours may be collinear or coincident"
        ),
    };
    Err(CoreError::DegenerateNodes {
        operator,
        first: *first,
        nodes: failures.iter().map(|(i, _)| *i).collect(),
        detail,
    })
}

/// The R1 renormalisation B_i⁻¹ = Σ_j V_j ∇W_ij ⊗ (x_j − x_i) = −Σ_j V_j F_ij r_ij r_ijᵀ,
/// and the number of neighbours other than i (AVX2 code where the CPU runs it).
#[inline]
pub(crate) fn r1_moment<const D: usize, K: PairKernel>(
    points: &[[f64; D]],
    row: &[u32],
    i: usize,
    kernel: &K,
    volumes: &[f64],
) -> (SMatrix<f64, D, D>, usize) {
    r1_moment_in(Simd::detect(), points, row, i, kernel, volumes)
}

builds! {
    /// [`r1_moment_lanes`] in the build `simd` names.
    [avx2] pub(crate) fn r1_moment_in[const D: usize, K: PairKernel][D, K](
        points: &[[f64; D]],
        row: &[u32],
        i: usize,
        kernel: &K,
        volumes: &[f64],
    ) -> (SMatrix<f64, D, D>, usize) = r1_moment_lanes;
}

#[inline(always)]
fn r1_moment_lanes<const D: usize, K: PairKernel>(
    points: &[[f64; D]],
    row: &[u32],
    i: usize,
    kernel: &K,
    volumes: &[f64],
) -> (SMatrix<f64, D, D>, usize) {
    let mut m = [[[0.0; LANES]; D]; D];
    let mut others = [0usize; LANES];
    for_chunks(&points[i], points, row, i, |js, r, r2| {
        for l in 0..LANES {
            // lists may hold pairs beyond the support (a skin): count the real neighbours
            others[l] += (js[l] != i && kernel.in_support(r2[l])) as usize;
            let w = volumes[js[l]] * kernel.grad_factor_r2(r2[l]);
            for a in 0..D {
                for b in 0..D {
                    m[a][b][l] -= r[a][l] * r[b][l] * w;
                }
            }
        }
    });
    (
        SMatrix::<f64, D, D>::from_fn(|a, b| total(&m[a][b])),
        others.iter().sum(),
    )
}

/// The scaled MLS moment matrix M_i = Σ_j W_ij P_j P_jᵀ, P_j = [1, (x_j − x_i)/h], and
/// the number of points with W_ij > 0 (i included).
#[inline]
pub(crate) fn mls_moment<const D: usize, const P: usize, K: PairKernel>(
    points: &[[f64; D]],
    row: &[u32],
    i: usize,
    kernel: &K,
) -> (SMatrix<f64, P, P>, usize) {
    let xi = &points[i];
    let mut m = SMatrix::<f64, P, P>::zeros();
    let mut support = 0;
    let inv_h = 1.0 / kernel.h();
    for &j in row {
        let xj = &points[j as usize];
        let w = kernel.value_r2(dist_sq(xi, xj));
        support += (w > 0.0) as usize;
        let p = SVector::<f64, P>::from_fn(|k, _| {
            if k == 0 {
                1.0
            } else {
                (xj[k - 1] - xi[k - 1]) * inv_h
            }
        });
        m += (p * p.transpose()) * w;
    }
    (m, support)
}
