//! `compatcloud._core`: thin bindings of compatcloud-core. Every function converts its
//! arguments, releases the GIL around the numerical work, calls the core and maps its
//! error onto the Python exceptions of `compatcloud.errors`.

// The return types are tuples of numpy arrays, as Python callers unpack them.
#![allow(clippy::type_complexity)]

use compatcloud_core::api::{self, StencilArrays, Volumes};

/// mimalloc keeps the pages of the large per-node and per-pair arrays for the next call,
/// where the system allocator maps them afresh on every call and pays their page faults.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

use compatcloud_core::corrections::spd::Ordering;
use compatcloud_core::corrections::{local, lu, order2, spd};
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

/// Stencil(points (N, d), offsets, indices, kernel, h, volumes=None): the stencil of
/// the nodal operators of one cloud — positions, symmetric neighbour lists (CSR, each
/// row naming its node), the kernel of smoothing length h and, for every operator but
/// the Shepard volumes, the nodal volumes (N,). Checked once, when it is made: the
/// positions and volumes are copied, the lists held and made read-only, so that no call
/// checks them again. `with_volumes(v)` gives the stencil with other volumes.
#[pyclass(module = "compatcloud._core", frozen)]
struct Stencil {
    points: std::sync::Arc<[f64]>,
    offsets: Py<PyArray1<usize>>,
    indices: Py<PyArray1<u32>>,
    volumes: Option<std::sync::Arc<[f64]>>,
    kernel: Kernel,
}

impl Stencil {
    fn dim(&self) -> usize {
        self.kernel.dim()
    }

    /// `work` on the stencil (checked when it was made), the GIL released.
    fn run<T: Send>(
        &self,
        py: Python<'_>,
        work: impl FnOnce(&StencilArrays<'_>) -> Result<T, CoreError> + Send,
    ) -> PyResult<T> {
        let (offsets, indices) = (
            self.offsets.bind(py).readonly(),
            self.indices.bind(py).readonly(),
        );
        let nbrs = csr_of(py, &offsets, &indices)?;
        let (points, volumes, kernel) = (&*self.points, self.volumes.as_deref(), &self.kernel);
        let dim = self.dim();
        py.off_gil(|| work(&StencilArrays::trusted(points, dim, nbrs, kernel, volumes)))
            .or_py()
    }
}

/// `array` made read-only (what a [`Stencil`] holds must not change).
fn frozen<'py, T: numpy::Element>(
    array: Bound<'py, PyArray1<T>>,
) -> PyResult<Bound<'py, PyArray1<T>>> {
    let kwargs = PyDict::new(array.py());
    kwargs.set_item("write", false)?;
    array.call_method("setflags", (), Some(&kwargs))?;
    Ok(array)
}

#[pymethods]
impl Stencil {
    #[new]
    #[pyo3(signature = (points, offsets, indices, kernel, h, volumes = None))]
    fn new<'py>(
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        offsets: Bound<'py, PyArray1<usize>>,
        indices: Bound<'py, PyArray1<u32>>,
        kernel: &str,
        h: f64,
        volumes: Option<PyReadonlyArray1<'py, f64>>,
    ) -> PyResult<Self> {
        let (pts, dim) = points_of(py, &points)?;
        let kernel = kernel_of(kernel, h, dim)?;
        let volumes = match &volumes {
            Some(v) => Some(slice(py, "volumes", v)?),
            None => None,
        };
        {
            let (o, i) = (offsets.readonly(), indices.readonly());
            let nbrs = csr_of(py, &o, &i)?;
            py.off_gil(|| StencilArrays::new(pts, dim, nbrs, &kernel, volumes).map(|_| ()))
                .or_py()?;
        }
        Ok(Self {
            points: pts.into(),
            offsets: frozen(offsets)?.unbind(),
            indices: frozen(indices)?.unbind(),
            volumes: volumes.map(Into::into),
            kernel,
        })
    }

    /// The same stencil with the volumes `volumes` (N,), checked.
    fn with_volumes<'py>(
        &self,
        py: Python<'py>,
        volumes: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Self> {
        let v = slice(py, "volumes", &volumes)?;
        compatcloud_core::operators::stencil::check_volumes(v, self.points.len() / self.dim())
            .or_py()?;
        Ok(Self {
            points: self.points.clone(),
            offsets: self.offsets.clone_ref(py),
            indices: self.indices.clone_ref(py),
            volumes: Some(v.into()),
            kernel: self.kernel,
        })
    }

    /// shepard_volumes() -> V (N,): V_i = 1/Σ_j W_ij.
    fn shepard_volumes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let v = self.run(py, api::shepard_volumes)?;
        Ok(PyArray1::from_vec(py, v))
    }

    /// node_matrices(gradient, max_condition) -> R1: B (N, d, d); MLS: G (N, d, d+1);
    /// None for sph, r0, adami.
    #[pyo3(signature = (gradient, max_condition = DEFAULT_MAX_CONDITION))]
    fn node_matrices<'py>(
        &self,
        py: Python<'py>,
        gradient: &str,
        max_condition: f64,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        let family = family_of(gradient)?;
        let values = self.run(py, |s| api::node_matrices(s, family, max_condition))?;
        let dim = self.dim();
        let cols = match family.node_kind() {
            NodeKind::R1 => dim,
            NodeKind::Mls => dim + 1,
            NodeKind::None => return Ok(None),
        };
        let n = values.len() / (dim * cols);
        Ok(Some(
            PyArray1::from_vec(py, values)
                .reshape([n, dim, cols])?
                .into_any(),
        ))
    }

    /// gradient_coefficients(gradient, node_matrices=None) -> A (nnz, d), aligned with
    /// the CSR: V_i ∇_i f = Σ_j A_ij f_j.
    #[pyo3(signature = (gradient, node_matrices = None))]
    fn gradient_coefficients<'py>(
        &self,
        py: Python<'py>,
        gradient: &str,
        node_matrices: Option<PyReadonlyArray3<'py, f64>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let family = family_of(gradient)?;
        let m = matrices_of(py, &node_matrices)?;
        let a = self.run(py, |s| api::gradient_coefficients(s, family, m))?;
        rows(py, a, self.dim())
    }

    /// defect(surface, gradient, node_matrices=None) -> ∇*1 (N, d), matrix-free.
    #[pyo3(signature = (surface, gradient, node_matrices = None))]
    fn defect<'py>(
        &self,
        py: Python<'py>,
        surface: PyReadonlyArray2<'py, f64>,
        gradient: &str,
        node_matrices: Option<PyReadonlyArray3<'py, f64>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let family = family_of(gradient)?;
        let s = slice(py, "surface", &surface)?;
        let m = matrices_of(py, &node_matrices)?;
        let g = self.run(py, |st| api::defect(st, s, family, m))?;
        rows(py, g, self.dim())
    }

    /// correction_normal_matrix(coefficients) -> (row_offsets uint64, columns uint32,
    /// values float64): M Mᵀ of the least-norm correction, N × N CSR, sorted columns.
    fn correction_normal_matrix<'py>(
        &self,
        py: Python<'py>,
        coefficients: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<MatrixArrays<'py>> {
        let a = slice(py, "coefficients", &coefficients)?;
        let matrix = self.run(py, |s| api::correction_normal_matrix(s, a))?;
        Ok(matrix_arrays(py, matrix))
    }

    /// corrected_coefficients(coefficients, y) -> A + ΔA (nnz, d) for the multipliers y
    /// (N, d) of the correction system.
    fn corrected_coefficients<'py>(
        &self,
        py: Python<'py>,
        coefficients: PyReadonlyArray2<'py, f64>,
        y: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let a = slice(py, "coefficients", &coefficients)?;
        let yv = slice(py, "y", &y)?;
        let out = self.run(py, |s| api::corrected_coefficients(s, a, yv))?;
        rows(py, out, self.dim())
    }

    /// local_correction(walls=(surface, constrained), coefficients, degrees=(rows,
    /// columns, column_degrees), max_condition) -> (trial (nnz, d), test (nnz, d),
    /// degree (N,) uint8): the trial rows made exact on P_rows, the test columns of the
    /// constrained nodes made dual-exact on P_column_degrees[0] (columns="dual") or to
    /// make the rows of K exact on P_k (columns="laplacian", k = column_degrees =
    /// (interior, wall, least)), each by its own least change (no global system); the
    /// degree each column reached.
    fn local_correction<'py>(
        &self,
        py: Python<'py>,
        walls: (PyReadonlyArray2<'py, f64>, PyReadonlyArray1<'py, bool>),
        coefficients: PyReadonlyArray2<'py, f64>,
        degrees: (usize, String, (usize, usize, usize)),
        max_condition: f64,
    ) -> PyResult<LocalArrays<'py>> {
        let walls = (
            slice(py, "surface", &walls.0)?,
            slice(py, "constrained", &walls.1)?,
        );
        let a = slice(py, "coefficients", &coefficients)?;
        let (row_degree, columns, column_degrees) = degrees;
        let columns = match columns.as_str() {
            "dual" => api::Columns::Dual(column_degrees.0),
            "laplacian" => api::Columns::Laplacian(local::LaplacianDegrees {
                interior: column_degrees.0,
                wall: column_degrees.1,
                least: column_degrees.2,
            }),
            other => {
                return Err(CoreError::InvalidArgument {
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
        let (trial, test, reached) = self.run(py, |s| {
            api::local_correction(s, walls, a, degrees, max_condition)
        })?;
        let dim = self.dim();
        Ok((
            rows(py, trial, dim)?,
            rows(py, test, dim)?,
            PyArray1::from_vec(py, reached),
        ))
    }

    /// nodal_diffusion_matrix(trial, test, stabilisation=(alpha, boundary, fit_degrees),
    /// max_condition) -> (offsets, columns, values, degrees): the CSR of
    /// K = Σ_d Âᵀ V⁻¹ A + α H_s (N × N, rows sorted), H_s the polynomial-fit
    /// stabilisation (fits of degree `fit_degrees` = (interior, wall)), and the degree of
    /// every node's fit.
    fn nodal_diffusion_matrix<'py>(
        &self,
        py: Python<'py>,
        trial: PyReadonlyArray2<'py, f64>,
        test: PyReadonlyArray2<'py, f64>,
        stabilisation: (f64, PyReadonlyArray1<'py, bool>, (usize, usize)),
        max_condition: f64,
    ) -> PyResult<(
        Bound<'py, PyArray1<usize>>,
        Bound<'py, PyArray1<u32>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<u8>>,
    )> {
        let a = slice(py, "trial", &trial)?;
        let t = slice(py, "test", &test)?;
        let (alpha, boundary, fit_degrees) = &stabilisation;
        let stabilisation = api::NodalStabilisation {
            alpha: *alpha,
            boundary: slice(py, "boundary", boundary)?,
            degrees: local::FitDegrees {
                interior: fit_degrees.0,
                wall: fit_degrees.1,
            },
        };
        let (pattern, values, degrees) = self.run(py, |s| {
            api::nodal_diffusion_matrix(s, a, t, stabilisation, max_condition)
        })?;
        let (offsets, columns, values) = matrix_arrays(py, (pattern, values));
        Ok((offsets, columns, values, PyArray1::from_vec(py, degrees)))
    }

    /// quadratic_stencils(max_condition) -> (g, fitted): the quadratic MLS gradient
    /// stencils g^d_ij (nnz, d) of the nodes whose kernel-weighted quadratic fit exists
    /// with a moment condition number ≤ max_condition, zero rows elsewhere, and which
    /// nodes have one (N, bool).
    fn quadratic_stencils<'py>(
        &self,
        py: Python<'py>,
        max_condition: f64,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<bool>>)> {
        let (stencils, fitted) =
            self.run(py, |s| order2::stencils_where_fitted(s, max_condition))?;
        Ok((
            rows(py, stencils, self.dim())?,
            PyArray1::from_vec(py, fitted),
        ))
    }

    /// The number of nodes N.
    #[getter]
    fn n(&self) -> usize {
        self.points.len() / self.dim()
    }
}

type LocalArrays<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<u8>>,
);

/// Operator(kernel, h, gradient, volumes="shepard", max_condition): the operator whose
/// ∇*1 is computed from positions alone (`defect_from_positions`, `cloud_state`,
/// `MovingState`): the kernel of smoothing length h, the gradient family, the volumes
/// ("shepard" or N positive volumes) and the bound on the condition number of the node
/// matrices.
#[pyclass(module = "compatcloud._core", frozen)]
struct Operator {
    kernel: String,
    h: f64,
    family: Family,
    volumes: Option<Py<PyArray1<f64>>>,
    max_condition: f64,
}

#[pymethods]
impl Operator {
    #[new]
    #[pyo3(signature = (kernel, h, gradient, volumes = None, max_condition = DEFAULT_MAX_CONDITION))]
    fn new<'py>(
        py: Python<'py>,
        kernel: &str,
        h: f64,
        gradient: &str,
        volumes: Option<Bound<'py, PyAny>>,
        max_condition: f64,
    ) -> PyResult<Self> {
        KernelKind::from_name(kernel).or_py()?;
        let volumes = volumes_arg(py, &volumes)?;
        Ok(Self {
            kernel: kernel.to_owned(),
            h,
            family: family_of(gradient)?,
            volumes: volumes.map(Bound::unbind),
            max_condition,
        })
    }
}

impl Operator {
    /// `work` on the core's operator for `dim`-D points, the GIL released.
    fn run<T: Send>(
        &self,
        py: Python<'_>,
        dim: usize,
        work: impl FnOnce(&api::Operator<'_>) -> Result<T, CoreError> + Send,
    ) -> PyResult<T> {
        let kernel = kernel_of(&self.kernel, self.h, dim)?;
        let given = self.volumes.as_ref().map(|v| v.bind(py).readonly());
        let volumes = match &given {
            None => Volumes::Shepard,
            Some(v) => Volumes::Given(slice(py, "volumes", v)?),
        };
        let operator = api::Operator {
            kernel: &kernel,
            family: self.family,
            volumes,
            max_condition: self.max_condition,
        };
        py.off_gil(|| work(&operator)).or_py()
    }
}

/// defect_from_positions(points, surface, operator) -> ∇*1 (N, d): neighbours, volumes,
/// node matrices and defect in one call.
#[pyfunction]
fn defect_from_positions<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    surface: PyReadonlyArray2<'py, f64>,
    operator: &Operator,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (pts, dim) = points_of(py, &points)?;
    let s = slice(py, "surface", &surface)?;
    let g = operator.run(py, dim, |op| api::defect_from_positions(pts, dim, s, op))?;
    rows(py, g, dim)
}

/// cloud_state(points, surface, operator) -> (∇*1 (N, d), volumes (N,), smallest
/// distance between two distinct nodes).
#[pyfunction]
fn cloud_state<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    surface: PyReadonlyArray2<'py, f64>,
    operator: &Operator,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, f64)> {
    let (pts, dim) = points_of(py, &points)?;
    let s = slice(py, "surface", &surface)?;
    let state = operator.run(py, dim, |op| api::cloud_state(pts, dim, s, op))?;
    Ok((
        rows(py, state.defect, dim)?,
        PyArray1::from_vec(py, state.volumes),
        state.min_pair_distance,
    ))
}

fn volumes_arg<'py>(
    py: Python<'py>,
    volumes: &Option<Bound<'py, PyAny>>,
) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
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

/// capped_move(points, proposal=(movable, proposed, spacing), walls=(facets,
/// wall_distance), rules=(max_move, min_gap, probe, parity)) -> (new points, new wall
/// distances, (max displacement, capped, held back)).
#[pyfunction]
fn capped_move<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    proposal: (
        PyReadonlyArray1<'py, bool>,
        PyReadonlyArray2<'py, f64>,
        PyReadonlyArray1<'py, f64>,
    ),
    walls: (PyReadonlyArray3<'py, f64>, PyReadonlyArray1<'py, f64>),
    rules: (f64, f64, f64, bool),
) -> PyResult<(
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    (f64, usize, usize),
)> {
    let (pts, dim) = points_of(py, &points)?;
    let proposal = api::Proposal {
        movable: slice(py, "movable", &proposal.0)?,
        proposed: slice(py, "proposed", &proposal.1)?,
        spacing: slice(py, "spacing", &proposal.2)?,
    };
    let walls = api::WallBounds {
        facets: slice(py, "facets", &walls.0)?,
        distance: slice(py, "wall_distance", &walls.1)?,
    };
    let (max_move, min_gap, probe, parity) = rules;
    let rules = adapt::MoveRules {
        max_move,
        min_gap,
        probe,
        parity,
    };
    let (y, d, stats) = py
        .off_gil(|| api::capped_move(pts, dim, proposal, walls, rules))
        .or_py()?;
    Ok((
        rows(py, y, dim)?,
        PyArray1::from_vec(py, d),
        (stats.max_displacement, stats.capped, stats.held_back),
    ))
}

/// taylor_green(points (N, 2) or (N, 3), cells=1) -> v (N, d): the Taylor–Green field
/// with k = cells·π (see compatcloud.motion.advect.taylor_green and taylor_green_3d).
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

/// MovingState(surface, operator, skin=0.0): the state of a cloud whose nodes move a
/// little between evaluations, for the `Operator` `operator`; neighbour lists are built
/// at radius 2h + skin and reused while no node has moved by more than skin/2.
/// `evaluate(points)` -> (∇*1 (N, d), volumes (N,), closest pair).
#[pyclass(module = "compatcloud._core")]
struct MovingState {
    inner: std::sync::Mutex<moving::MovingState>,
    dim: usize,
}

/// The advection of a rate: the built-in field (name, cells), the shift (scale,
/// by_speed) and the movable flags.
type AdvectionArgs<'py> = (PyReadonlyArray1<'py, bool>, (String, u32), (f64, bool));

/// The stage of a rate: (offset (N, d), dt, heun weight or None).
type StageArgs<'py> = (PyReadonlyArray2<'py, f64>, f64, Option<f64>);

impl MovingState {
    /// `work` on the state with the arguments of a rate, the GIL released.
    fn with_rate_args<'py, T: Send>(
        &self,
        py: Python<'py>,
        points: &PyReadonlyArray2<'py, f64>,
        advection: &AdvectionArgs<'py>,
        stage: &Option<StageArgs<'py>>,
        work: impl FnOnce(
                &mut moving::MovingState,
                &[f64],
                moving::Advection<'_>,
                Option<moving::FlatOffset<'_>>,
            ) -> Result<T, CoreError>
            + Send,
    ) -> PyResult<T> {
        let pts = self.points(py, points)?;
        let (movable, (name, cells), (scale, by_speed)) = advection;
        let advection = moving::Advection {
            field: fields::Field::from_name(name, *cells).or_py()?,
            shift: moving::Shift {
                scale: *scale,
                by_speed: *by_speed,
            },
            movable: slice(py, "movable", movable)?,
        };
        let offset = match stage {
            None => None,
            Some((k, dt, heun)) => Some(moving::FlatOffset {
                k: slice(py, "offset", k)?,
                dt: *dt,
                heun: *heun,
            }),
        };
        py.off_gil(|| {
            let mut state = self.inner.lock().expect("a panic poisoned the state");
            work(&mut state, pts, advection, offset)
        })
        .or_py()
    }

    /// The points (N, d) of an evaluation, of the state's dimension.
    fn points<'a>(
        &self,
        py: Python<'_>,
        points: &'a PyReadonlyArray2<'_, f64>,
    ) -> PyResult<&'a [f64]> {
        let (pts, dim) = points_of(py, points)?;
        if dim != self.dim {
            return Err(to_py(
                py,
                CoreError::InvalidArgument {
                    argument: "points",
                    message: format!(
                        "points of dimension {dim} do not match the state ({}D)",
                        self.dim
                    ),
                },
            ));
        }
        Ok(pts)
    }
}

#[pymethods]
impl MovingState {
    #[new]
    #[pyo3(signature = (surface, operator, skin = 0.0))]
    fn new<'py>(
        py: Python<'py>,
        surface: PyReadonlyArray2<'py, f64>,
        operator: &Operator,
        skin: f64,
    ) -> PyResult<Self> {
        let dim = surface.shape()[1];
        let s = slice(py, "surface", &surface)?;
        let inner = operator.run(py, dim, |op| moving::MovingState::new(s, dim, op, skin))?;
        Ok(Self {
            inner: std::sync::Mutex::new(inner),
            dim,
        })
    }

    /// (∇*1 (N, d), volumes (N,), smallest distance between two distinct nodes).
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, f64)> {
        let pts = self.points(py, &points)?;
        let state = py
            .off_gil(|| {
                let mut guard = self.inner.lock().expect("a panic poisoned the state");
                guard.state(pts)
            })
            .or_py()?;
        Ok((
            rows(py, state.defect, self.dim)?,
            PyArray1::from_vec(py, state.volumes),
            state.min_pair_distance,
        ))
    }

    /// rate(points, advection=(movable, (field, cells), (scale, by_speed)), stage=None)
    /// -> dx/dt (N, d) of an advection with a built-in field ("taylor_green") at
    /// y = points + dt·offset for stage = (offset, dt, heun) (y = points without a
    /// stage): v(y) − c on the movable nodes, 0 on the others, c = scale·∇*1 (by_speed:
    /// scale·|v|·∇*1). With a heun weight w the increment w·(offset + rate) in its
    /// place (RK2's Heun step for w = dt/2).
    #[pyo3(signature = (points, advection, stage = None))]
    fn rate<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        advection: AdvectionArgs<'py>,
        stage: Option<StageArgs<'py>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let rate = self.with_rate_args(py, &points, &advection, &stage, |s, x, a, o| {
            s.rate(x, a, o)
        })?;
        rows(py, rate, self.dim)
    }

    /// rate_parts(points, advection, stage=None) -> (rate, ∇*1, volumes, c): `rate` and
    /// what it is made of at y (c on every node).
    #[pyo3(signature = (points, advection, stage = None))]
    fn rate_parts<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        advection: AdvectionArgs<'py>,
        stage: Option<StageArgs<'py>>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray2<f64>>,
    )> {
        let parts = self.with_rate_args(py, &points, &advection, &stage, |s, x, a, o| {
            s.rate_with_parts(x, a, o)
        })?;
        Ok((
            rows(py, parts.rate, self.dim)?,
            rows(py, parts.state.defect, self.dim)?,
            PyArray1::from_vec(py, parts.state.volumes),
            rows(py, parts.shift, self.dim)?,
        ))
    }

    /// How many times the neighbour lists were built.
    #[getter]
    fn builds(&self) -> usize {
        self.inner
            .lock()
            .expect("a panic poisoned the state")
            .builds()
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

/// QuadraticCorrection(stencil, max_condition): the local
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
    fn new(py: Python<'_>, stencil: &Stencil, max_condition: f64) -> PyResult<Self> {
        let inner = stencil.run(py, |s| order2::QuadraticCorrection::new(s, max_condition))?;
        Ok(Self {
            inner,
            dim: stencil.dim(),
        })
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

/// mimalloc's `purge_delay` option (mimalloc.h, v3): how long freed memory stays
/// mapped before it is given back to the OS, in ms.
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// The purge delay of the extension's heap, unless MIMALLOC_PURGE_DELAY says otherwise:
/// 10 s. With mimalloc's 1 s the arrays of the stages of an advection are given back and
/// faulted in again, as zeroed pages, within one call; with 10 s a loop of calls reuses
/// them, and 10 s after the last call the memory goes back to the OS.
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
    m.add_function(wrap_pyfunction!(defect_from_positions, m)?)?;
    m.add_function(wrap_pyfunction!(cloud_state, m)?)?;
    m.add_function(wrap_pyfunction!(wall_distances, m)?)?;
    m.add_function(wrap_pyfunction!(capped_move, m)?)?;
    m.add_function(wrap_pyfunction!(taylor_green, m)?)?;
    m.add_class::<Stencil>()?;
    m.add_class::<Operator>()?;
    m.add_class::<MovingState>()?;
    m.add_class::<SparseCholesky>()?;
    m.add_class::<SparseLu>()?;
    m.add_class::<QuadraticCorrection>()?;
    m.add("DEFAULT_MAX_CONDITION", DEFAULT_MAX_CONDITION)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
