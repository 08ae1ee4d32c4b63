//! The meshless operators: the stencil they read ([`stencil`]), the kernels ([`kernel`]), the gradient families
//! ([`families`]) and the matrices they need at each node ([`node_matrices`], computed in
//! [`renormalisation`]), the coefficients A_ij ([`gradient`]), the nodal volumes
//! ([`volumes`]), the matrix-free defect ∇*1 over neighbour lists ([`defect`]) or by
//! pair passes over a cell grid ([`pairs`]), and ∇*1 from positions alone by either
//! ([`from_positions`]).

pub mod defect;
pub mod families;
pub mod from_positions;
pub mod gradient;
pub mod kernel;
pub mod node_matrices;
pub mod pairs;
pub mod renormalisation;
pub mod stencil;
pub mod volumes;

pub use stencil::{Stencil, StencilArrays};
