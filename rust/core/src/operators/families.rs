//! The gradient families, each defined once (theory §3, §4). A family is a type with
//! [`GradientFamily`]: its name, the polynomials it differentiates exactly, the node
//! matrices it needs, its pair coefficient A_ij (V_i ∇_i f = Σ_j A_ij f_j), its term of
//! the matrix-free defect ∇*_i 1 = (Γ_i − Σ_j A_ji)/V_i, and the form its pair-pass fast
//! path takes, if any. The passes reach it through [`with_family!`]. With
//! W_ij = W(x_i − x_j), ∇W_ij = F_ij r_ij, r_ij = x_i − x_j:
//!
//! | family | A_ij | ∇*_i 1 − Γ_i/V_i |
//! |---|---|---|
//! | SPH | V_i V_j ∇W_ij | Σ_j V_j ∇W_ij |
//! | R0 | V_i V_j ∇W_ij (j ≠ i), A_ii = −Σ_{j≠i} A_ij | 2 Σ_j V_j ∇W_ij |
//! | R1 | V_i V_j B_i ∇W_ij (j ≠ i), A_ii = −Σ_{j≠i} A_ij | Σ_j V_j (B_i + B_j) ∇W_ij |
//! | MLS | V_i W_ij G_i P_j, P_j = [1, (x_j − x_i)/h] | −Σ_j V_j W_ij G_j [1, (x_i − x_j)/h] / V_i |
//! | Adami | (V_i² + V_j²) ∇W_ij | Σ_j (V_i² + V_j²) ∇W_ij / V_i |
//!
//! B_i⁻¹ = Σ_j V_j ∇W_ij ⊗ (x_j − x_i); G_i = rows 1..d of M_i⁻¹ divided by h,
//! M_i = Σ_j W_ij P_j P_jᵀ ([`crate::operators::renormalisation`]).
//!
//! A new family is a type here, its [`Family`] entry (in `ALL`, `NAMES` and
//! [`with_family!`]), and, in the tests, its formula in the NumPy oracle.

use nalgebra::SVector;

use crate::error::{CoreError, Result};
use crate::operators::kernel::PairKernel;
use crate::operators::node_matrices::NodeMatrices;
use crate::points::{diff, dist_sq};
use crate::simd::lanes::{for_chunks, total, LANES};

/// The node matrices a family computes before its coefficients.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeKind {
    /// None (SPH, R0, Adami).
    None,
    /// B_i, d × d (R1).
    R1,
    /// G_i, d × (d + 1) (MLS).
    Mls,
}

/// The form of a family's ∇*1 in the symmetric pair passes ([`crate::operators::pairs`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FastPath {
    /// Γ_i/V_i + scale·Σ_j V_j ∇W_ij, or with `adami` (Γ_i + Σ_j (V_i² + V_j²) ∇W_ij)/V_i.
    Gradient { scale: f64, adami: bool },
    /// R1's Γ_i/V_i + B_i Σ_j V_j F_ij r_ij + Σ_j V_j F_ij B_j r_ij.
    R1,
}

/// One pair (i, j) of a neighbour row, for [`GradientFamily::coefficient`].
pub(crate) struct Pair<'a, const D: usize, const P: usize, K> {
    pub points: &'a [[f64; D]],
    pub i: usize,
    pub j: usize,
    /// r = x_i − x_j.
    pub r: SVector<f64, D>,
    pub kernel: &'a K,
    pub volumes: &'a [f64],
    pub mats: &'a NodeMatrices<D, P>,
}

/// The neighbour row of node i, for [`GradientFamily::defect_sum`].
pub(crate) struct Row<'a, const D: usize, const P: usize, K> {
    pub points: &'a [[f64; D]],
    pub row: &'a [u32],
    pub i: usize,
    pub kernel: &'a K,
    pub volumes: &'a [f64],
    pub mats: &'a NodeMatrices<D, P>,
}

/// A gradient family: everything the passes need to know of it.
pub(crate) trait GradientFamily {
    /// Its name, as `compatcloud._core.GRADIENTS` lists it.
    const NAME: &'static str;
    /// The degree of the polynomials it differentiates exactly (1: ∇x = I, 0: ∇1 = 0).
    const EXACT_DEGREE: Option<usize>;
    /// The node matrices it needs.
    const NODE_KIND: NodeKind;
    /// True when A_ii = −Σ_{j≠i} A_ij is stored on the diagonal (rows sum to zero).
    const ZERO_ROW_SUM: bool;
    /// Its form in the pair passes, if they take it.
    const FAST_PATH: Option<FastPath>;

    /// A_ij (for j ≠ i; the diagonal is replaced when `ZERO_ROW_SUM`).
    fn coefficient<const D: usize, const P: usize, K: PairKernel>(
        pair: &Pair<'_, D, P, K>,
    ) -> SVector<f64, D>;

    /// ∇*_i 1 − Γ_i/V_i, from the neighbour row of i (its lists are symmetric).
    fn defect_sum<const D: usize, const P: usize, K: PairKernel>(
        row: &Row<'_, D, P, K>,
    ) -> SVector<f64, D>;
}

/// F_ij r_ij V_j summed over the row, lane by lane (SPH's ∇*_i 1 − Γ_i/V_i).
#[inline(always)]
fn sph_sum<const D: usize, const P: usize, K: PairKernel>(
    row: &Row<'_, D, P, K>,
) -> SVector<f64, D> {
    let mut lanes = [[0.0; LANES]; D];
    for_chunks(
        &row.points[row.i],
        row.points,
        row.row,
        row.i,
        |js, r, r2| {
            for l in 0..LANES {
                let w = row.volumes[js[l]] * row.kernel.grad_factor_r2(r2[l]);
                for k in 0..D {
                    lanes[k][l] += r[k][l] * w;
                }
            }
        },
    );
    SVector::from_fn(|k, _| total(&lanes[k]))
}

/// V_i V_j ∇W_ij (SPH's and R0's A_ij).
#[inline(always)]
fn sph_coefficient<const D: usize, const P: usize, K: PairKernel>(
    pair: &Pair<'_, D, P, K>,
) -> SVector<f64, D> {
    let (vi, vj) = (pair.volumes[pair.i], pair.volumes[pair.j]);
    pair.r * (vi * vj * pair.kernel.grad_factor_r2(pair.r.norm_squared()))
}

pub(crate) struct Sph;

impl GradientFamily for Sph {
    const NAME: &'static str = "sph";
    const EXACT_DEGREE: Option<usize> = None;
    const NODE_KIND: NodeKind = NodeKind::None;
    const ZERO_ROW_SUM: bool = false;
    const FAST_PATH: Option<FastPath> = Some(FastPath::Gradient {
        scale: 1.0,
        adami: false,
    });

    #[inline(always)]
    fn coefficient<const D: usize, const P: usize, K: PairKernel>(
        pair: &Pair<'_, D, P, K>,
    ) -> SVector<f64, D> {
        sph_coefficient(pair)
    }

    #[inline(always)]
    fn defect_sum<const D: usize, const P: usize, K: PairKernel>(
        row: &Row<'_, D, P, K>,
    ) -> SVector<f64, D> {
        sph_sum(row)
    }
}

pub(crate) struct R0;

impl GradientFamily for R0 {
    const NAME: &'static str = "r0";
    const EXACT_DEGREE: Option<usize> = Some(0);
    const NODE_KIND: NodeKind = NodeKind::None;
    const ZERO_ROW_SUM: bool = true;
    const FAST_PATH: Option<FastPath> = Some(FastPath::Gradient {
        scale: 2.0,
        adami: false,
    });

    #[inline(always)]
    fn coefficient<const D: usize, const P: usize, K: PairKernel>(
        pair: &Pair<'_, D, P, K>,
    ) -> SVector<f64, D> {
        sph_coefficient(pair)
    }

    #[inline(always)]
    fn defect_sum<const D: usize, const P: usize, K: PairKernel>(
        row: &Row<'_, D, P, K>,
    ) -> SVector<f64, D> {
        sph_sum(row) * 2.0
    }
}

pub(crate) struct R1;

impl GradientFamily for R1 {
    const NAME: &'static str = "r1";
    const EXACT_DEGREE: Option<usize> = Some(1);
    const NODE_KIND: NodeKind = NodeKind::R1;
    const ZERO_ROW_SUM: bool = true;
    const FAST_PATH: Option<FastPath> = Some(FastPath::R1);

    #[inline(always)]
    fn coefficient<const D: usize, const P: usize, K: PairKernel>(
        pair: &Pair<'_, D, P, K>,
    ) -> SVector<f64, D> {
        let NodeMatrices::R1(b) = pair.mats else {
            unreachable!("node matrices are checked by the caller")
        };
        let (vi, vj) = (pair.volumes[pair.i], pair.volumes[pair.j]);
        b[pair.i] * pair.r * (vi * vj * pair.kernel.grad_factor_r2(pair.r.norm_squared()))
    }

    #[inline(always)]
    fn defect_sum<const D: usize, const P: usize, K: PairKernel>(
        row: &Row<'_, D, P, K>,
    ) -> SVector<f64, D> {
        let NodeMatrices::R1(b) = row.mats else {
            unreachable!("node matrices are checked by the caller")
        };
        // Σ_j V_j (B_i + B_j) F_ij r_ij = B_i Σ_j V_j F_ij r_ij + Σ_j V_j F_ij B_j r_ij
        let mut own = [[0.0; LANES]; D];
        let mut theirs = [[0.0; LANES]; D];
        for_chunks(
            &row.points[row.i],
            row.points,
            row.row,
            row.i,
            |js, r, r2| {
                for l in 0..LANES {
                    let w = row.volumes[js[l]] * row.kernel.grad_factor_r2(r2[l]);
                    let bj = &b[js[l]];
                    for k in 0..D {
                        own[k][l] += r[k][l] * w;
                        let mut br = 0.0;
                        for m in 0..D {
                            br += bj[(k, m)] * r[m][l];
                        }
                        theirs[k][l] += br * w;
                    }
                }
            },
        );
        let own = SVector::<f64, D>::from_fn(|k, _| total(&own[k]));
        b[row.i] * own + SVector::<f64, D>::from_fn(|k, _| total(&theirs[k]))
    }
}

pub(crate) struct Mls;

impl GradientFamily for Mls {
    const NAME: &'static str = "mls";
    const EXACT_DEGREE: Option<usize> = Some(1);
    const NODE_KIND: NodeKind = NodeKind::Mls;
    const ZERO_ROW_SUM: bool = false;
    const FAST_PATH: Option<FastPath> = None;

    #[inline(always)]
    fn coefficient<const D: usize, const P: usize, K: PairKernel>(
        pair: &Pair<'_, D, P, K>,
    ) -> SVector<f64, D> {
        let NodeMatrices::Mls(g) = pair.mats else {
            unreachable!("node matrices are checked by the caller")
        };
        let (i, j, kernel) = (pair.i, pair.j, pair.kernel);
        let w = kernel.value_r2(dist_sq(&pair.points[i], &pair.points[j]));
        let p = SVector::<f64, P>::from_fn(|k, _| {
            if k == 0 {
                1.0
            } else {
                -pair.r[k - 1] / kernel.h()
            }
        });
        g[i] * p * (pair.volumes[i] * w)
    }

    #[inline(always)]
    fn defect_sum<const D: usize, const P: usize, K: PairKernel>(
        row: &Row<'_, D, P, K>,
    ) -> SVector<f64, D> {
        let NodeMatrices::Mls(g) = row.mats else {
            unreachable!("node matrices are checked by the caller")
        };
        let xi = &row.points[row.i];
        let inv_h = 1.0 / row.kernel.h();
        let mut sum = SVector::<f64, D>::zeros();
        for &j in row.row {
            let j = j as usize;
            let xj = &row.points[j];
            let w = row.kernel.value_r2(dist_sq(xi, xj));
            let p = SVector::<f64, P>::from_fn(|k, _| {
                if k == 0 {
                    1.0
                } else {
                    (xi[k - 1] - xj[k - 1]) * inv_h
                }
            });
            sum -= g[j] * p * (row.volumes[j] * w);
        }
        sum / row.volumes[row.i]
    }
}

pub(crate) struct Adami;

impl GradientFamily for Adami {
    const NAME: &'static str = "adami";
    const EXACT_DEGREE: Option<usize> = None;
    const NODE_KIND: NodeKind = NodeKind::None;
    const ZERO_ROW_SUM: bool = false;
    const FAST_PATH: Option<FastPath> = Some(FastPath::Gradient {
        scale: 1.0,
        adami: true,
    });

    #[inline(always)]
    fn coefficient<const D: usize, const P: usize, K: PairKernel>(
        pair: &Pair<'_, D, P, K>,
    ) -> SVector<f64, D> {
        let (vi, vj) = (pair.volumes[pair.i], pair.volumes[pair.j]);
        pair.r * ((vi * vi + vj * vj) * pair.kernel.grad_factor_r2(pair.r.norm_squared()))
    }

    #[inline(always)]
    fn defect_sum<const D: usize, const P: usize, K: PairKernel>(
        row: &Row<'_, D, P, K>,
    ) -> SVector<f64, D> {
        let xi = &row.points[row.i];
        let vi = row.volumes[row.i];
        let mut sum = SVector::<f64, D>::zeros();
        for &j in row.row {
            let j = j as usize;
            let r = diff(xi, &row.points[j]);
            let vj = row.volumes[j];
            sum += r * ((vi * vi + vj * vj) * row.kernel.grad_factor_r2(r.norm_squared()));
        }
        sum / vi
    }
}

/// The gradient families, by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    Sph,
    R0,
    R1,
    Mls,
    Adami,
}

/// `body` with the type `F` standing for `family`'s [`GradientFamily`].
macro_rules! with_family {
    ($family:expr, |$f:ident| $body:expr) => {{
        use $crate::operators::families::{Adami, Family, Mls, Sph, R0, R1};
        match $family {
            Family::Sph => {
                type $f = Sph;
                $body
            }
            Family::R0 => {
                type $f = R0;
                $body
            }
            Family::R1 => {
                type $f = R1;
                $body
            }
            Family::Mls => {
                type $f = Mls;
                $body
            }
            Family::Adami => {
                type $f = Adami;
                $body
            }
        }
    }};
}

pub(crate) use with_family;

impl Family {
    /// Every family, named by the entry of [`Family::NAMES`] at the same place.
    pub const ALL: [Family; 5] = [Self::Sph, Self::R0, Self::R1, Self::Mls, Self::Adami];

    /// The names of [`Family::ALL`]: what [`Family::from_name`] accepts (in any case) and
    /// what `compatcloud._core.GRADIENTS` lists.
    pub const NAMES: [&'static str; 5] = [Sph::NAME, R0::NAME, R1::NAME, Mls::NAME, Adami::NAME];

    /// This family's entry of [`Family::NAMES`].
    pub fn name(self) -> &'static str {
        with_family!(self, |F| F::NAME)
    }

    /// The degree of the polynomials the gradient differentiates exactly: 1 for R1 and
    /// MLS (∇x = I), 0 for R0 (∇1 = 0), none for SPH and Adami's form.
    pub fn exact_degree(self) -> Option<usize> {
        with_family!(self, |F| F::EXACT_DEGREE)
    }

    /// The node matrices the family computes before its coefficients.
    pub fn node_kind(self) -> NodeKind {
        with_family!(self, |F| F::NODE_KIND)
    }

    /// What the family computes at each node before its coefficients, if anything: B_i
    /// for R1, the MLS moment matrices G_i for MLS.
    pub fn node_matrices(self) -> Option<&'static str> {
        match self.node_kind() {
            NodeKind::None => None,
            NodeKind::R1 => Some("B_i"),
            NodeKind::Mls => Some("MLS moment matrices"),
        }
    }

    /// True when the rows of A sum to zero (A_ii = −Σ_{j≠i} A_ij): R0 and R1.
    pub fn zero_row_sum(self) -> bool {
        with_family!(self, |F| F::ZERO_ROW_SUM)
    }

    /// The family's form in the symmetric pair passes, if they take it.
    pub fn fast_path(self) -> Option<FastPath> {
        with_family!(self, |F| F::FAST_PATH)
    }

    /// Parses one of [`Family::NAMES`], in any case.
    pub fn from_name(name: &str) -> Result<Self> {
        let lower = name.to_ascii_lowercase();
        match Self::NAMES.iter().position(|&known| known == lower) {
            Some(k) => Ok(Self::ALL[k]),
            None => Err(CoreError::UnknownName {
                what: "gradient",
                given: name.to_string(),
                expected: &Self::NAMES,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `ALL`, `NAMES`, `name` and `from_name` agree (the arrays are kept by hand), and the
    /// traits are consistent: node matrices go with the linearly exact families.
    #[test]
    fn the_family_table_is_consistent() {
        for (k, family) in Family::ALL.into_iter().enumerate() {
            assert_eq!(Family::NAMES[k], family.name());
            assert_eq!(Family::from_name(family.name()).unwrap(), family);
            assert_eq!(
                Family::from_name(&family.name().to_uppercase()).unwrap(),
                family
            );
            if family.node_kind() != NodeKind::None {
                assert_eq!(family.exact_degree(), Some(1), "{family:?}");
            }
        }
        let unique: std::collections::HashSet<_> = Family::NAMES.iter().collect();
        assert_eq!(unique.len(), Family::ALL.len());
        assert!(Family::from_name("r2").is_err());
    }
}
