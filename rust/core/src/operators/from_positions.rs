//! ∇*1 from positions alone, with the volumes and the smallest distance between two
//! nodes: by symmetric pair passes over a cell grid with no neighbour lists
//! ([`crate::operators::pairs`]) when the family and the cloud allow it, otherwise through neighbour
//! lists in tree order ([`TreeNeighbours`]); the results and the errors in input order.

use crate::error::{CoreError, Result};
use crate::neighbours::grid::CellGrid;
use crate::neighbours::permutation::{gather_by, scatter_by_permutation};
use crate::neighbours::search::TreeNeighbours;
use crate::operators::families::Family;
use crate::operators::kernel::Kernel;
use crate::operators::pairs::GridSums;
use crate::operators::stencil::Stencil;
use crate::points::as_points;

/// Where the nodal volumes come from.
#[derive(Clone, Copy, Debug)]
pub enum Volumes<'a> {
    /// V_i = 1/Σ_j W_ij, computed.
    Shepard,
    /// Given by the caller, one per node.
    Given(&'a [f64]),
}

/// The operator whose ∇*1 is computed from positions: the kernel, the gradient family,
/// where the volumes come from and the bound on the condition number of the node
/// matrices.
#[derive(Clone, Copy, Debug)]
pub struct Operator<'a> {
    pub kernel: &'a Kernel,
    pub family: Family,
    pub volumes: Volumes<'a>,
    pub max_condition: f64,
}

impl Operator<'_> {
    /// Checks the operator for `n` nodes in `dim` dimensions.
    pub fn check(&self, n: usize, dim: usize) -> Result<()> {
        crate::operators::stencil::check_kernel_dim(self.kernel, dim)?;
        if let Volumes::Given(v) = self.volumes {
            crate::operators::stencil::check_volumes(v, n)?;
        }
        crate::error::check_max_condition(self.max_condition)
    }
}

/// The state of a cloud for moving it: ∇*1 (N × d), the volumes (N) and the smallest
/// distance between two distinct nodes, all from positions (computed in tree order).
pub struct CloudState {
    pub defect: Vec<f64>,
    pub volumes: Vec<f64>,
    pub min_pair_distance: f64,
}

/// The cell grid of `points` (input order) and its pair sums of ∇*1 ([`GridSums`]),
/// when the family and the cloud allow the pair passes (see [`crate::operators::pairs`]); errors
/// name nodes in input order.
pub(crate) fn grid_sums_of<const D: usize>(
    points: &[f64],
    operator: &Operator<'_>,
) -> Option<Result<(CellGrid<D>, GridSums<D>)>> {
    let Operator {
        kernel,
        family,
        volumes,
        max_condition,
    } = *operator;
    if !crate::operators::pairs::supports(family) {
        return None;
    }
    let grid = CellGrid::<D>::build(as_points::<D>(points).ok()?, kernel.support())?;
    let given = match volumes {
        Volumes::Shepard => None,
        Volumes::Given(v) => Some(gather_by(&grid.perm, v, 1)),
    };
    let sums = crate::with_fixed_kernel!(kernel, |k| crate::operators::pairs::grid_sums(
        &grid,
        &k,
        family,
        given,
        max_condition
    ));
    Some(match sums {
        Ok(sums) => Ok((grid, sums)),
        Err(e) => Err(in_input_order(e, &grid.perm)),
    })
}

/// The from-positions pipeline by symmetric pair passes over a cell grid (no neighbour
/// lists), when the family and the cloud allow it (see [`crate::operators::pairs`]); the volumes
/// are returned only when `want_volumes` (else empty).
pub(crate) fn grid_pipeline<const D: usize>(
    points: &[f64],
    surface: &[f64],
    operator: &Operator<'_>,
    want_volumes: bool,
) -> Option<Result<CloudState>> {
    let (grid, sums) = match grid_sums_of::<D>(points, operator)? {
        Ok(found) => found,
        Err(e) => return Some(Err(e)),
    };
    let surface = surface.as_chunks::<D>().0;
    let perm = &grid.perm;
    let defect = sums.defect_by_perm(perm, surface);
    Some(Ok(CloudState {
        defect: defect.into_flattened(),
        volumes: if want_volumes {
            scatter_by_permutation(perm, &sums.volumes, 1)
        } else {
            Vec::new()
        },
        min_pair_distance: sums.min_pair_distance,
    }))
}

/// The lists, the volumes, ∇*1 and the smallest distance between two nodes (tree order).
type TreeState<const D: usize> = (TreeNeighbours<D>, Vec<f64>, Vec<[f64; D]>, f64);

/// The from-positions pipeline in tree order: the lists, the volumes, ∇*1 and the
/// smallest distance between two nodes.
pub(crate) fn tree_pipeline<const D: usize, const P: usize>(
    points: &[f64],
    surface: &[f64],
    operator: &Operator<'_>,
) -> Result<TreeState<D>> {
    let Operator {
        kernel,
        family,
        volumes,
        max_condition,
    } = *operator;
    let tn = TreeNeighbours::<D>::new(as_points::<D>(points)?, kernel.support())?;
    let pts = &tn.points;
    let nbrs = tn.csr.view();
    let (volumes, closest) = match volumes {
        Volumes::Shepard => crate::operators::volumes::shepard_and_closest::<D>(pts, nbrs, kernel)
            .map_err(|e| in_input_order(e, &tn.perm))?,
        Volumes::Given(v) => (
            tn.to_tree_order(v, 1),
            crate::operators::volumes::min_pair_distance::<D>(pts, nbrs),
        ),
    };
    let surface = tn.to_tree_order(as_points::<D>(surface)?, 1);
    let stencil = Stencil {
        points: pts,
        nbrs,
        kernel,
        volumes: &volumes,
    };
    let g = crate::operators::defect::defect_of_family::<D, P>(
        &stencil,
        &surface,
        family,
        max_condition,
    )
    .map_err(|e| in_input_order(e, &tn.perm))?;
    Ok((tn, volumes, g, closest))
}

/// Maps the node indices of an error from tree order back to input order.
pub fn in_input_order(error: CoreError, perm: &[u32]) -> CoreError {
    match error {
        CoreError::DegenerateNodes {
            operator,
            nodes,
            first,
            detail,
        } => {
            let mut nodes: Vec<usize> = nodes.iter().map(|&s| perm[s] as usize).collect();
            nodes.sort_unstable();
            CoreError::DegenerateNodes {
                operator,
                nodes,
                first: perm[first] as usize,
                detail,
            }
        }
        other => other,
    }
}
