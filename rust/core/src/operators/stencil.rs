//! The stencil of the nodal operators: what every pass over the neighbour lists reads,
//! checked once where it enters the core ([`StencilArrays::new`]) and trusted below.

use crate::csr::CsrRef;
use crate::error::{check_per_node, CoreError, Result};
use crate::operators::kernel::Kernel;
use crate::points::{as_points, count_points};

/// The positions x_i, the symmetric neighbour lists (each row naming its node), the
/// kernel W (its support 2h) and the nodal volumes V_i of one cloud, `D` coordinates per
/// node: the argument of every pass over the lists. Made from checked
/// [`StencilArrays`] ([`StencilArrays::of_dim`]).
#[derive(Clone, Copy, Debug)]
pub struct Stencil<'a, const D: usize> {
    pub points: &'a [[f64; D]],
    pub nbrs: CsrRef<'a>,
    pub kernel: &'a Kernel,
    pub volumes: &'a [f64],
}

impl<const D: usize> Stencil<'_, D> {
    /// The number of nodes N.
    pub fn n(&self) -> usize {
        self.points.len()
    }
}

/// A [`Stencil`] as the flat arrays the binding holds (points row-major, `dim` = 2 or 3
/// values per node), checked once by [`StencilArrays::new`]: whole finite points, lists
/// of N rows with valid columns each naming its own node, a kernel normalised in `dim`
/// dimensions, and N positive finite volumes when given (the Shepard volumes are
/// computed from a stencil without them).
#[derive(Clone, Copy, Debug)]
pub struct StencilArrays<'a> {
    points: &'a [f64],
    dim: usize,
    n: usize,
    nbrs: CsrRef<'a>,
    kernel: &'a Kernel,
    volumes: Option<&'a [f64]>,
}

impl<'a> StencilArrays<'a> {
    /// The stencil of these arrays, after checking every one of them.
    pub fn new(
        points: &'a [f64],
        dim: usize,
        nbrs: CsrRef<'a>,
        kernel: &'a Kernel,
        volumes: Option<&'a [f64]>,
    ) -> Result<Self> {
        let n = count_points(points, dim)?;
        check_kernel_dim(kernel, dim)?;
        let nbrs = CsrRef::new(nbrs.offsets, nbrs.indices, n)?;
        check_self_pairs(nbrs)?;
        if let Some(v) = volumes {
            check_volumes(v, n)?;
        }
        Ok(Self {
            points,
            dim,
            n,
            nbrs,
            kernel,
            volumes,
        })
    }

    /// The stencil of arrays that [`Self::new`] checked and that have not changed since
    /// (the binding holds them read-only): nothing is checked again. Arrays that break
    /// the checks make the passes panic on an index, never read out of bounds.
    pub fn trusted(
        points: &'a [f64],
        dim: usize,
        nbrs: CsrRef<'a>,
        kernel: &'a Kernel,
        volumes: Option<&'a [f64]>,
    ) -> Self {
        Self {
            points,
            dim,
            n: points.len() / dim,
            nbrs,
            kernel,
            volumes,
        }
    }

    /// The same stencil with the volumes `volumes` (checked).
    pub fn with_volumes(self, volumes: &'a [f64]) -> Result<Self> {
        check_volumes(volumes, self.n)?;
        Ok(Self {
            volumes: Some(volumes),
            ..self
        })
    }

    /// The number of nodes N.
    pub fn n(&self) -> usize {
        self.n
    }

    /// The dimension d (2 or 3).
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The neighbour lists.
    pub fn nbrs(&self) -> CsrRef<'a> {
        self.nbrs
    }

    /// The kernel.
    pub fn kernel(&self) -> &'a Kernel {
        self.kernel
    }

    /// The points, row-major (N × d).
    pub fn flat_points(&self) -> &'a [f64] {
        self.points
    }

    /// The points as `D`-arrays (`D` = [`Self::dim`]).
    pub fn points<const D: usize>(&self) -> Result<&'a [[f64; D]]> {
        as_points::<D>(self.points)
    }

    /// The volumes, or an error naming them when the stencil has none.
    pub fn volumes(&self) -> Result<&'a [f64]> {
        self.volumes.ok_or(CoreError::InvalidArgument {
            argument: "volumes",
            message: "this operator needs the nodal volumes; the stencil has none".into(),
        })
    }

    /// The typed [`Stencil`] (`D` = [`Self::dim`]; it needs the volumes).
    pub fn of_dim<const D: usize>(&self) -> Result<Stencil<'a, D>> {
        Ok(Stencil {
            points: self.points::<D>()?,
            nbrs: self.nbrs,
            kernel: self.kernel,
            volumes: self.volumes()?,
        })
    }

    /// Checks an array of `width` values per node.
    pub fn check_per_node(
        &self,
        argument: &'static str,
        values: &[f64],
        width: usize,
    ) -> Result<()> {
        check_per_node(argument, values, self.n, width)
    }

    /// Checks an array of `width` values per stored pair (aligned with the lists).
    pub fn check_per_pair(
        &self,
        argument: &'static str,
        values: &[f64],
        width: usize,
    ) -> Result<()> {
        check_per_node(argument, values, self.nbrs.nnz(), width)
    }

    /// Checks `n` flags, one per node.
    pub fn check_flags(&self, argument: &'static str, flags: &[bool]) -> Result<()> {
        if flags.len() == self.n {
            return Ok(());
        }
        Err(CoreError::InvalidArgument {
            argument,
            message: format!("expected {} flags, got {}", self.n, flags.len()),
        })
    }
}

/// Checks that every row lists its own node (R0 and R1 store their diagonal there; the stencil's lists always do).
pub fn check_self_pairs(nbrs: CsrRef<'_>) -> Result<()> {
    match (0..nbrs.n_rows()).find(|&i| !nbrs.row(i).contains(&(i as u32))) {
        None => Ok(()),
        Some(i) => Err(CoreError::InvalidArgument {
            argument: "neighbours",
            message: format!("row {i} does not list node {i} itself"),
        }),
    }
}

/// Checks that the kernel is normalised in `dim` dimensions.
pub fn check_kernel_dim(kernel: &Kernel, dim: usize) -> Result<()> {
    if kernel.dim() == dim {
        return Ok(());
    }
    Err(CoreError::InvalidArgument {
        argument: "kernel",
        message: format!(
            "the kernel is normalised in {}D but the points are {dim}D",
            kernel.dim()
        ),
    })
}

/// Checks N positive finite volumes.
pub fn check_volumes(volumes: &[f64], n: usize) -> Result<()> {
    check_per_node("volumes", volumes, n, 1)?;
    match volumes.iter().position(|&v| v <= 0.0) {
        None => Ok(()),
        Some(i) => Err(CoreError::InvalidArgument {
            argument: "volumes",
            message: format!("volumes must be positive, volumes[{i}] = {}", volumes[i]),
        }),
    }
}
