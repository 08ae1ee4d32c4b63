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
pub mod from_positions;
pub mod gradient;
pub mod grid;
pub mod kernel;
pub mod lanes;
pub mod local;
pub mod lu;
pub mod masks;
pub mod moving;
pub mod neighbours;
pub mod node_matrices;
pub mod pairs;
pub mod permutation;
pub mod points;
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
pub use families::Family;
pub use kernel::{Kernel, KernelKind};
