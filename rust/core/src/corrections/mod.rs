//! Corrections of a gradient for compatibility: the global least-norm corrections of
//! order 1 ([`order1`]) and order 2 ([`order2`]), the local Petrov–Galerkin corrections
//! ([`local`]), and the sparse factorisations of their systems: supernodal Cholesky of
//! symmetric positive definite matrices ([`spd`]) and LU of the non-symmetric nodal
//! Laplacian ([`lu`]).

pub mod local;
pub mod lu;
pub mod order1;
pub mod order2;
pub mod spd;
