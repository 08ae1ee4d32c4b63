//! Per-node matrices of the linearly exact gradients: the R1 renormalisation B_i and the
//! MLS inverse moments G_i, with the detection of nodes where they do not exist.
//!
//! A node is degenerate when it has too few neighbours (R1: fewer than d others; MLS:
//! fewer than d + 1 points with W > 0, itself included) or when its matrix is singular
//! or badly conditioned: cond₁ = ‖M‖₁ ‖M⁻¹‖₁ above `max_condition` (the matrices are
//! dimensionless: B_i⁻¹ is, and the MLS moments are built on (x_j − x_i)/h).

use nalgebra::SMatrix;
use rayon::prelude::*;

use crate::csr::CsrRef;
use crate::error::{CoreError, Result};
use crate::families::NodeKind;
use crate::gradient::{mls_moment, r1_moment, Family};
use crate::kernel::{Kernel, PairKernel};

/// Default bound on the condition number of B_i⁻¹ and of the MLS moment matrix.
pub const DEFAULT_MAX_CONDITION: f64 = 1e10;

/// The per-node matrices a gradient family needs.
#[derive(Clone, Debug)]
pub enum NodeMatrices<const D: usize, const P: usize> {
    /// SPH, R0 and Adami need none.
    None,
    /// R1: B_i (d × d).
    R1(Vec<SMatrix<f64, D, D>>),
    /// MLS: G_i (d × (d + 1)), rows 1..d of M_i⁻¹ divided by h.
    Mls(Vec<SMatrix<f64, D, P>>),
}

impl<const D: usize, const P: usize> NodeMatrices<D, P> {
    /// Flattens to row-major values: (N, d, d) for R1, (N, d, d + 1) for MLS, empty otherwise.
    pub fn to_row_major(&self) -> Vec<f64> {
        match self {
            Self::None => Vec::new(),
            Self::R1(b) => b.par_iter().flat_map_iter(row_major).collect(),
            Self::Mls(g) => g.par_iter().flat_map_iter(row_major).collect(),
        }
    }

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

fn row_major<const R: usize, const C: usize>(
    m: &SMatrix<f64, R, C>,
) -> impl Iterator<Item = f64> + '_ {
    (0..R).flat_map(move |a| (0..C).map(move |b| m[(a, b)]))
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
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &Kernel,
    volumes: &[f64],
    family: Family,
    max_condition: f64,
) -> Result<NodeMatrices<D, P>> {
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
