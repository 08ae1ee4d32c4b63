//! `compatcloud._core`: thin bindings of compatcloud-core. Every function converts its
//! arguments, releases the GIL around the numerical work, calls the core and maps its
//! error onto the Python exceptions of `compatcloud.errors`.

// The return types are tuples of numpy arrays, as Python callers unpack them.
#![allow(clippy::type_complexity)]

use compatcloud_core::api::{self, Volumes};

/// mimalloc keeps the pages of the large per-node and per-pair arrays for the next call:
/// with the system allocator every call at 10⁶ nodes mapped a few hundred MB afresh, and
/// its page faults took up to a third of the time of ∇*1 from positions.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

use compatcloud_core::corrections::spd::Ordering;
use compatcloud_core::corrections::{local, lu, order2, spd};
use compatcloud_core::motion::moving::Offset;
use compatcloud_core::motion::{adapt, fields, moving};
use compatcloud_core::neighbours::search::neighbours_ordered;
use compatcloud_core::operators::families::NodeKind;
use compatcloud_core::operators::renormalisation::DEFAULT_MAX_CONDITION;
use compatcloud_core::{CoreError, Csr, CsrRef, Family, Kernel, KernelKind};
use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString, PyTuple};

/// Heavy work off the GIL, run on a worker of rayon's pool.
trait OffGil {
    /// `work` with the GIL released, on one of rayon's workers: the parallel loops inside
    /// it then start as pushes on that worker's own deque. Called from the Python thread
    /// instead, each loop is injected into the pool while the caller sleeps on a latch
    /// until it ends: two futex round trips a loop, tens of microseconds each on a
    /// virtual machine, and a stage of the advection runs about twenty loops.
    fn off_gil<T: Send>(self, work: impl FnOnce() -> T + Send) -> T;
}

impl OffGil for Python<'_> {
    fn off_gil<T: Send>(self, work: impl FnOnce() -> T + Send) -> T {
        self.detach(|| rayon::scope(|_| work()))
    }
}

/// Maps a core error onto `compatcloud.errors.InputError` / `DegenerateNodesError`.
fn to_py(py: Python<'_>, error: CoreError) -> PyErr {
    let message = error.to_string();
    let build = || -> PyResult<PyErr> {
        let errors = py.import("compatcloud.errors")?;
        let kwargs = PyDict::new(py);
        let class = match &error {
            CoreError::DegenerateNodes { nodes, .. } => {
                kwargs.set_item("nodes", nodes.clone())?;
                errors.getattr("DegenerateNodesError")?
            }
            CoreError::InvalidArgument { argument, .. } => {
                kwargs.set_item("argument", *argument)?;
                errors.getattr("InputError")?
            }
            CoreError::NonFinite { argument, node, .. } => {
                kwargs.set_item("argument", *argument)?;
                kwargs.set_item("node", *node)?;
                errors.getattr("InputError")?
            }
            CoreError::UnknownName { what, .. } => {
                kwargs.set_item("argument", *what)?;
                errors.getattr("InputError")?
            }
        };
        Ok(PyErr::from_value(
            class.call((message.clone(),), Some(&kwargs))?,
        ))
    };
    build()
        .unwrap_or_else(|e| PyRuntimeError::new_err(format!("{message} (while raising it: {e})")))
}

/// `?` for the core's results: the one conversion of a [`CoreError`] into the exception of
/// `compatcloud.errors` it stands for ([`to_py`]).
trait OrPy<T> {
    fn or_py(self) -> PyResult<T>;
}

impl<T> OrPy<T> for Result<T, CoreError> {
    fn or_py(self) -> PyResult<T> {
        self.map_err(|error| Python::attach(|py| to_py(py, error)))
    }
}

fn slice<'a, T: numpy::Element>(
    py: Python<'_>,
    argument: &'static str,
    array: &'a numpy::PyReadonlyArray<'_, T, impl numpy::ndarray::Dimension>,
) -> PyResult<&'a [T]> {
    array.as_slice().map_err(|_| {
        to_py(
            py,
            CoreError::InvalidArgument {
                argument,
                message: "the array must be C-contiguous".into(),
            },
        )
    })
}

fn points_of<'a>(
    py: Python<'_>,
    points: &'a PyReadonlyArray2<'_, f64>,
) -> PyResult<(&'a [f64], usize)> {
    let dim = points.shape()[1];
    Ok((slice(py, "points", points)?, dim))
}

fn kernel_of(name: &str, h: f64, dim: usize) -> PyResult<Kernel> {
    KernelKind::from_name(name)
        .and_then(|kind| Kernel::new(kind, h, dim))
        .or_py()
}

fn family_of(name: &str) -> PyResult<Family> {
    Family::from_name(name).or_py()
}

fn csr_of<'a>(
    py: Python<'_>,
    offsets: &'a PyReadonlyArray1<'_, usize>,
    indices: &'a PyReadonlyArray1<'_, u32>,
) -> PyResult<CsrRef<'a>> {
    Ok(CsrRef {
        offsets: slice(py, "offsets", offsets)?,
        indices: slice(py, "indices", indices)?,
    })
}

/// A sparse matrix for Python: the (row offsets, columns, values) of its CSR.
type MatrixArrays<'py> = (
    Bound<'py, PyArray1<usize>>,
    Bound<'py, PyArray1<u32>>,
    Bound<'py, PyArray1<f64>>,
);

fn matrix_arrays<'py>(py: Python<'py>, (csr, values): (Csr, Vec<f64>)) -> MatrixArrays<'py> {
    (
        PyArray1::from_vec(py, csr.offsets),
        PyArray1::from_vec(py, csr.indices),
        PyArray1::from_vec(py, values),
    )
}

fn matrices_of<'a>(
    py: Python<'_>,
    node_matrices: &'a Option<PyReadonlyArray3<'_, f64>>,
) -> PyResult<&'a [f64]> {
    match node_matrices {
        Some(m) => slice(py, "node_matrices", m),
        None => Ok(&[]),
    }
}

fn rows<'py>(
    py: Python<'py>,
    values: Vec<f64>,
    width: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let n = values.len() / width.max(1);
    PyArray1::from_vec(py, values).reshape([n, width])
}

/// neighbours(points, radius, sort=True) -> (offsets uint64 (N+1,), indices uint32 (nnz,))
///
/// All pairs with |x_i − x_j| < radius (strict; self included), as CSR rows. With
/// sort=True every row lists its neighbours in increasing order; with sort=False in the
/// order of the kd-tree (deterministic: the same for the same points on any run and any
/// number of threads), which is faster.
#[pyfunction]
#[pyo3(signature = (points, radius, sort = true))]
fn neighbours<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    radius: f64,
    sort: bool,
) -> PyResult<(Bound<'py, PyArray1<usize>>, Bound<'py, PyArray1<u32>>)> {
    let (pts, dim) = points_of(py, &points)?;
    let csr = py
        .off_gil(|| neighbours_ordered(pts, dim, radius, sort))
        .or_py()?;
    Ok((
        PyArray1::from_vec(py, csr.offsets),
        PyArray1::from_vec(py, csr.indices),
    ))
}

/// brute_force_neighbours(points, radius): the O(N²) oracle of `neighbours`.
#[pyfunction]
fn brute_force_neighbours<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    radius: f64,
) -> PyResult<(Bound<'py, PyArray1<usize>>, Bound<'py, PyArray1<u32>>)> {
    let (pts, dim) = points_of(py, &points)?;
    let csr = py
        .off_gil(|| api::brute_force_neighbours(pts, dim, radius))
        .or_py()?;
    Ok((
        PyArray1::from_vec(py, csr.offsets),
        PyArray1::from_vec(py, csr.indices),
    ))
}

/// kernel_values(kernel, r, h, dim) -> (W(r), dW/dr)
#[pyfunction]
fn kernel_values<'py>(
    py: Python<'py>,
    kernel: &str,
    r: PyReadonlyArray1<'py, f64>,
    h: f64,
    dim: usize,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
    let k = kernel_of(kernel, h, dim)?;
    let r = slice(py, "r", &r)?;
    let (w, dw) = api::kernel_values(&k, r).or_py()?;
    Ok((PyArray1::from_vec(py, w), PyArray1::from_vec(py, dw)))
}

/// shepard_volumes(points, offsets, indices, kernel, h) -> V (N,)
#[pyfunction]
fn shepard_volumes<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    offsets: PyReadonlyArray1<'py, usize>,
    indices: PyReadonlyArray1<'py, u32>,
    kernel: &str,
    h: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (pts, dim) = points_of(py, &points)?;
    let k = kernel_of(kernel, h, dim)?;
    let nbrs = csr_of(py, &offsets, &indices)?;
    let v = py
        .off_gil(|| api::shepard_volumes_ref(pts, dim, nbrs, &k))
        .or_py()?;
    Ok(PyArray1::from_vec(py, v))
}

/// node_matrices(points, offsets, indices, kernel, h, volumes, gradient, max_condition)
/// -> R1: B (N, d, d); MLS: G (N, d, d+1); None for sph, r0, adami.
#[pyfunction]
#[pyo3(signature = (points, offsets, indices, kernel, h, volumes, gradient, max_condition = DEFAULT_MAX_CONDITION))]
#[allow(clippy::too_many_arguments)]
fn node_matrices<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    offsets: PyReadonlyArray1<'py, usize>,
    indices: PyReadonlyArray1<'py, u32>,
    kernel: &str,
    h: f64,
    volumes: PyReadonlyArray1<'py, f64>,
    gradient: &str,
    max_condition: f64,
) -> PyResult<Option<Bound<'py, PyAny>>> {
    let (pts, dim) = points_of(py, &points)?;
    let k = kernel_of(kernel, h, dim)?;
    let family = family_of(gradient)?;
    let nbrs = csr_of(py, &offsets, &indices)?;
    let v = slice(py, "volumes", &volumes)?;
    let values = py
        .off_gil(|| api::node_matrices(pts, dim, nbrs, &k, v, family, max_condition))
        .or_py()?;
    let cols = match family.node_kind() {
        NodeKind::R1 => dim,
        NodeKind::Mls => dim + 1,
        NodeKind::None => return Ok(None),
    };
    let n = pts.len() / dim;
    Ok(Some(
        PyArray1::from_vec(py, values)
            .reshape([n, dim, cols])?
            .into_any(),
    ))
}

/// gradient_coefficients(points, offsets, indices, kernel, h, volumes, gradient,
/// node_matrices=None) -> A (nnz, d), aligned with the CSR: V_i ∇_i f = Σ_j A_ij f_j.
#[pyfunction]
#[pyo3(signature = (points, offsets, indices, kernel, h, volumes, gradient, node_matrices = None))]
#[allow(clippy::too_many_arguments)]
fn gradient_coefficients<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    offsets: PyReadonlyArray1<'py, usize>,
    indices: PyReadonlyArray1<'py, u32>,
    kernel: &str,
    h: f64,
    volumes: PyReadonlyArray1<'py, f64>,
    gradient: &str,
    node_matrices: Option<PyReadonlyArray3<'py, f64>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (pts, dim) = points_of(py, &points)?;
    let k = kernel_of(kernel, h, dim)?;
    let family = family_of(gradient)?;
    let nbrs = csr_of(py, &offsets, &indices)?;
    let v = slice(py, "volumes", &volumes)?;
    let m = matrices_of(py, &node_matrices)?;
    let a = py
        .off_gil(|| api::gradient_coefficients(pts, dim, nbrs, &k, v, family, m))
        .or_py()?;
    rows(py, a, dim)
}

/// defect(points, offsets, indices, kernel, h, volumes, surface, gradient,
/// node_matrices=None) -> ∇*1 (N, d), matrix-free.
#[pyfunction]
#[pyo3(signature = (points, offsets, indices, kernel, h, volumes, surface, gradient, node_matrices = None))]
#[allow(clippy::too_many_arguments)]
fn defect<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    offsets: PyReadonlyArray1<'py, usize>,
    indices: PyReadonlyArray1<'py, u32>,
    kernel: &str,
    h: f64,
    volumes: PyReadonlyArray1<'py, f64>,
    surface: PyReadonlyArray2<'py, f64>,
    gradient: &str,
    node_matrices: Option<PyReadonlyArray3<'py, f64>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (pts, dim) = points_of(py, &points)?;
    let k = kernel_of(kernel, h, dim)?;
    let family = family_of(gradient)?;
    let nbrs = csr_of(py, &offsets, &indices)?;
    let v = slice(py, "volumes", &volumes)?;
    let s = slice(py, "surface", &surface)?;
    let m = matrices_of(py, &node_matrices)?;
    let g = py
        .off_gil(|| api::defect(pts, dim, nbrs, &k, v, s, family, m))
        .or_py()?;
    rows(py, g, dim)
}

/// defect_from_positions(points, surface, kernel, h, gradient, volumes="shepard",
/// max_condition) -> ∇*1 (N, d): neighbours, volumes, node matrices and defect in one call.
/// `volumes` is "shepard" or an array of N positive volumes.
#[pyfunction]
#[pyo3(signature = (points, surface, kernel, h, gradient, volumes = None, max_condition = DEFAULT_MAX_CONDITION))]
#[allow(clippy::too_many_arguments)]
fn defect_from_positions<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    surface: PyReadonlyArray2<'py, f64>,
    kernel: &str,
    h: f64,
    gradient: &str,
    volumes: Option<Bound<'py, PyAny>>,
    max_condition: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (pts, dim) = points_of(py, &points)?;
    let k = kernel_of(kernel, h, dim)?;
    let family = family_of(gradient)?;
    let s = slice(py, "surface", &surface)?;
    let given = volumes_arg(py, &volumes)?;
    let vols = match &given {
        None => Volumes::Shepard,
        Some(v) => Volumes::Given(slice(py, "volumes", v)?),
    };
    let g = py
        .off_gil(|| api::defect_from_positions(pts, dim, s, &k, family, vols, max_condition))
        .or_py()?;
    rows(py, g, dim)
}

/// correction_normal_matrix(points, offsets, indices, coefficients, volumes)
/// -> (row_offsets uint64, columns uint32, values float64): M Mᵀ of the least-norm
/// correction, N × N CSR with sorted columns.
#[pyfunction]
fn correction_normal_matrix<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    offsets: PyReadonlyArray1<'py, usize>,
    indices: PyReadonlyArray1<'py, u32>,
    coefficients: PyReadonlyArray2<'py, f64>,
    volumes: PyReadonlyArray1<'py, f64>,
) -> PyResult<MatrixArrays<'py>> {
    let (pts, dim) = points_of(py, &points)?;
    let nbrs = csr_of(py, &offsets, &indices)?;
    let a = slice(py, "coefficients", &coefficients)?;
    let v = slice(py, "volumes", &volumes)?;
    let matrix = py
        .off_gil(|| api::correction_normal_matrix(pts, dim, nbrs, a, v))
        .or_py()?;
    Ok(matrix_arrays(py, matrix))
}

/// corrected_coefficients(points, offsets, indices, coefficients, volumes, y)
/// -> A + ΔA (nnz, d) for the multipliers y (N, d) of the correction system.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn corrected_coefficients<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    offsets: PyReadonlyArray1<'py, usize>,
    indices: PyReadonlyArray1<'py, u32>,
    coefficients: PyReadonlyArray2<'py, f64>,
    volumes: PyReadonlyArray1<'py, f64>,
    y: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (pts, dim) = points_of(py, &points)?;
    let nbrs = csr_of(py, &offsets, &indices)?;
    let a = slice(py, "coefficients", &coefficients)?;
    let v = slice(py, "volumes", &volumes)?;
    let yv = slice(py, "y", &y)?;
    let out = py
        .off_gil(|| api::corrected_coefficients(pts, dim, nbrs, a, v, yv))
        .or_py()?;
    rows(py, out, dim)
}

/// local_correction(points, offsets, indices, kernel, h, volumes, surface, constrained,
/// coefficients, rows, columns, column_degrees, max_condition) -> (trial (nnz, d),
/// test (nnz, d), degree (N,) uint8): the trial rows made exact on P_rows, the test
/// columns of the constrained nodes made dual-exact on P_column_degrees[0]
/// (columns="dual") or to make the rows of K exact on P_k (columns="laplacian", k =
/// column_degrees = (interior, wall, least)), each by its own least change (no global
/// system); the degree each column reached.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn local_correction<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    offsets: PyReadonlyArray1<'py, usize>,
    indices: PyReadonlyArray1<'py, u32>,
    kernel: &str,
    h: f64,
    volumes: PyReadonlyArray1<'py, f64>,
    surface: PyReadonlyArray2<'py, f64>,
    constrained: PyReadonlyArray1<'py, bool>,
    coefficients: PyReadonlyArray2<'py, f64>,
    row_degree: usize,
    columns: &str,
    column_degrees: (usize, usize, usize),
    max_condition: f64,
) -> PyResult<LocalArrays<'py>> {
    let (pts, dim) = points_of(py, &points)?;
    let k = kernel_of(kernel, h, dim)?;
    let stencil = api::Stencil {
        points: pts,
        dim,
        nbrs: csr_of(py, &offsets, &indices)?,
        kernel: &k,
        volumes: slice(py, "volumes", &volumes)?,
    };
    let walls = (
        slice(py, "surface", &surface)?,
        slice(py, "constrained", &constrained)?,
    );
    let a = slice(py, "coefficients", &coefficients)?;
    let columns = match columns {
        "dual" => api::Columns::Dual(column_degrees.0),
        "laplacian" => api::Columns::Laplacian(local::LaplacianDegrees {
            interior: column_degrees.0,
            wall: column_degrees.1,
            least: column_degrees.2,
        }),
        other => {
            return Err(compatcloud_core::error::CoreError::InvalidArgument {
                argument: "columns",
                message: format!("must be 'dual' or 'laplacian', got {other:?}"),
            })
            .or_py()
        }
    };
    let degrees = api::LocalDegrees {
        rows: row_degree,
        columns,
    };
    let (trial, test, reached) = py
        .off_gil(|| api::local_correction(&stencil, walls, a, degrees, max_condition))
        .or_py()?;
    Ok((
        rows(py, trial, dim)?,
        rows(py, test, dim)?,
        PyArray1::from_vec(py, reached),
    ))
}

type LocalArrays<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<u8>>,
);

/// nodal_diffusion_matrix(points, offsets, indices, kernel, h, volumes, trial, test,
/// stabilisation, max_condition) -> (offsets, columns, values): the CSR of
/// K = Σ_d Âᵀ V⁻¹ A + α H_s (N × N, rows sorted), H_s the polynomial-fit stabilisation
/// (fits of degree `fit_degrees` = (interior, wall)), and the degree of every node's fit.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn nodal_diffusion_matrix<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    offsets: PyReadonlyArray1<'py, usize>,
    indices: PyReadonlyArray1<'py, u32>,
    kernel: &str,
    h: f64,
    volumes: PyReadonlyArray1<'py, f64>,
    trial: PyReadonlyArray2<'py, f64>,
    test: PyReadonlyArray2<'py, f64>,
    stabilisation: f64,
    boundary: PyReadonlyArray1<'py, bool>,
    fit_degrees: (usize, usize),
    max_condition: f64,
) -> PyResult<(
    Bound<'py, PyArray1<usize>>,
    Bound<'py, PyArray1<u32>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<u8>>,
)> {
    let (pts, dim) = points_of(py, &points)?;
    let k = kernel_of(kernel, h, dim)?;
    let stencil = api::Stencil {
        points: pts,
        dim,
        nbrs: csr_of(py, &offsets, &indices)?,
        kernel: &k,
        volumes: slice(py, "volumes", &volumes)?,
    };
    let a = slice(py, "trial", &trial)?;
    let t = slice(py, "test", &test)?;
    let stabilisation = api::NodalStabilisation {
        alpha: stabilisation,
        boundary: slice(py, "boundary", &boundary)?,
        degrees: local::FitDegrees {
            interior: fit_degrees.0,
            wall: fit_degrees.1,
        },
    };
    let (pattern, values, degrees) = py
        .off_gil(|| api::nodal_diffusion_matrix(&stencil, a, t, stabilisation, max_condition))
        .or_py()?;
    let (offsets, columns, values) = matrix_arrays(py, (pattern, values));
    Ok((offsets, columns, values, PyArray1::from_vec(py, degrees)))
}

fn volumes_arg<'py>(
    py: Python<'py>,
    volumes: &Option<Bound<'py, PyAny>>,
) -> PyResult<Option<PyReadonlyArray1<'py, f64>>> {
    match volumes {
        None => Ok(None),
        Some(obj) if obj.is_instance_of::<PyString>() => {
            let name: String = obj.extract()?;
            if name != "shepard" {
                return Err(to_py(
                    py,
                    CoreError::UnknownName {
                        what: "volumes",
                        given: name,
                        expected: &["shepard", "an array of volumes"],
                    },
                ));
            }
            Ok(None)
        }
        Some(obj) => Ok(Some(obj.extract()?)),
    }
}

/// cloud_state(points, surface, kernel, h, gradient, volumes="shepard", max_condition)
/// -> (∇*1 (N, d), volumes (N,), smallest distance between two distinct nodes).
#[pyfunction]
#[pyo3(signature = (points, surface, kernel, h, gradient, volumes = None, max_condition = DEFAULT_MAX_CONDITION))]
#[allow(clippy::too_many_arguments)]
fn cloud_state<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    surface: PyReadonlyArray2<'py, f64>,
    kernel: &str,
    h: f64,
    gradient: &str,
    volumes: Option<Bound<'py, PyAny>>,
    max_condition: f64,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, f64)> {
    let (pts, dim) = points_of(py, &points)?;
    let k = kernel_of(kernel, h, dim)?;
    let family = family_of(gradient)?;
    let s = slice(py, "surface", &surface)?;
    let given = volumes_arg(py, &volumes)?;
    let vols = match &given {
        None => Volumes::Shepard,
        Some(v) => Volumes::Given(slice(py, "volumes", v)?),
    };
    let state = py
        .off_gil(|| api::cloud_state(pts, dim, s, &k, family, vols, max_condition))
        .or_py()?;
    Ok((
        rows(py, state.defect, dim)?,
        PyArray1::from_vec(py, state.volumes),
        state.min_pair_distance,
    ))
}

/// wall_distances(points, facets (F, d, d), probe) -> min(distance to the facets, 2·probe).
#[pyfunction]
fn wall_distances<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    facets: PyReadonlyArray3<'py, f64>,
    probe: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (pts, dim) = points_of(py, &points)?;
    let f = slice(py, "facets", &facets)?;
    let d = py
        .off_gil(|| api::wall_distances(pts, dim, f, probe))
        .or_py()?;
    Ok(PyArray1::from_vec(py, d))
}

/// capped_move(points, movable, proposed, spacing, facets, wall_distance, max_move,
/// min_gap, probe, parity=False) -> (new points, new wall distances,
/// (max displacement, capped, held back)).
#[pyfunction]
#[pyo3(signature = (points, movable, proposed, spacing, facets, wall_distance, max_move, min_gap, probe, parity = false))]
#[allow(clippy::too_many_arguments)]
fn capped_move<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    movable: PyReadonlyArray1<'py, bool>,
    proposed: PyReadonlyArray2<'py, f64>,
    spacing: PyReadonlyArray1<'py, f64>,
    facets: PyReadonlyArray3<'py, f64>,
    wall_distance: PyReadonlyArray1<'py, f64>,
    max_move: f64,
    min_gap: f64,
    probe: f64,
    parity: bool,
) -> PyResult<(
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    (f64, usize, usize),
)> {
    let (pts, dim) = points_of(py, &points)?;
    let m = slice(py, "movable", &movable)?;
    let p = slice(py, "proposed", &proposed)?;
    let s = slice(py, "spacing", &spacing)?;
    let f = slice(py, "facets", &facets)?;
    let w = slice(py, "wall_distance", &wall_distance)?;
    let rules = adapt::MoveRules {
        max_move,
        min_gap,
        probe,
        parity,
    };
    let (y, d, stats) = py
        .off_gil(|| api::capped_move(pts, dim, m, p, s, f, w, rules))
        .or_py()?;
    Ok((
        rows(py, y, dim)?,
        PyArray1::from_vec(py, d),
        (stats.max_displacement, stats.capped, stats.held_back),
    ))
}

/// taylor_green(points (N, 2) or (N, 3), cells=1) -> v (N, d): the Taylor–Green field
/// with k = cells·π (see compatcloud.advect.taylor_green and taylor_green_3d).
#[pyfunction]
#[pyo3(signature = (points, cells = 1))]
fn taylor_green<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    cells: u32,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (pts, dim) = points_of(py, &points)?;
    let cells = f64::from(cells);
    let v = match dim {
        2 => py.off_gil(|| fields::taylor_green_2d(pts.as_chunks::<2>().0, cells).into_flattened()),
        3 => py.off_gil(|| fields::taylor_green_3d(pts.as_chunks::<3>().0, cells).into_flattened()),
        _ => {
            return Err(to_py(
                py,
                CoreError::InvalidArgument {
                    argument: "points",
                    message: format!("expected 2 or 3 columns, got {dim}"),
                },
            ))
        }
    };
    rows(py, v, dim)
}

enum MovingByDim {
    Two(moving::MovingCloud<2>),
    Three(moving::MovingCloud<3>),
}

/// MovingState(surface, kernel, h, gradient, volumes="shepard", skin=0.0,
/// max_condition): the state of a cloud whose nodes move a little between evaluations;
/// neighbour lists are built at radius 2h + skin and reused while no node has moved by
/// more than skin/2. `evaluate(points)` -> (∇*1 (N, d), volumes (N,), closest pair).
#[pyclass(module = "compatcloud._core")]
struct MovingState {
    inner: std::sync::Mutex<MovingByDim>,
}

#[pymethods]
impl MovingState {
    #[new]
    #[pyo3(signature = (surface, kernel, h, gradient, volumes = None, skin = 0.0, max_condition = DEFAULT_MAX_CONDITION))]
    #[allow(clippy::too_many_arguments)]
    fn new<'py>(
        py: Python<'py>,
        surface: PyReadonlyArray2<'py, f64>,
        kernel: &str,
        h: f64,
        gradient: &str,
        volumes: Option<Bound<'py, PyAny>>,
        skin: f64,
        max_condition: f64,
    ) -> PyResult<Self> {
        let dim = surface.shape()[1];
        let k = kernel_of(kernel, h, dim)?;
        let family = family_of(gradient)?;
        let s = slice(py, "surface", &surface)?;
        compatcloud_core::error::check_finite("surface", s, dim).or_py()?;
        let given = volumes_arg(py, &volumes)?;
        let vols = match &given {
            None => Volumes::Shepard,
            Some(v) => Volumes::Given(slice(py, "volumes", v)?),
        };
        let inner = match dim {
            2 => moving::MovingCloud::<2>::new(
                s.as_chunks::<2>().0.to_vec(),
                k,
                family,
                vols,
                skin,
                max_condition,
            )
            .map(MovingByDim::Two),
            _ => moving::MovingCloud::<3>::new(
                s.as_chunks::<3>().0.to_vec(),
                k,
                family,
                vols,
                skin,
                max_condition,
            )
            .map(MovingByDim::Three),
        }
        .or_py()?;
        Ok(Self {
            inner: std::sync::Mutex::new(inner),
        })
    }

    /// (∇*1 (N, d), volumes (N,), smallest distance between two distinct nodes).
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, f64)> {
        let (pts, dim) = points_of(py, &points)?;
        let state = py
            .off_gil(|| {
                compatcloud_core::error::check_finite("points", pts, dim)?;
                let mut guard = self.inner.lock().expect("a panic poisoned the state");
                match (&mut *guard, dim) {
                    (MovingByDim::Two(m), 2) => m.state(pts.as_chunks::<2>().0),
                    (MovingByDim::Three(m), 3) => m.state(pts.as_chunks::<3>().0),
                    _ => Err(CoreError::InvalidArgument {
                        argument: "points",
                        message: format!("points of dimension {dim} do not match the state"),
                    }),
                }
            })
            .or_py()?;
        Ok((
            rows(py, state.defect, dim)?,
            PyArray1::from_vec(py, state.volumes),
            state.min_pair_distance,
        ))
    }

    /// rate(points, movable, field="taylor_green", cells=1, scale=0.0, by_speed=False,
    /// offset=None, dt=0.0, parts=False, heun=None): dx/dt of an advection with a
    /// built-in field at y = points + dt·offset (y = points without offset): v(y) − c on
    /// the movable nodes, 0 on the others, c = scale·∇*1 (by_speed: scale·|v|·∇*1).
    /// Returns the rate (N, d); with heun=w (needs offset) the increment
    /// w·(offset + rate) in its place (RK2's Heun step for w = dt/2); with parts=True
    /// the tuple (rate, ∇*1, volumes, c).
    #[pyo3(signature = (points, movable, field = "taylor_green", cells = 1, scale = 0.0, by_speed = false, offset = None, dt = 0.0, parts = false, heun = None))]
    #[allow(clippy::too_many_arguments)]
    fn rate<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        movable: PyReadonlyArray1<'py, bool>,
        field: &str,
        cells: u32,
        scale: f64,
        by_speed: bool,
        offset: Option<PyReadonlyArray2<'py, f64>>,
        dt: f64,
        parts: bool,
        heun: Option<f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (pts, dim) = points_of(py, &points)?;
        let invalid = |argument: &'static str, message: String| {
            to_py(py, CoreError::InvalidArgument { argument, message })
        };
        let field = match field {
            "taylor_green" => fields::Field::TaylorGreen {
                cells: f64::from(cells),
            },
            other => {
                return Err(invalid(
                    "field",
                    format!("unknown field {other:?}; the core evaluates \"taylor_green\""),
                ))
            }
        };
        if cells == 0 {
            return Err(invalid("cells", "must be a positive integer, got 0".into()));
        }
        for (argument, value) in [("scale", scale), ("dt", dt), ("heun", heun.unwrap_or(0.0))] {
            if !value.is_finite() {
                return Err(invalid(argument, format!("must be finite, got {value}")));
            }
        }
        if heun.is_some() && offset.is_none() {
            return Err(invalid(
                "heun",
                "the Heun increment w·(offset + rate) needs an offset".into(),
            ));
        }
        let m = slice(py, "movable", &movable)?;
        let k = match &offset {
            None => None,
            Some(o) => {
                if o.shape() != points.shape() {
                    return Err(invalid(
                        "offset",
                        format!("expected shape {:?}, got {:?}", points.shape(), o.shape()),
                    ));
                }
                Some(slice(py, "offset", o)?)
            }
        };
        let shift = moving::Shift { scale, by_speed };
        let rate = py
            .off_gil(|| {
                compatcloud_core::error::check_finite("points", pts, dim)?;
                if let Some(k) = k {
                    compatcloud_core::error::check_finite("offset", k, dim)?;
                }
                let mut guard = self.inner.lock().expect("a panic poisoned the state");
                match (&mut *guard, dim) {
                    (MovingByDim::Two(c), 2) => {
                        let offset = stage_offset(k, dt, heun);
                        c.rate(pts.as_chunks().0, offset, field, shift, m, parts)
                    }
                    (MovingByDim::Three(c), 3) => {
                        let offset = stage_offset(k, dt, heun);
                        c.rate(pts.as_chunks().0, offset, field, shift, m, parts)
                    }
                    _ => Err(CoreError::InvalidArgument {
                        argument: "points",
                        message: format!("points of dimension {dim} do not match the state"),
                    }),
                }
            })
            .or_py()?;
        let values = rows(py, rate.rate, dim)?.into_any();
        match rate.parts {
            None => Ok(values),
            Some((state, c)) => Ok((
                values,
                rows(py, state.defect, dim)?,
                PyArray1::from_vec(py, state.volumes),
                rows(py, c, dim)?,
            )
                .into_pyobject(py)?
                .into_any()),
        }
    }

    /// How many times the neighbour lists were built.
    #[getter]
    fn builds(&self) -> usize {
        match &*self.inner.lock().expect("a panic poisoned the state") {
            MovingByDim::Two(m) => m.builds,
            MovingByDim::Three(m) => m.builds,
        }
    }
}

/// X (n, k) of a factorisation's in-place `solve` of the k columns of `rhs` (n, k):
/// the rows of NumPy made columns for faer and back, the GIL released.
fn solve_columns<'py>(
    py: Python<'py>,
    rhs: &PyReadonlyArray2<'py, f64>,
    n: usize,
    solve: impl Fn(&mut [f64]) -> Result<(), CoreError> + Sync,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (rows, k) = (rhs.shape()[0], rhs.shape()[1]);
    if rows != n {
        return Err(to_py(
            py,
            CoreError::InvalidArgument {
                argument: "rhs",
                message: format!("expected {n} rows, got {rows}"),
            },
        ));
    }
    let values = slice(py, "rhs", rhs)?;
    let solution = py
        .off_gil(|| {
            let mut columns: Vec<f64> = (0..k * rows)
                .map(|c| values[(c % rows) * k + c / rows])
                .collect();
            solve(&mut columns)?;
            Ok((0..k * rows)
                .map(|e| columns[(e % k) * rows + e / k])
                .collect::<Vec<f64>>())
        })
        .or_py()?;
    PyArray1::from_vec(py, solution).reshape([rows, k])
}

/// SparseCholesky(offsets, indices, values, ordering=None): the supernodal Cholesky factor
/// (faer) with the elimination order ``ordering``: "amd" (None, approximate minimum
/// degree), "metis" (METIS's nested dissection) or a permutation of the rows,
/// of the symmetric positive definite matrix whose CSC (or CSR, A being symmetric) arrays
/// these are; only the upper triangle is read. ``solve(rhs)`` solves
/// A X = rhs for rhs of shape (n, k).
#[pyclass(module = "compatcloud._core", frozen)]
struct SparseCholesky {
    inner: spd::Cholesky,
}

#[pymethods]
impl SparseCholesky {
    #[new]
    #[pyo3(signature = (offsets, indices, values, ordering=None))]
    fn new<'py>(
        py: Python<'py>,
        offsets: PyReadonlyArray1<'py, usize>,
        indices: PyReadonlyArray1<'py, u32>,
        values: PyReadonlyArray1<'py, f64>,
        ordering: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Self> {
        let offsets = slice(py, "offsets", &offsets)?;
        let indices = slice(py, "indices", &indices)?;
        let values = slice(py, "values", &values)?;
        let name = ordering.as_ref().and_then(|o| o.extract::<String>().ok());
        let given: Option<PyReadonlyArray1<'py, usize>> = match (&ordering, &name) {
            (Some(o), None) => Some(o.extract()?),
            _ => None,
        };
        let choice = match (name.as_deref(), &given) {
            (None | Some("amd"), None) => Ordering::Amd,
            (Some("metis"), _) => Ordering::Metis,
            (None, Some(order)) => Ordering::Given(slice(py, "ordering", order)?),
            (Some(other), _) => {
                return Err(to_py(
                    py,
                    CoreError::InvalidArgument {
                        argument: "ordering",
                        message: format!(
                        "unknown ordering {other:?}; expected \"amd\", \"metis\" or a permutation"
                    ),
                    },
                ))
            }
        };
        let inner = py
            .off_gil(|| spd::Cholesky::factor_ordered(offsets, indices, values, choice))
            .or_py()?;
        Ok(Self { inner })
    }

    /// Order n of the matrix.
    #[getter]
    fn n(&self) -> usize {
        self.inner.n()
    }

    /// Entries stored for the factor L.
    #[getter]
    fn factor_entries(&self) -> usize {
        self.inner.factor_entries()
    }

    /// X (n, k) with A X = rhs (n, k).
    fn solve<'py>(
        &self,
        py: Python<'py>,
        rhs: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        solve_columns(py, &rhs, self.inner.n(), |columns| {
            self.inner.solve(columns)
        })
    }
}

/// SparseLu(offsets, indices, values): the supernodal LU factors (faer; COLAMD column
/// order, partial pivoting) of the square matrix whose CSC arrays these are.
/// ``solve(rhs)`` solves A X = rhs for rhs of shape (n, k).
#[pyclass(module = "compatcloud._core", frozen)]
struct SparseLu {
    inner: lu::SparseLu,
}

#[pymethods]
impl SparseLu {
    #[new]
    fn new<'py>(
        py: Python<'py>,
        offsets: PyReadonlyArray1<'py, usize>,
        indices: PyReadonlyArray1<'py, u32>,
        values: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Self> {
        let offsets = slice(py, "offsets", &offsets)?;
        let indices = slice(py, "indices", &indices)?;
        let values = slice(py, "values", &values)?;
        let inner = py
            .off_gil(|| lu::SparseLu::factor(offsets, indices, values))
            .or_py()?;
        Ok(Self { inner })
    }

    /// X (n, k) with A X = rhs (n, k).
    fn solve<'py>(
        &self,
        py: Python<'py>,
        rhs: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        solve_columns(py, &rhs, self.inner.n(), |columns| {
            self.inner.solve(columns)
        })
    }
}

/// quadratic_stencils(points, offsets, indices, kernel, h, max_condition) -> (g, fitted):
/// the quadratic MLS gradient stencils g^d_ij (nnz, d) of the nodes whose kernel-weighted
/// quadratic fit exists with a moment condition number ≤ max_condition, zero rows
/// elsewhere, and which nodes have one (N, bool).
#[pyfunction]
fn quadratic_stencils<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    offsets: PyReadonlyArray1<'py, usize>,
    indices: PyReadonlyArray1<'py, u32>,
    kernel: &str,
    h: f64,
    max_condition: f64,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<bool>>)> {
    let (pts, dim) = points_of(py, &points)?;
    let nbrs = csr_of(py, &offsets, &indices)?;
    let k = kernel_of(kernel, h, dim)?;
    let (stencils, fitted) = py
        .off_gil(|| order2::stencils_where_fitted(pts, dim, nbrs, &k, max_condition))
        .or_py()?;
    Ok((rows(py, stencils, dim)?, PyArray1::from_vec(py, fitted)))
}

/// QuadraticCorrection(points, offsets, indices, kernel, h, max_condition): the local
/// blocks of the order-2 correction (quadratic stencils g_i, blocks Π_i), computed once;
/// ``system(index, weights)`` gives S as CSR arrays, ``apply(index, weights, volumes, y)``
/// the corrected coefficients (nnz, d) and volumes (N,).
#[pyclass(module = "compatcloud._core", frozen)]
struct QuadraticCorrection {
    inner: order2::QuadraticCorrection,
    dim: usize,
}

#[pymethods]
impl QuadraticCorrection {
    #[new]
    fn new<'py>(
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        offsets: PyReadonlyArray1<'py, usize>,
        indices: PyReadonlyArray1<'py, u32>,
        kernel: &str,
        h: f64,
        max_condition: f64,
    ) -> PyResult<Self> {
        let (pts, dim) = points_of(py, &points)?;
        let nbrs = csr_of(py, &offsets, &indices)?;
        let k = kernel_of(kernel, h, dim)?;
        let inner = py
            .off_gil(|| order2::QuadraticCorrection::new(pts, dim, nbrs, &k, max_condition))
            .or_py()?;
        Ok(Self { inner, dim })
    }

    /// The quadratic stencils g^d_ij (nnz, d): V_i g_i is exact for quadratic fields.
    fn stencils<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        rows(py, self.inner.stencils().to_vec(), self.dim)
    }

    /// ‖g_i‖² in the kernel metric (N,).
    fn stencil_norms<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.stencil_norms().to_vec())
    }

    /// (row_offsets uint64, columns uint32, values float64) of S.
    fn system<'py>(
        &self,
        py: Python<'py>,
        index: PyReadonlyArray1<'py, u32>,
        weights: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<MatrixArrays<'py>> {
        let index = slice(py, "index", &index)?;
        let weights = slice(py, "weights", &weights)?;
        let matrix = py.off_gil(|| self.inner.system(index, weights)).or_py()?;
        Ok(matrix_arrays(py, matrix))
    }

    /// (row_offsets uint64, columns uint32, values float64) of T, one component's block
    /// of the rows' part of S.
    fn row_system<'py>(
        &self,
        py: Python<'py>,
        index: PyReadonlyArray1<'py, u32>,
    ) -> PyResult<MatrixArrays<'py>> {
        let index = slice(py, "index", &index)?;
        let matrix = py.off_gil(|| self.inner.row_system(index)).or_py()?;
        Ok(matrix_arrays(py, matrix))
    }

    /// (coefficients (nnz, d), volumes (N,)) for the multipliers y.
    fn apply<'py>(
        &self,
        py: Python<'py>,
        index: PyReadonlyArray1<'py, u32>,
        weights: PyReadonlyArray1<'py, f64>,
        volumes: PyReadonlyArray1<'py, f64>,
        y: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>)> {
        let index = slice(py, "index", &index)?;
        let weights = slice(py, "weights", &weights)?;
        let volumes = slice(py, "volumes", &volumes)?;
        let y = slice(py, "y", &y)?;
        let (coefficients, new_volumes) = py
            .off_gil(|| self.inner.apply(index, weights, volumes, y))
            .or_py()?;
        Ok((
            rows(py, coefficients, self.dim)?,
            PyArray1::from_vec(py, new_volumes),
        ))
    }
}

/// The offset of a stage (`MovingState.rate`), its rows of dimension D.
fn stage_offset<const D: usize>(
    k: Option<&[f64]>,
    dt: f64,
    heun: Option<f64>,
) -> Option<Offset<'_, D>> {
    k.map(|k| Offset {
        k: k.as_chunks().0,
        dt,
        heun,
    })
}

/// mimalloc's `purge_delay` option (mimalloc.h, v3): how long freed memory stays
/// mapped before it is given back to the OS, in ms.
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// The purge delay of the extension's heap, unless MIMALLOC_PURGE_DELAY says otherwise:
/// 10 s. With mimalloc's 1 s the arrays of one stage of an advection at 10⁵ nodes (about
/// 26 MB) were given back and faulted in again, as zeroed 2 MB pages, some 30 times per
/// call; with 10 s a loop of calls reuses them, and 10 s after the last call the memory
/// goes back to the OS.
const PURGE_DELAY_MS: std::ffi::c_long = 10_000;

/// The extension module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
        // SAFETY: called once, at import, before the extension's threads allocate
        unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, PURGE_DELAY_MS) };
    }
    m.add("GRADIENTS", PyTuple::new(m.py(), Family::NAMES)?)?;
    let families = PyDict::new(m.py());
    for family in Family::ALL {
        let traits = PyDict::new(m.py());
        traits.set_item("exact_degree", family.exact_degree())?;
        traits.set_item("node_matrices", family.node_matrices())?;
        families.set_item(family.name(), traits)?;
    }
    m.add("FAMILIES", families)?;
    m.add("KERNELS", PyTuple::new(m.py(), KernelKind::NAMES)?)?;
    m.add_function(wrap_pyfunction!(neighbours, m)?)?;
    m.add_function(wrap_pyfunction!(brute_force_neighbours, m)?)?;
    m.add_function(wrap_pyfunction!(kernel_values, m)?)?;
    m.add_function(wrap_pyfunction!(shepard_volumes, m)?)?;
    m.add_function(wrap_pyfunction!(node_matrices, m)?)?;
    m.add_function(wrap_pyfunction!(gradient_coefficients, m)?)?;
    m.add_function(wrap_pyfunction!(defect, m)?)?;
    m.add_function(wrap_pyfunction!(defect_from_positions, m)?)?;
    m.add_function(wrap_pyfunction!(correction_normal_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(corrected_coefficients, m)?)?;
    m.add_function(wrap_pyfunction!(local_correction, m)?)?;
    m.add_function(wrap_pyfunction!(nodal_diffusion_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(cloud_state, m)?)?;
    m.add_function(wrap_pyfunction!(wall_distances, m)?)?;
    m.add_function(wrap_pyfunction!(capped_move, m)?)?;
    m.add_function(wrap_pyfunction!(taylor_green, m)?)?;
    m.add_class::<MovingState>()?;
    m.add_class::<SparseCholesky>()?;
    m.add_class::<SparseLu>()?;
    m.add_class::<QuadraticCorrection>()?;
    m.add_function(wrap_pyfunction!(quadratic_stencils, m)?)?;
    m.add("DEFAULT_MAX_CONDITION", DEFAULT_MAX_CONDITION)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
