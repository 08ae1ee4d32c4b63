//! The meshless gradients V_i ∇_i f = Σ_j A_ij f_j (theory §3) as per-pair coefficients
//! aligned with the neighbour CSR, and the node moments of R1 and MLS. The families and
//! their formulas are defined in [`crate::families`]; this pass walks the rows.

use nalgebra::{SMatrix, SVector};

use crate::csr::{Csr, CsrRef};
use crate::error::{CoreError, Result};
use crate::families::{with_family, GradientFamily, Pair};
use crate::kernel::{Kernel, PairKernel};
use crate::lanes::{for_chunks, total, LANES};
use crate::points::{diff, dist_sq};
use crate::renormalisation::NodeMatrices;
use crate::simd::{builds, Simd};

pub use crate::families::Family;

/// Checks that every row lists its own node (R0 and R1 store their diagonal there).
pub fn check_self_pairs(nbrs: CsrRef<'_>) -> Result<()> {
    match (0..nbrs.n_rows()).find(|&i| !nbrs.row(i).contains(&(i as u32))) {
        None => Ok(()),
        Some(i) => Err(CoreError::InvalidArgument {
            argument: "neighbours",
            message: format!("row {i} does not list node {i} itself"),
        }),
    }
}

/// The coefficients A_ij, `D` values per stored pair (row-major `(nnz, D)`).
pub fn gradient_coefficients<const D: usize, const P: usize>(
    points: &[[f64; D]],
    nbrs: CsrRef<'_>,
    kernel: &Kernel,
    volumes: &[f64],
    family: Family,
    mats: &NodeMatrices<D, P>,
) -> Result<Vec<f64>> {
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
    check_self_pairs(nbrs)?;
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

/// The R1 renormalisation B_i⁻¹ = Σ_j V_j ∇W_ij ⊗ (x_j − x_i) = −Σ_j V_j F_ij r_ij r_ijᵀ,
/// and the number of neighbours other than i (AVX2 code where the CPU runs it).
#[inline]
pub(crate) fn r1_moment<const D: usize, K: PairKernel>(
    points: &[[f64; D]],
    row: &[u32],
    i: usize,
    kernel: &K,
    volumes: &[f64],
) -> (SMatrix<f64, D, D>, usize) {
    r1_moment_in(Simd::detect(), points, row, i, kernel, volumes)
}

builds! {
    /// [`r1_moment_lanes`] in the build `simd` names.
    [avx2] pub(crate) fn r1_moment_in[const D: usize, K: PairKernel][D, K](
        points: &[[f64; D]],
        row: &[u32],
        i: usize,
        kernel: &K,
        volumes: &[f64],
    ) -> (SMatrix<f64, D, D>, usize) = r1_moment_lanes;
}

#[inline(always)]
fn r1_moment_lanes<const D: usize, K: PairKernel>(
    points: &[[f64; D]],
    row: &[u32],
    i: usize,
    kernel: &K,
    volumes: &[f64],
) -> (SMatrix<f64, D, D>, usize) {
    let mut m = [[[0.0; LANES]; D]; D];
    let mut others = [0usize; LANES];
    for_chunks(&points[i], points, row, i, |js, r, r2| {
        for l in 0..LANES {
            // lists may hold pairs beyond the support (a skin): count the real neighbours
            others[l] += (js[l] != i && kernel.in_support(r2[l])) as usize;
            let w = volumes[js[l]] * kernel.grad_factor_r2(r2[l]);
            for a in 0..D {
                for b in 0..D {
                    m[a][b][l] -= r[a][l] * r[b][l] * w;
                }
            }
        }
    });
    (
        SMatrix::<f64, D, D>::from_fn(|a, b| total(&m[a][b])),
        others.iter().sum(),
    )
}

/// The scaled MLS moment matrix M_i = Σ_j W_ij P_j P_jᵀ, P_j = [1, (x_j − x_i)/h], and
/// the number of points with W_ij > 0 (i included).
#[inline]
pub(crate) fn mls_moment<const D: usize, const P: usize, K: PairKernel>(
    points: &[[f64; D]],
    row: &[u32],
    i: usize,
    kernel: &K,
) -> (SMatrix<f64, P, P>, usize) {
    let xi = &points[i];
    let mut m = SMatrix::<f64, P, P>::zeros();
    let mut support = 0;
    let inv_h = 1.0 / kernel.h();
    for &j in row {
        let xj = &points[j as usize];
        let w = kernel.value_r2(dist_sq(xi, xj));
        support += (w > 0.0) as usize;
        let p = SVector::<f64, P>::from_fn(|k, _| {
            if k == 0 {
                1.0
            } else {
                (xj[k - 1] - xi[k - 1]) * inv_h
            }
        });
        m += (p * p.transpose()) * w;
    }
    (m, support)
}
