//! The meshless gradients V_i ∇_i f = Σ_j A_ij f_j (theory §3) as per-pair coefficients
//! aligned with the neighbour CSR. The families and their formulas are defined in
//! [`crate::operators::families`]; this pass walks the rows.

use nalgebra::SVector;

use crate::csr::{Csr, CsrRef};
use crate::error::Result;
use crate::operators::families::{with_family, Family, GradientFamily, Pair};
use crate::operators::kernel::PairKernel;
use crate::operators::node_matrices::NodeMatrices;
use crate::operators::stencil::Stencil;
use crate::points::diff;

/// The coefficients A_ij, `D` values per stored pair (row-major `(nnz, D)`).
pub fn gradient_coefficients<const D: usize, const P: usize>(
    stencil: &Stencil<'_, D>,
    family: Family,
    mats: &NodeMatrices<D, P>,
) -> Result<Vec<f64>> {
    let Stencil {
        points,
        nbrs,
        kernel,
        volumes,
    } = *stencil;
    crate::with_fixed_kernel!(kernel, |k| gradient_coefficients_with(
        points, nbrs, &k, volumes, family, mats
    ))
}

fn gradient_coefficients_with<const D: usize, const P: usize, K: PairKernel>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &K,
    volumes: &[f64],
    family: Family,
    mats: &NodeMatrices<D, P>,
) -> Result<Vec<f64>> {
    Ok(with_family!(family, |F| coefficients_of::<F, D, P, K>(
        points, nbrs, kernel, volumes, mats
    )))
}

/// The coefficients of the family `F` ([`GradientFamily::coefficient`]), its diagonal
/// replaced by −Σ_{j≠i} A_ij where its rows sum to zero.
fn coefficients_of<F: GradientFamily, const D: usize, const P: usize, K: PairKernel>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &K,
    volumes: &[f64],
    mats: &NodeMatrices<D, P>,
) -> Vec<f64> {
    let mut data = vec![0.0; nbrs.nnz() * D];
    Csr::par_rows_mut(nbrs.offsets, &mut data, D, |i, out| {
        let xi = &points[i];
        let row = nbrs.row(i);
        let mut diagonal = SVector::<f64, D>::zeros();
        let mut self_slot = 0;
        for (slot, &j) in row.iter().enumerate() {
            let j = j as usize;
            if j == i {
                self_slot = slot;
            }
            let r = diff(xi, &points[j]);
            let pair = Pair {
                points,
                i,
                j,
                r,
                kernel,
                volumes,
                mats,
            };
            let a: SVector<f64, D> = F::coefficient(&pair);
            if j != i {
                diagonal -= a;
            }
            out[slot * D..(slot + 1) * D].copy_from_slice(a.as_slice());
        }
        if F::ZERO_ROW_SUM {
            out[self_slot * D..(self_slot + 1) * D].copy_from_slice(diagonal.as_slice());
        }
    });
    data
}
