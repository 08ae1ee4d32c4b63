//! The matrices a gradient family computes at each node before its coefficients (R1's
//! B_i, MLS's G_i), one fixed-size matrix per node; [`crate::operators::renormalisation`] computes
//! them.

use nalgebra::SMatrix;
use rayon::prelude::*;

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
}

fn row_major<const R: usize, const C: usize>(
    m: &SMatrix<f64, R, C>,
) -> impl Iterator<Item = f64> + '_ {
    (0..R).flat_map(move |a| (0..C).map(move |b| m[(a, b)]))
}
