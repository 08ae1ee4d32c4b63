//! The flat entry points: row-major `f64` arrays with `dim` values per node, validated,
//! dispatched to the dimension-generic implementations. This is what the Python binding
//! calls; each function states the formula it evaluates. The operators on neighbour
//! lists take one [`StencilArrays`] (points, lists, kernel, volumes: checked when it is
//! made), the ones from positions alone one [`Operator`] (kernel, family, volumes,
//! condition bound).

use crate::by_dim;
use crate::csr::Csr;
use crate::error::{check_finite, check_max_condition, check_per_node, CoreError, Result};
use crate::neighbours::permutation::scatter_by_permutation;
use crate::operators::families::Family;
use crate::operators::from_positions::{grid_pipeline, tree_pipeline};
use crate::operators::kernel::Kernel;
use crate::operators::node_matrices::NodeMatrices;
use crate::points::{as_points, count_points};

pub use crate::neighbours::search::{brute_force_neighbours, neighbours};
pub use crate::operators::from_positions::{CloudState, Operator, Volumes};
pub use crate::operators::stencil::StencilArrays;

/// (W(r), dW/dr) at the distances `r` (all ≥ 0).
pub fn kernel_values(kernel: &Kernel, r: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
    if let Some(k) = r.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err(CoreError::InvalidArgument {
            argument: "r",
            message: format!(
                "distances must be finite and non-negative, r[{k}] = {}",
                r[k]
            ),
        });
    }
    Ok((
        r.iter().map(|&x| kernel.value_r2(x * x)).collect(),
        r.iter().map(|&x| kernel.derivative(x)).collect(),
    ))
}

/// Shepard volumes V_i = 1/Σ_j W(x_i − x_j) over the neighbour lists (self included).
pub fn shepard_volumes(stencil: &StencilArrays<'_>) -> Result<Vec<f64>> {
    by_dim!(stencil.dim(), |D, P| {
        crate::operators::volumes::shepard_volumes::<D>(
            stencil.points::<D>()?,
            stencil.nbrs(),
            stencil.kernel(),
        )
    })
}

/// The node matrices of `family`, row-major: R1 B_i as (N, d, d), MLS G_i as
/// (N, d, d + 1), empty for SPH, R0 and Adami. Degenerate nodes are an error naming them.
pub fn node_matrices(
    stencil: &StencilArrays<'_>,
    family: Family,
    max_condition: f64,
) -> Result<Vec<f64>> {
    check_max_condition(max_condition)?;
    by_dim!(stencil.dim(), |D, P| {
        crate::operators::renormalisation::node_matrices::<D, P>(
            &stencil.of_dim::<D>()?,
            family,
            max_condition,
        )
        .map(|m| m.to_row_major())
    })
}

/// The gradient coefficients A_ij (row-major (nnz, d), aligned with the CSR) of
/// V_i ∇_i f = Σ_j A_ij f_j. `node_matrices` as returned by [`node_matrices`].
pub fn gradient_coefficients(
    stencil: &StencilArrays<'_>,
    family: Family,
    node_matrices: &[f64],
) -> Result<Vec<f64>> {
    let n = stencil.n();
    by_dim!(stencil.dim(), |D, P| {
        let mats = NodeMatrices::<D, P>::from_row_major(family, node_matrices, n)?;
        crate::operators::gradient::gradient_coefficients::<D, P>(
            &stencil.of_dim::<D>()?,
            family,
            &mats,
        )
    })
}

/// The defect ∇*_i 1 = (Γ_i − Σ_j A_ji)/V_i, row-major (N, d), matrix-free, with the
/// wall terms Γ (`surface`, N × d). The neighbour relation must be symmetric (as
/// [`neighbours`] returns it).
pub fn defect(
    stencil: &StencilArrays<'_>,
    surface: &[f64],
    family: Family,
    node_matrices: &[f64],
) -> Result<Vec<f64>> {
    let n = stencil.n();
    stencil.check_per_node("surface", surface, stencil.dim())?;
    by_dim!(stencil.dim(), |D, P| {
        let mats = NodeMatrices::<D, P>::from_row_major(family, node_matrices, n)?;
        let g = crate::operators::defect::defect::<D, P>(
            &stencil.of_dim::<D>()?,
            as_points::<D>(surface)?,
            family,
            &mats,
        );
        Ok(g.into_iter().flatten().collect())
    })
}

/// ∇*1 from positions alone: neighbours within 2h, volumes, node matrices and the defect,
/// all computed in a spatial order (for memory locality) and returned in input order.
/// SPH, R0 and Adami on clouds a cell grid suits go by symmetric pair passes with no
/// neighbour lists ([`crate::operators::pairs`]); the rest through neighbour lists (a cell-grid or
/// kd-tree search, see [`crate::neighbours::search::TreeNeighbours`]).
pub fn defect_from_positions(
    points: &[f64],
    dim: usize,
    surface: &[f64],
    operator: &Operator<'_>,
) -> Result<Vec<f64>> {
    Ok(state_from_positions(points, dim, surface, operator, false)?.defect)
}

/// M Mᵀ of the least-norm correction (see [`crate::corrections::order1`]) as an N × N CSR
/// pattern and its values; `coefficients` are the A_ij (nnz × d) of the gradient.
pub fn correction_normal_matrix(
    stencil: &StencilArrays<'_>,
    coefficients: &[f64],
) -> Result<(Csr, Vec<f64>)> {
    stencil.check_per_pair("coefficients", coefficients, stencil.dim())?;
    by_dim!(stencil.dim(), |D, P| {
        let s = stencil.of_dim::<D>()?;
        let blocks =
            crate::corrections::order1::gram_blocks::<D>(s.points, s.nbrs, coefficients, s.volumes);
        Ok(crate::corrections::order1::normal_matrix(
            s.nbrs, &blocks, s.volumes,
        ))
    })
}

/// The corrected coefficients A + ΔA (nnz × d) for the multipliers `y` (N × d).
pub fn corrected_coefficients(
    stencil: &StencilArrays<'_>,
    coefficients: &[f64],
    y: &[f64],
) -> Result<Vec<f64>> {
    stencil.check_per_pair("coefficients", coefficients, stencil.dim())?;
    stencil.check_per_node("y", y, stencil.dim())?;
    by_dim!(stencil.dim(), |D, P| {
        let s = stencil.of_dim::<D>()?;
        let blocks =
            crate::corrections::order1::gram_blocks::<D>(s.points, s.nbrs, coefficients, s.volumes);
        Ok(crate::corrections::order1::corrected_coefficients::<D>(
            s.nbrs,
            coefficients,
            &blocks,
            s.volumes,
            as_points::<D>(y)?,
        ))
    })
}

/// The conditions on the test columns of a local correction: their dual exact on P_k
/// (`Dual(k)`, k = 0 or 1), or the rows of the nodal Laplacian K they make exact on
/// P_k (`Laplacian`, degrees 1 to 4; see [`crate::corrections::local::laplacian_columns`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Columns {
    Dual(usize),
    Laplacian(crate::corrections::local::LaplacianDegrees),
}

/// The degrees of a local correction: the trial rows are made exact on P_rows (1 or 2),
/// the test columns meet `columns`. The patch test
/// of degree k needs rows k and `Dual(k − 1)`, or rows 1 and `Laplacian` of least
/// degree k.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LocalDegrees {
    pub rows: usize,
    pub columns: Columns,
}

impl LocalDegrees {
    fn check(&self) -> Result<()> {
        let fine = (1..=2).contains(&self.rows)
            && match self.columns {
                Columns::Dual(k) => k <= 1,
                Columns::Laplacian(d) => {
                    (1..=d.wall).contains(&d.least)
                        && d.wall <= d.interior
                        && d.interior <= crate::corrections::local::MAX_LAPLACIAN_DEGREE
                        && self.rows == 1
                }
            };
        if fine {
            return Ok(());
        }
        Err(CoreError::InvalidArgument {
            argument: "degrees",
            message: format!(
                "rows exact on P1 or P2 with columns dual-exact on P0 or P1, or rows on P1 \
                 with a Laplacian exact on P_least ≤ P_wall ≤ P_interior ≤ P4; got rows \
                 P{} and columns {:?}",
                self.rows, self.columns
            ),
        })
    }
}

/// The local correction of the coefficients A (nnz × d): (trial, test, degree of each
/// node's column), the trial rows made exact on P_rows and the test columns of the
/// constrained nodes made to meet `degrees.columns` (see [`crate::corrections::local`]); the degrees
/// are 0 at the nodes not constrained, and a Laplacian column lowered where its
/// conditions are ill-conditioned is reported by its degree. `walls`: the wall terms Γ
/// (N × d) and which nodes are constrained. Fits worse conditioned than
/// `max_condition` (below the least degree) are `DegenerateNodes` errors.
pub fn local_correction(
    stencil: &StencilArrays<'_>,
    (surface, constrained): (&[f64], &[bool]),
    coefficients: &[f64],
    degrees: LocalDegrees,
    max_condition: f64,
) -> Result<(Vec<f64>, Vec<f64>, Vec<u8>)> {
    let dim = stencil.dim();
    stencil.check_per_node("surface", surface, dim)?;
    stencil.check_per_pair("coefficients", coefficients, dim)?;
    check_max_condition(max_condition)?;
    stencil.check_flags("constrained", constrained)?;
    degrees.check()?;
    by_dim!(dim, |D, P| {
        let s = stencil.of_dim::<D>()?;
        let trial = crate::corrections::local::exact_rows::<D>(
            &s,
            coefficients,
            degrees.rows,
            max_condition,
        )?;
        let (test, reached) = match degrees.columns {
            Columns::Dual(k) => {
                let test = crate::corrections::local::exact_columns::<D>(
                    &s,
                    (as_points::<D>(surface)?, constrained),
                    &trial,
                    k,
                    max_condition,
                )?;
                (
                    test,
                    constrained
                        .iter()
                        .map(|&c| if c { k as u8 } else { 0 })
                        .collect(),
                )
            }
            Columns::Laplacian(asked) => crate::corrections::local::laplacian_columns::<D>(
                &s,
                constrained,
                &trial,
                asked,
                max_condition,
            )?,
        };
        Ok((trial, test, reached))
    })
}

/// The nodal diffusion matrix K = Σ_d (Â^d)ᵀ V⁻¹ A^d + α H_s (N × N CSR, rows sorted) of
/// the trial coefficients A and test coefficients Â (both nnz × d), with the polynomial
/// fit stabilisation H_s of [`crate::corrections::local::FitStabilisation`] when α > 0 (fits of degree
/// `fit_degrees.interior` at the interior nodes, `fit_degrees.wall` at the `boundary`
/// ones; see [`crate::corrections::local::fit_stabilisation`] and [`crate::corrections::local::diffusion_matrix`]).
/// Returns K and the degree of every node's fit (0: no term, or α = 0). An interior node
/// without a quadratic fit better conditioned than `max_condition` is a `DegenerateNodes`
/// error when α > 0.
pub fn nodal_diffusion_matrix(
    stencil: &StencilArrays<'_>,
    trial: &[f64],
    test: &[f64],
    stabilisation: NodalStabilisation<'_>,
    max_condition: f64,
) -> Result<(Csr, Vec<f64>, Vec<u8>)> {
    let (dim, n) = (stencil.dim(), stencil.n());
    stencil.check_per_pair("trial", trial, dim)?;
    stencil.check_per_pair("test", test, dim)?;
    check_max_condition(max_condition)?;
    let NodalStabilisation {
        alpha,
        boundary,
        degrees,
    } = stabilisation;
    if !(alpha.is_finite() && alpha >= 0.0) {
        return Err(CoreError::InvalidArgument {
            argument: "stabilisation",
            message: format!("must be finite and ≥ 0, got {alpha}"),
        });
    }
    stencil.check_flags("boundary", boundary)?;
    for (name, k) in [("interior", degrees.interior), ("wall", degrees.wall)] {
        if !(2..=3).contains(&k) {
            return Err(CoreError::InvalidArgument {
                argument: "fit_degrees",
                message: format!("the {name} degree must be 2 or 3, got {k}"),
            });
        }
    }
    by_dim!(dim, |D, P| {
        let s = stencil.of_dim::<D>()?;
        let blocks = if alpha > 0.0 {
            Some(crate::corrections::local::fit_stabilisation::<D>(
                &s,
                boundary,
                degrees,
                max_condition,
            )?)
        } else {
            None
        };
        let (pattern, values) = crate::corrections::local::diffusion_matrix::<D>(
            s.nbrs,
            trial,
            test,
            s.volumes,
            blocks.as_ref().map(|b| (b, alpha)),
        )?;
        let reached = blocks.map_or_else(|| vec![0; n], |b| b.degrees());
        Ok((pattern, values, reached))
    })
}

/// The stabilisation of [`nodal_diffusion_matrix`]: α, the boundary flags and the fit
/// degrees asked.
#[derive(Clone, Copy, Debug)]
pub struct NodalStabilisation<'a> {
    pub alpha: f64,
    pub boundary: &'a [bool],
    pub degrees: crate::corrections::local::FitDegrees,
}

/// [`defect_from_positions`] that also returns the volumes and the closest pair distance.
pub fn cloud_state(
    points: &[f64],
    dim: usize,
    surface: &[f64],
    operator: &Operator<'_>,
) -> Result<CloudState> {
    state_from_positions(points, dim, surface, operator, true)
}

/// [`cloud_state`], the volumes left empty unless `want_volumes`.
fn state_from_positions(
    points: &[f64],
    dim: usize,
    surface: &[f64],
    operator: &Operator<'_>,
    want_volumes: bool,
) -> Result<CloudState> {
    let n = count_points(points, dim)?;
    check_per_node("surface", surface, n, dim)?;
    operator.check(n, dim)?;
    by_dim!(dim, |D, P| {
        if let Some(state) = grid_pipeline::<D>(points, surface, operator, want_volumes) {
            return state;
        }
        let (tn, vols, g, min_pair_distance) = tree_pipeline::<D, P>(points, surface, operator)?;
        Ok(CloudState {
            defect: scatter_by_permutation(&tn.perm, g.as_flattened(), D),
            volumes: if want_volumes {
                scatter_by_permutation(&tn.perm, &vols, 1)
            } else {
                Vec::new()
            },
            min_pair_distance,
        })
    })
}

fn walls_of<const D: usize>(facets: &[f64]) -> Result<crate::motion::walls::Walls<D>> {
    let (chunks, rest) = facets.as_chunks::<D>();
    if !rest.is_empty() || chunks.len() % D != 0 {
        return Err(CoreError::InvalidArgument {
            argument: "facets",
            message: format!(
                "{} values do not make whole facets of {D} vertices",
                facets.len()
            ),
        });
    }
    check_finite("facets", facets, D * D)?;
    let (faces, _) = chunks.as_chunks::<D>();
    Ok(crate::motion::walls::Walls::new(faces.to_vec()))
}

/// Lower bounds (exact below `probe`) of the distances of the points to the facets
/// (`facets`: F × d vertices × d coordinates).
pub fn wall_distances(points: &[f64], dim: usize, facets: &[f64], probe: f64) -> Result<Vec<f64>> {
    count_points(points, dim)?;
    by_dim!(dim, |D, P| {
        let walls = walls_of::<D>(facets)?;
        Ok(crate::motion::adapt::wall_distances::<D>(
            as_points::<D>(points)?,
            &walls,
            probe,
        ))
    })
}

/// A proposed move of the nodes: which may move (`movable`, N flags), the displacement
/// proposed for each (N × d) and the local spacing the caps are measured in (N).
#[derive(Clone, Copy, Debug)]
pub struct Proposal<'a> {
    pub movable: &'a [bool],
    pub proposed: &'a [f64],
    pub spacing: &'a [f64],
}

/// The walls a move respects: the facets (F × d vertices × d coordinates; empty: no
/// walls) and the current lower bounds of the nodes' distances to them (N).
#[derive(Clone, Copy, Debug)]
pub struct WallBounds<'a> {
    pub facets: &'a [f64],
    pub distance: &'a [f64],
}

/// One capped, wall-respecting move (see [`crate::motion::adapt`]). Returns (new points,
/// new wall-distance bounds, statistics).
pub fn capped_move(
    points: &[f64],
    dim: usize,
    proposal: Proposal<'_>,
    walls: WallBounds<'_>,
    rules: crate::motion::adapt::MoveRules,
) -> Result<(Vec<f64>, Vec<f64>, crate::motion::adapt::MoveStats)> {
    let Proposal {
        movable,
        proposed,
        spacing,
    } = proposal;
    let WallBounds {
        facets,
        distance: wall_distance,
    } = walls;
    let n = count_points(points, dim)?;
    if movable.len() != n {
        return Err(CoreError::InvalidArgument {
            argument: "movable",
            message: format!("expected {n} flags, got {}", movable.len()),
        });
    }
    check_per_node("proposed", proposed, n, dim)?;
    check_per_node("spacing", spacing, n, 1)?;
    check_per_node("wall_distance", wall_distance, n, 1)?;
    for (name, value) in [
        ("max_move", rules.max_move),
        ("min_gap", rules.min_gap),
        ("probe", rules.probe),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(CoreError::InvalidArgument {
                argument: name,
                message: format!("must be finite and non-negative, got {value}"),
            });
        }
    }
    by_dim!(dim, |D, P| {
        let walls = if facets.is_empty() {
            None
        } else {
            Some(walls_of::<D>(facets)?)
        };
        let (y, d, stats) = crate::motion::adapt::capped_move::<D>(
            as_points::<D>(points)?,
            movable,
            as_points::<D>(proposed)?,
            spacing,
            walls.as_ref(),
            wall_distance,
            rules,
        );
        Ok((y.into_flattened(), d, stats))
    })
}
