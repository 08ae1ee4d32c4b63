//! The compatibility defect ∇*1, matrix-free (theory §4).
//!
//! With V_i ∇*_i f = Σ_j (−A_ji + δ_ij Γ_i) f_j, the dual gradient of the constant is
//! ∇*_i 1 = (Γ_i − Σ_j A_ji)/V_i. The column sums are gathered row by row from the
//! (symmetric) neighbour lists, no matrix is assembled:
//!
//! - SPH:   ∇*_i 1 = Γ_i/V_i + Σ_j V_j ∇W_ij
//! - R0:    ∇*_i 1 = Γ_i/V_i + 2 Σ_j V_j ∇W_ij
//! - R1:    ∇*_i 1 = Γ_i/V_i + Σ_j V_j (B_i + B_j) ∇W_ij
//! - MLS:   ∇*_i 1 = (Γ_i − Σ_j V_j W_ij G_j [1, (x_i − x_j)/h])/V_i
//! - Adami: ∇*_i 1 = (Γ_i + Σ_j (V_i² + V_j²) ∇W_ij)/V_i
//!
//! Units: 1/length.

use rayon::prelude::*;

use crate::operators::families::{with_family, Family, GradientFamily, Row};
use crate::operators::kernel::PairKernel;
use crate::operators::node_matrices::NodeMatrices;
use crate::operators::stencil::Stencil;
use crate::simd::{builds, Simd};

/// ∇*_i 1 for every node with the node matrices `family` needs computed first (B_i for
/// R1, G_i for MLS; degenerate nodes an error naming them, in the order of the points).
pub fn defect_of_family<const D: usize, const P: usize>(
    stencil: &Stencil<'_, D>,
    surface: &[[f64; D]],
    family: Family,
    max_condition: f64,
) -> crate::error::Result<Vec<[f64; D]>> {
    let mats =
        crate::operators::renormalisation::node_matrices::<D, P>(stencil, family, max_condition)?;
    Ok(defect::<D, P>(stencil, surface, family, &mats))
}

/// ∇*_i 1 for every node, `D` values per node, in the widest build the CPU runs.
pub fn defect<const D: usize, const P: usize>(
    stencil: &Stencil<'_, D>,
    surface: &[[f64; D]],
    family: Family,
    mats: &NodeMatrices<D, P>,
) -> Vec<[f64; D]> {
    defect_in(Simd::detect(), stencil, surface, family, mats)
}

/// [`defect`] in the build `simd` names.
pub fn defect_in<const D: usize, const P: usize>(
    simd: Simd,
    stencil: &Stencil<'_, D>,
    surface: &[[f64; D]],
    family: Family,
    mats: &NodeMatrices<D, P>,
) -> Vec<[f64; D]> {
    let gradient = Gradient { family, mats };
    crate::with_fixed_kernel!(stencil.kernel, |k| defect_with(
        simd, stencil, &k, surface, gradient
    ))
}

/// The gradient a defect pass evaluates: its family and node matrices.
#[derive(Clone, Copy)]
struct Gradient<'a, const D: usize, const P: usize> {
    family: Family,
    mats: &'a NodeMatrices<D, P>,
}

fn defect_with<const D: usize, const P: usize, K: PairKernel>(
    simd: Simd,
    stencil: &Stencil<'_, D>,
    kernel: &K,
    surface: &[[f64; D]],
    gradient: Gradient<'_, D, P>,
) -> Vec<[f64; D]> {
    (0..stencil.n())
        .into_par_iter()
        .map(|i| defect_row_in(simd, stencil, i, kernel, surface, gradient))
        .collect()
}

/// ∇*_i 1 at one node (`kernel`: the stencil's, fixed at compile time).
#[inline(always)]
fn defect_row<const D: usize, const P: usize, K: PairKernel>(
    stencil: &Stencil<'_, D>,
    i: usize,
    kernel: &K,
    surface: &[[f64; D]],
    gradient: Gradient<'_, D, P>,
) -> [f64; D] {
    let volumes = stencil.volumes;
    let vi = volumes[i];
    let row = Row {
        points: stencil.points,
        row: stencil.nbrs.row(i),
        i,
        kernel,
        volumes,
        mats: gradient.mats,
    };
    let sum = with_family!(gradient.family, |F| F::defect_sum(&row));
    let mut out = [0.0; D];
    for k in 0..D {
        out[k] = surface[i][k] / vi + sum[k];
    }
    out
}

builds! {
    /// [`defect_row`] in the build `simd` names.
    [avx2] fn defect_row_in[const D: usize, const P: usize, K: PairKernel][D, P, K](
        stencil: &Stencil<'_, D>,
        i: usize,
        kernel: &K,
        surface: &[[f64; D]],
        gradient: Gradient<'_, D, P>,
    ) -> [f64; D] = defect_row;
}
