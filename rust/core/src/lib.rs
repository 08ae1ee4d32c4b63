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
//!
//! The modules, each using only those listed before it:
//! - [`error`], [`points`] (points as `[f64; D]`, the dimension dispatch, the squared
//!   distance), [`csr`] (the neighbour lists and the arrays aligned with them);
//! - [`simd`]: the accelerated builds, their dispatch and the lanes the passes run on;
//! - [`neighbours`]: the kd-tree, the cell grid, the search, the tree-order permutations;
//! - [`operators`]: the kernels, the gradient families and their node matrices, the
//!   coefficients, the volumes, ∇*1 by rows or by pair passes, and from positions;
//! - [`corrections`]: the order-1, order-2 and local corrections and the sparse
//!   factorisations they solve with;
//! - [`motion`]: the moving cloud, the capped move, the walls, the velocity fields;
//! - [`api`]: the flat entry points the binding calls.

// Index loops over the D coordinates of fixed-size arrays read like the formulas.
#![allow(clippy::needless_range_loop)]

pub mod api;
pub mod corrections;
pub mod csr;
pub mod error;
pub mod motion;
pub mod neighbours;
pub mod operators;
pub mod points;
pub mod simd;

#[cfg(test)]
mod testing;
#[cfg(test)]
mod tests;

pub use csr::{Csr, CsrRef};
pub use error::{CoreError, Result};
pub use operators::families::Family;
pub use operators::kernel::{Kernel, KernelKind};
