//! # compatcloud-core
//!
//! The numerical core of compatcloud: meshless operators on point clouds and their
//! compatibility defect, in plain Rust (no Python), parallel with rayon.
//!
//! Entry points (flat row-major arrays, `dim` = 2 or 3 values per node; see [`api`]):
//! - [`api::neighbours`]: all pairs with |x_i − x_j| < radius as a CSR list (kd-tree).
//! - [`api::shepard_volumes`]: V_i = 1/Σ_j W_ij.
//! - [`api::node_matrices`]: the R1 B_i or the MLS inverse moments, with the detection of
//!   degenerate nodes.
//! - [`api::gradient_coefficients`]: A_ij of V_i ∇_i f = Σ_j A_ij f_j, aligned with the CSR.
//! - [`api::defect`]: ∇*1 matrix-free; [`api::defect_from_positions`]: the same from
//!   positions alone, computed in kd-tree order for locality.
//!
//! Sign conventions follow docs/theory.md: ∇W_ij = ∇W(x_i − x_j).

// Index loops over the D coordinates of fixed-size arrays read like the formulas.
#![allow(clippy::needless_range_loop)]

pub mod adapt;
pub mod api;
pub mod correction;
pub mod correction2;
pub mod csr;
pub mod defect;
pub mod error;
pub mod families;
pub mod fields;
pub mod gradient;
pub mod grid;
pub mod kernel;
pub mod lanes;
pub mod local;
pub mod lu;
pub mod moving;
pub mod neighbours;
pub mod pairs;
pub mod renormalisation;
pub mod simd;
pub mod spd;
pub mod tree;
pub mod volumes;
pub mod walls;

#[cfg(test)]
mod testing;
#[cfg(test)]
mod tests;

pub use csr::{Csr, CsrRef};
pub use error::{CoreError, Result};
pub use gradient::Family;
pub use kernel::{Kernel, KernelKind};

/// Views a flat row-major array as points of dimension D.
pub fn as_points<const D: usize>(values: &[f64]) -> Result<&[[f64; D]]> {
    let (points, rest) = values.as_chunks::<D>();
    if rest.is_empty() {
        Ok(points)
    } else {
        Err(CoreError::InvalidArgument {
            argument: "points",
            message: format!(
                "{} values do not make whole points of dimension {D}",
                values.len()
            ),
        })
    }
}

/// `values` as points of dimension B, for code generic in A that has checked A = B
/// (a dimension dispatched at run time to a fixed-size implementation).
pub(crate) fn cast_dim<const A: usize, const B: usize>(values: &[[f64; A]]) -> &[[f64; B]] {
    assert_eq!(A, B);
    values.as_flattened().as_chunks::<B>().0
}

/// [`cast_dim`] of a mutable slice.
pub(crate) fn cast_dim_mut<const A: usize, const B: usize>(
    values: &mut [[f64; A]],
) -> &mut [[f64; B]] {
    assert_eq!(A, B);
    values.as_flattened_mut().as_chunks_mut::<B>().0
}

/// The error for a dimension other than 2 or 3.
pub fn bad_dim(dim: usize) -> CoreError {
    CoreError::InvalidArgument {
        argument: "points",
        message: format!("the dimension must be 2 or 3, got {dim}"),
    }
}

/// Runs `$body` with `const $D` = dim and `const $P` = dim + 1 for dim 2 or 3.
#[macro_export]
macro_rules! by_dim {
    ($dim:expr, |$D:ident, $P:ident| $body:expr) => {
        match $dim {
            2 => {
                const $D: usize = 2;
                #[allow(dead_code)]
                const $P: usize = 3;
                $body
            }
            3 => {
                const $D: usize = 3;
                #[allow(dead_code)]
                const $P: usize = 4;
                $body
            }
            d => Err($crate::bad_dim(d)),
        }
    };
}
