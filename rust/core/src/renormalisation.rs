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
use crate::gradient::{mls_moment, r1_moment, Family};
use crate::kernel::Kernel;
use crate::neighbours::dist_sq;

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
            Self::R1(b) => b.par_iter().flat_map_iter(|m| row_major(m)).collect(),
            Self::Mls(g) => g.par_iter().flat_map_iter(|m| row_major(m)).collect(),
        }
    }

    /// Rebuilds from row-major values as produced by [`Self::to_row_major`], checking the length.
    pub fn from_row_major(family: Family, values: &[f64], n: usize) -> Result<Self> {
        let expect = match family {
            Family::R1 => D * D,
            Family::Mls => D * P,
            _ => 0,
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
        Ok(match family {
            Family::R1 => Self::R1(
                values
                    .par_chunks(expect)
                    .map(SMatrix::<f64, D, D>::from_row_slice)
                    .collect(),
            ),
            Family::Mls => Self::Mls(
                values
                    .par_chunks(expect)
                    .map(SMatrix::<f64, D, P>::from_row_slice)
                    .collect(),
            ),
            _ => Self::None,
        })
    }
}

fn row_major<const R: usize, const C: usize>(
    m: &SMatrix<f64, R, C>,
) -> impl Iterator<Item = f64> + '_ {
    (0..R).flat_map(move |a| (0..C).map(move |b| m[(a, b)]))
}

/// What went wrong at one node.
enum Failure {
    TooFew(usize, usize),
    Condition(f64),
}

fn norm1<const R: usize>(m: &SMatrix<f64, R, R>) -> f64 {
    m.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// Inverts `m`, or reports its condition number when it is (nearly) singular.
fn checked_inverse<const R: usize>(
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
    debug_assert_eq!(P, D + 1);
    let n = points.len();
    match family {
        Family::R1 => {
            let results: Vec<_> = (0..n)
                .into_par_iter()
                .map(|i| {
                    let row = nbrs.row(i);
                    let others = row.iter().filter(|&&j| j as usize != i).count();
                    if others < D {
                        return Err(Failure::TooFew(others, D));
                    }
                    checked_inverse(r1_moment(points, row, i, kernel, volumes), max_condition)
                })
                .collect();
            collect_or_report(
                "R1 renormalisation B_i",
                "neighbours other than itself",
                results,
            )
            .map(NodeMatrices::R1)
        }
        Family::Mls => {
            let inv_h = 1.0 / kernel.h();
            let results: Vec<_> = (0..n)
                .into_par_iter()
                .map(|i| {
                    let row = nbrs.row(i);
                    let support = row
                        .iter()
                        .filter(|&&j| {
                            kernel.value_r2(dist_sq(&points[i], &points[j as usize])) > 0.0
                        })
                        .count();
                    if support < D + 1 {
                        return Err(Failure::TooFew(support, D + 1));
                    }
                    checked_inverse(mls_moment::<D, P>(points, row, i, kernel), max_condition)
                        .map(|inv| inv.fixed_rows::<D>(1).into_owned() * inv_h)
                })
                .collect();
            collect_or_report(
                "MLS moment matrix",
                "points in the kernel support, itself included",
                results,
            )
            .map(NodeMatrices::Mls)
        }
        Family::Sph | Family::R0 | Family::Adami => Ok(NodeMatrices::None),
    }
}

fn collect_or_report<T>(
    operator: &'static str,
    counted: &str,
    results: Vec<std::result::Result<T, Failure>>,
) -> Result<Vec<T>> {
    let bad: Vec<usize> = results
        .iter()
        .enumerate()
        .filter(|(_, r)| r.is_err())
        .map(|(i, _)| i)
        .collect();
    if bad.is_empty() {
        return Ok(results.into_iter().map(|r| r.ok().unwrap()).collect());
    }
    let detail = match &results[bad[0]] {
        Err(Failure::TooFew(have, need)) => format!("too few neighbours: {have} {counted}, needs at least {need}"),
        Err(Failure::Condition(c)) => format!("singular or badly conditioned matrix, condition number {c:.3e}; its neighbours may be collinear or coincident"),
        Ok(_) => unreachable!(),
    };
    Err(CoreError::DegenerateNodes {
        operator,
        first: bad[0],
        nodes: bad,
        detail,
    })
}
