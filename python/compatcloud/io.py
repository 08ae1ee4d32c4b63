"""Clouds to and from files: VTK snapshots with their fields, time series, your own cloud.

Writing (:func:`write_vtk`, through meshio): one VTK unstructured grid per cloud, the
format its suffix names (:data:`VTK_SUFFIXES`: ``.vtu``, VTK XML; ``.vtk``, legacy VTK
4.2, binary; any other suffix is refused), every node a ``vertex`` cell, the boundary
facets (when the cloud has them) as ``line`` (2D) or ``triangle`` (3D) cells, and these
point data:

================== ========== ===============================================
name               components what it holds
================== ========== ===============================================
``boundary``       1 (uint8)  1 on the boundary nodes ∂C, 0 inside
``surface``        3          Γ_i, the boundary quadrature vector (length^(d−1))
``volume``         1          V_i, the nodal volume (length^d)
``defect``         3          ∇*_i 1, the dual gradient of 1 (1/length)
``defect_norm``    1          |∇*_i 1| (1/length)
================== ========== ===============================================

plus any extra field passed in ``fields`` (e.g. ``{"solution": u, "error": u - exact}``).
2D vectors are written with a zero third component so that ParaView treats them as
vectors (Glyph, Stream Tracer); 2D points likewise get z = 0.

A time series (:func:`write_vtk_series`, :func:`write_advect_vtk`) is a ParaView data
collection ``DIR/NAME.pvd`` (VTK's ``Collection`` XML, which ParaView and VisIt read)
and one ``.vtu`` per snapshot in ``DIR/NAME/`` (the layout ParaView's own ``.pvd``
writer uses): each ``<DataSet timestep="t" file="NAME/NAME_0000.vtu"/>`` names one
snapshot, its path relative to the ``.pvd``. Opening the ``.pvd`` in ParaView loads the
run as an animation over t.

The cloud's own numbers go with it: the file carries dx, |Ω|, the name and the adapted
flag as VTK field data (``FieldData`` arrays ``dx``, ``measure``, ``name``, the UTF-8
bytes of the name, and ``adapted``, 0 or 1), the facets as cells; :func:`load_cloud`
reads them back.

Reading (:func:`load_cloud`) takes a user's cloud with its boundary from

* ``.csv``: a header row naming the columns ``x, y[, z], boundary, surface_x,
  surface_y[, surface_z]`` (any order, extra columns ignored, ``#`` comment lines
  skipped); ``boundary`` is 0 or 1, ``surface_*`` the components of Γ_i (zero on
  interior nodes). Comment lines ``# dx = …``, ``# measure = …``, ``# name = …``,
  ``# adapted = true|false`` and ``# facet = i j[ k]`` (one per facet: the node rows of
  its corners, counted from 0) before the header give dx, |Ω|, the name, the adapted
  flag (:attr:`Cloud.adapted <compatcloud.geometry.cloud.Cloud>`) and the facets;
* ``.npy``: a structured array with the CSV's field names, or a plain (N, 2d + 1) array
  whose columns are in the CSV's order ``x, y[, z], boundary, surface_x, …``;
* ``.npz``: arrays named like the :class:`~compatcloud.geometry.cloud.Cloud` attributes,
  ``points`` (N, d), ``boundary`` (N,) (bool or 0/1), ``surface`` (N, d), and optionally
  ``facets`` (F, d) int, ``dx``, ``measure`` (scalars), ``name`` (a string) and
  ``adapted`` (a boolean);
* any mesh format meshio reads (``.vtu``, ``.vtk``, ``.xdmf``, …): the points, point
  data ``boundary`` and ``surface`` (as :func:`write_vtk` writes them), the ``line``
  (2D) or ``triangle`` (3D) cells as facets. d = 2 when every z is 0.

What a file does not carry defaults as in :func:`~compatcloud.geometry.generators.from_arrays`.
:func:`save_cloud` writes ``.csv`` and ``.npz``, both with dx, |Ω|, the name, the
adapted flag and the facets, so that a saved cloud loads back with the same numbers; it
refuses ``.npy``, which holds one array and would lose them.
"""

from __future__ import annotations

import csv
import warnings
import xml.etree.ElementTree as ElementTree
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .errors import InputError
from .geometry.cloud import Cloud
from .geometry.generators import boundary_flags, from_arrays
from .operators.kernels import DEFAULT_KERNEL
from .operators.nodal import DEFAULT_HFAC, Operators

__all__ = ["load_cloud", "save_cloud", "write_advect_vtk", "write_vtk", "write_vtk_series"]

BUILTIN_FIELDS = ("boundary", "surface", "volume", "defect", "defect_norm")
"""The point data :func:`write_vtk` always writes (the last three with ``compatibility``)."""

AXES = ("x", "y", "z")

VTK_SUFFIXES = {".vtu": "vtu", ".vtk": "vtk42"}
"""The suffixes :func:`write_vtk` writes and the meshio format of each (VTK XML, legacy
VTK), both read back by :func:`load_cloud` with every number they carry."""

FACET_CELLS = {2: "line", 3: "triangle"}
"""The meshio cell type of a boundary facet, by dimension."""


def _meshio():
    """meshio, imported on first use (it is slow to import)."""
    import meshio

    return meshio


# --- writing VTK ------------------------------------------------------------------------


def write_vtk(
    path,
    cloud: Cloud,
    fields: Mapping[str, np.ndarray] | None = None,
    *,
    operators: Operators | None = None,
    gradient: str = "r1",
    kernel: str = DEFAULT_KERNEL,
    hfac: float = DEFAULT_HFAC,
    volumes="shepard",
    compatibility: bool = True,
) -> Path:
    """Writes ``cloud`` and its fields to the VTK file ``path``; returns the path.

    The suffix names the format (:data:`VTK_SUFFIXES`): ``.vtu`` VTK XML, ``.vtk`` legacy
    VTK 4.2 (binary); another suffix is an InputError, before anything is computed.

    The compatibility fields (``volume``, ``defect`` = ∇*1, ``defect_norm`` = |∇*_i 1|)
    are those of ``operators`` when given (its cloud must be ``cloud``), otherwise of
    ``Operators(cloud, gradient, kernel, hfac, volumes)``; ``compatibility=False`` leaves
    them out. ``fields`` maps extra names to nodal arrays of shape (N,) or (N, k).
    """
    if not isinstance(cloud, Cloud):
        raise InputError(
            f"cloud must be a compatcloud.Cloud, got {type(cloud).__name__}", argument="cloud"
        )
    path = Path(path)
    file_format = _vtk_format(path)
    data = {
        "boundary": cloud.boundary.astype(np.uint8),
        "surface": _as_vtk_vector(cloud.surface, cloud.dim),
    }
    if compatibility:
        ops = _operators_of(cloud, operators, gradient, kernel, hfac, volumes)
        data.update(_compatibility_fields(ops))
    data.update(_extra_fields(fields, cloud, legacy=file_format == "vtk42"))
    cells = [("vertex", np.arange(cloud.n_nodes, dtype=np.int64)[:, None])]
    if cloud.facets is not None and len(cloud.facets):
        cells.append((FACET_CELLS[cloud.dim], np.asarray(cloud.facets)))
    mesh = _meshio().Mesh(_as_vtk_vector(cloud.points, cloud.dim), cells, point_data=data)
    path.parent.mkdir(parents=True, exist_ok=True)
    if file_format == "vtu":
        _meshio().write(path, mesh, file_format="vtu")
        _add_field_data(path, cloud)
    else:
        _write_legacy_vtk(path, mesh, cloud)
    return path


def _vtk_format(path: Path) -> str:
    """The meshio format of the suffix of ``path`` (:data:`VTK_SUFFIXES`), or InputError."""
    file_format = VTK_SUFFIXES.get(path.suffix.lower())
    if file_format is None:
        found = f"'{path.suffix}'" if path.suffix else "no suffix"
        raise InputError(
            f"{path}: write_vtk writes {' and '.join(VTK_SUFFIXES)} (VTK XML and legacy VTK), "
            f"the path has {found}; save_cloud writes .csv and .npz",
            argument="path",
        )
    return file_format


def _field_data(cloud: Cloud) -> dict[str, np.ndarray]:
    """dx, |Ω|, the name and the adapted flag of ``cloud`` as VTK field data (the name as
    UTF-8 bytes, the flag as one byte, 0 or 1)."""
    return {
        "dx": np.array([float(cloud.dx)]),
        "measure": np.array([float(cloud.measure)]),
        "name": np.frombuffer(cloud.name.encode("utf-8"), dtype=np.uint8),
        "adapted": np.array([int(cloud.adapted)], dtype=np.uint8),
    }


def _write_legacy_vtk(path: Path, mesh, cloud: Cloud) -> None:
    """``mesh`` as a binary legacy VTK file (version 4.2, which VTK reads with its uint8
    arrays; meshio's 5.1 files name them in a way VTK's reader refuses) with the field
    data of ``cloud``.

    meshio writes no field data to legacy files, so its bytes are taken apart: the
    header, points and cells (written alone, the same bytes), then a dataset-level
    ``FIELD FieldData`` block (where VTK's reader and meshio's take it as the dataset's
    field data, before the point data), then the point data."""
    meshio = _meshio()
    bare = meshio.Mesh(mesh.points, mesh.cells)
    meshio.write(path, bare, file_format="vtk42", binary=True)
    head = path.read_bytes()
    meshio.write(path, mesh, file_format="vtk42", binary=True)
    whole = path.read_bytes()
    if whole[: len(head)] != head:  # pragma: no cover - meshio changed its layout
        raise RuntimeError(f"{path}: meshio's legacy VTK layout is not the expected one")
    fields = _field_data(cloud)
    block = [f"FIELD FieldData {len(fields)}\n".encode()]
    for key, values in fields.items():
        kind = "double" if values.dtype == np.float64 else "unsigned_char"
        block.append(f"{key} 1 {len(values)} {kind}\n".encode())
        block.append(values.astype(values.dtype.newbyteorder(">")).tobytes() + b"\n")
    path.write_bytes(head + b"".join(block) + whole[len(head) :])


def _add_field_data(path: Path, cloud: Cloud) -> None:
    """The field data of ``cloud`` (:func:`_field_data`) as the FieldData of the
    ``.vtu`` at ``path`` (meshio writes none): Float64 in 17 digits, UInt8 as integers."""
    tree = ElementTree.parse(path)
    grid = tree.getroot().find("UnstructuredGrid")
    fields = ElementTree.Element("FieldData")
    for key, values in _field_data(cloud).items():
        floats = values.dtype == np.float64
        array = ElementTree.SubElement(
            fields,
            "DataArray",
            type="Float64" if floats else "UInt8",
            Name=key,
            NumberOfTuples=str(len(values)),
            format="ascii",
        )
        # an empty name is a blank, not an empty element (whose text a reader takes for None)
        array.text = " ".join(repr(float(v)) if floats else str(int(v)) for v in values) or " "
    grid.insert(0, fields)
    tree.write(path, encoding="utf-8", xml_declaration=True)


def write_vtk_series(
    directory,
    snapshots: Sequence[Cloud],
    times: Sequence[float],
    fields: Sequence[Mapping[str, np.ndarray] | None] | None = None,
    *,
    name: str = "cloud",
    **options,
) -> Path:
    """Writes the ParaView collection ``directory/NAME.pvd`` and one ``.vtu`` per
    snapshot in ``directory/NAME/``; returns the path of the ``.pvd``.

    ``snapshots``: the clouds; ``times``: one strictly increasing time per snapshot;
    ``fields``: None or one mapping (or None) of extra fields per snapshot; ``options``
    go to :func:`write_vtk` (``gradient``, ``kernel``, ``hfac``, ``volumes``,
    ``compatibility``). Files are ``NAME/NAME_0000.vtu``, ``NAME/NAME_0001.vtu``, …
    """
    times = _series_times(times, len(snapshots))
    if fields is None:
        fields = [None] * len(snapshots)
    if len(fields) != len(snapshots):
        raise InputError(
            f"fields must hold one mapping per snapshot ({len(snapshots)}), got {len(fields)}",
            argument="fields",
        )
    return _write_series(
        directory,
        name,
        times,
        lambda index, file: write_vtk(file, snapshots[index], fields[index], **options),
    )


def write_advect_vtk(directory, result, *, name: str = "advect") -> Path:
    """The snapshots of an advection run (``cc.advect(..., snapshots=True)``) as a VTK
    time series in ``directory`` (see :func:`write_vtk_series`); returns the ``.pvd``.

    Each snapshot carries the ∇*1 of the run's own residual, kernel and h with Shepard
    volumes (the field whose norm is ``result.defect_norms``) and, for ``shift="ale"``,
    the ALE velocity c = γ∇*1 as ``ale``.
    """
    if getattr(result, "snapshots", None) is None:
        raise InputError(
            "the advection result has no snapshots: run cc.advect(..., snapshots=True)",
            argument="result",
        )
    times = _series_times(result.times, len(result.snapshots))

    def write_snapshot(index: int, file: Path) -> None:
        cloud = result.cloud.with_points(result.snapshots[index])
        ops = Operators(cloud, result.residual, result.kernel, result.hfac, "shepard")
        extra = {"ale": result.gamma * ops.defect()} if result.shift == "ale" else None
        write_vtk(file, cloud, extra, operators=ops)

    return _write_series(directory, name, times, write_snapshot)


def _write_series(directory, name: str, times: np.ndarray, write_snapshot) -> Path:
    """``write_snapshot(index, file)`` for each time into DIRECTORY/NAME/NAME_0000.vtu, …,
    then the collection DIRECTORY/NAME.pvd (the layout of ParaView's own .pvd writer)."""
    if not isinstance(name, str) or not name or Path(name).name != name:
        raise InputError(f"name must be a plain file name, got {name!r}", argument="name")
    directory = Path(directory)
    digits = max(4, len(str(len(times) - 1)))
    files = []
    for index in range(len(times)):
        file = f"{name}/{name}_{index:0{digits}d}.vtu"
        write_snapshot(index, directory / file)
        files.append(file)
    return _write_collection(directory / f"{name}.pvd", files, times)


def _operators_of(cloud, operators, gradient, kernel, hfac, volumes) -> Operators:
    """``operators`` if it belongs to ``cloud``, else new operators of the family."""
    if operators is None:
        return Operators(cloud, gradient, kernel, hfac, volumes)
    if not isinstance(operators, Operators):
        raise InputError("operators must be a compatcloud.Operators", argument="operators")
    if operators.cloud is not cloud:
        raise InputError(
            "operators belong to another cloud: pass the cloud they were built on",
            argument="operators",
        )
    return operators


def _compatibility_fields(ops: Operators) -> dict[str, np.ndarray]:
    """V_i, ∇*_i 1 and |∇*_i 1| as VTK point data."""
    g = ops.defect()
    return {
        "volume": np.asarray(ops.volumes, dtype=np.float64),
        "defect": _as_vtk_vector(g, ops.cloud.dim),
        "defect_norm": np.linalg.norm(g, axis=1),
    }


def _extra_fields(fields, cloud: Cloud, legacy: bool = False) -> dict[str, np.ndarray]:
    """The user's nodal fields, checked: a new name (without white space in a legacy
    VTK file, whose names end at a space), N rows, numbers."""
    if fields is None:
        return {}
    if not isinstance(fields, Mapping):
        raise InputError(
            "fields must map names to nodal arrays, e.g. {'solution': u}", argument="fields"
        )
    out = {}
    for key, values in fields.items():
        if not isinstance(key, str) or not key or key in BUILTIN_FIELDS:
            raise InputError(
                f"field name {key!r} is empty or taken (built-in: {', '.join(BUILTIN_FIELDS)})",
                argument="fields",
            )
        if legacy and any(c.isspace() for c in key):
            raise InputError(
                f"field name {key!r} has white space, which a legacy .vtk file cannot hold; "
                "rename it or write .vtu",
                argument="fields",
            )
        array = np.asarray(values)
        if array.dtype == np.bool_:
            array = array.astype(np.uint8)
        if not (np.issubdtype(array.dtype, np.number) and array.ndim in (1, 2)):
            raise InputError(
                f"field {key!r} must be a numeric array of shape (N,) or (N, k), "
                f"got {array.dtype} {array.shape}",
                argument="fields",
            )
        if array.shape[0] != cloud.n_nodes:
            raise InputError(
                f"field {key!r} has {array.shape[0]} rows, the cloud {cloud.n_nodes} nodes",
                argument="fields",
            )
        out[key] = _as_vtk_vector(array, cloud.dim) if array.ndim == 2 else array
    return out


def _as_vtk_vector(values: np.ndarray, dim: int) -> np.ndarray:
    """(N, 2) vectors of a 2D cloud with a zero third column; others unchanged."""
    values = np.asarray(values)
    if dim == 2 and values.ndim == 2 and values.shape[1] == 2:
        return np.column_stack([values, np.zeros(len(values), dtype=values.dtype)])
    return values


def _series_times(times, count: int) -> np.ndarray:
    """``times`` as a finite, strictly increasing float array of ``count`` values."""
    times = np.asarray(times, dtype=np.float64)
    if times.shape != (count,) or count == 0:
        raise InputError(
            f"times must hold one time per snapshot ({count}, at least one), got shape "
            f"{times.shape}",
            argument="times",
        )
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0.0):
        raise InputError(
            f"times must be finite and strictly increasing, got {times.tolist()}",
            argument="times",
        )
    return times


def _write_collection(path: Path, files: Sequence[str], times: np.ndarray) -> Path:
    """The ParaView collection (.pvd) of ``files`` (relative to ``path``) at ``times``."""
    root = ElementTree.Element(
        "VTKFile", type="Collection", version="0.1", byte_order="LittleEndian"
    )
    collection = ElementTree.SubElement(root, "Collection")
    for file, t in zip(files, times):
        ElementTree.SubElement(
            collection, "DataSet", timestep=repr(float(t)), group="", part="0", file=file
        )
    ElementTree.indent(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    ElementTree.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path


# --- reading and saving a user's cloud --------------------------------------------------

TABLE_FORMATS = (".csv", ".npy")
"""Formats whose columns (or fields) are named like the CSV header."""

NPZ_ARRAYS = ("points", "boundary", "surface")
"""The arrays a .npz cloud must hold (``facets``, ``dx``, ``measure``, ``name`` optional)."""


def _columns(dim: int) -> list[str]:
    """The columns of a cloud table in d dimensions: x, y[, z], boundary, surface_*."""
    axes = list(AXES[:dim])
    return [*axes, "boundary", *(f"surface_{a}" for a in axes)]


def load_cloud(
    path,
    *,
    dim: int | None = None,
    dx: float | None = None,
    measure: float | None = None,
    name: str | None = None,
    facets=None,
) -> Cloud:
    """A :class:`~compatcloud.geometry.cloud.Cloud` from a ``.csv``, ``.npy``, ``.npz`` or mesh
    file (VTK and every format meshio reads); the formats are in :mod:`compatcloud.io`.

    ``dim`` (2 or 3) checks the file's dimension (for meshio formats it also decides it:
    points with z ≠ 0 in a ``dim=2`` load are an error). ``dx``, ``measure``, ``name``,
    ``facets`` override what the file holds. A file that lacks a column, an array or a
    point-data field raises InputError naming the file and what is missing.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file", argument="path")
    if dim is not None and dim not in (2, 3):
        raise InputError(f"dim must be 2 or 3, got {dim!r}", argument="dim")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        table, found = _read_csv(path)
        arrays = {**_arrays_from_table(table, path), **found}
    elif suffix == ".npy":
        arrays = _arrays_from_table(_read_npy(path), path)
    elif suffix == ".npz":
        arrays = _read_npz(path)
    else:
        arrays = _read_mesh(path, dim)
    if dim is not None and arrays["points"].shape[1] != dim:
        raise InputError(
            f"{path}: the cloud is {arrays['points'].shape[1]}D, dim={dim} was asked for",
            argument="dim",
        )
    given = {"dx": dx, "measure": measure, "name": name, "facets": facets}
    arrays.update({key: value for key, value in given.items() if value is not None})
    try:
        return from_arrays(
            arrays["points"],
            arrays["boundary"],
            arrays["surface"],
            dx=arrays.get("dx"),
            measure=arrays.get("measure"),
            name=arrays.get("name", path.name),
            facets=arrays.get("facets"),
            adapted=arrays.get("adapted", False),
        )
    except InputError as error:
        raise InputError(f"{path}: {error}", argument=error.argument, node=error.node) from None


def save_cloud(path, cloud: Cloud) -> Path:
    """Writes ``cloud`` as ``.csv`` or ``.npz`` in the formats :func:`load_cloud` reads,
    with dx, |Ω|, the name, the adapted flag and the facets (the CSV's numbers in 17
    significant digits), so that it loads back with the same numbers. ``.npy`` is
    refused: one array cannot hold them (use ``.npz``)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        raise InputError(
            f"{path}: a .npy file holds one array and would lose dx, |Ω|, the name and the "
            "facets; save as .npz (or .csv)",
            argument="path",
        )
    if suffix not in (".csv", ".npz"):
        raise InputError(
            f"{path}: save_cloud writes .csv or .npz (use write_vtk for VTK)",
            argument="path",
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".npz":
        extra = {} if cloud.facets is None else {"facets": cloud.facets}
        np.savez(
            path,
            points=cloud.points,
            boundary=cloud.boundary,
            surface=cloud.surface,
            dx=cloud.dx,
            measure=cloud.measure,
            name=cloud.name,
            adapted=cloud.adapted,
            **extra,
        )
        return path
    columns = _columns(cloud.dim)
    table = np.column_stack([cloud.points, cloud.boundary, cloud.surface])
    formats = ["%.17g"] * cloud.dim + ["%d"] + ["%.17g"] * cloud.dim
    with open(path, "w", encoding="utf-8", newline="") as stream:
        stream.write("\n".join(_csv_metadata(cloud)) + "\n")
        np.savetxt(stream, table, fmt=formats, delimiter=",", header=",".join(columns), comments="")
    return path


CSV_KEYS = ("dx", "measure", "name", "adapted", "facet")
"""The keys of the ``# key = value`` comment lines of a cloud's CSV file."""


def _csv_metadata(cloud: Cloud) -> list[str]:
    """The comment lines of a cloud's CSV file before its header."""
    if "\n" in cloud.name or "\r" in cloud.name:
        raise InputError(
            f"the cloud's name {cloud.name!r} has a line break, which a CSV comment cannot "
            "hold; save as .npz",
            argument="cloud",
        )
    lines = [
        "# compatcloud cloud",
        f"# dx = {float(cloud.dx)!r}",
        f"# measure = {float(cloud.measure)!r}",
        f"# name = {cloud.name}",
        f"# adapted = {str(cloud.adapted).lower()}",
    ]
    if cloud.facets is not None:
        lines += ["# facet = " + " ".join(map(str, facet)) for facet in np.asarray(cloud.facets)]
    return lines


def _csv_comment(line: str, path: Path, number: int, found: dict) -> None:
    """Reads a ``# key = value`` comment line into ``found`` (other comments are ignored)."""
    key, equals, value = line.lstrip()[1:].partition("=")
    key, value = key.strip().lower(), value.strip()
    if not equals or key not in CSV_KEYS:
        return
    where = f"{path}, line {number}: '# {key} = {value}'"
    if key == "name":
        found["name"] = value
        return
    if key == "adapted":
        found["adapted"] = _flag(value, f"{where}: adapted", path)
        return
    try:
        numbers = [float(v) for v in value.split()]
    except ValueError:
        raise InputError(f"{where}: {key} must be numbers", argument="path") from None
    if key == "facet":
        if len(numbers) not in (2, 3) or any(v != int(v) or v < 0 for v in numbers):
            raise InputError(
                f"{where}: a facet is 2 (2D) or 3 (3D) node rows counted from 0",
                argument="path",
            )
        found.setdefault("facets", []).append([int(v) for v in numbers])
    elif len(numbers) != 1:
        raise InputError(f"{where}: {key} must be one number", argument="path")
    else:
        found[key] = numbers[0]


def _read_csv(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """The columns of a CSV file with a header row, by lower-case name, and what its
    comment lines before the header give (dx, measure, name, facets)."""
    found: dict = {}
    with open(path, encoding="utf-8", newline="") as stream:
        header = None
        for number, line in enumerate(stream, start=1):
            if line.lstrip().startswith("#"):
                _csv_comment(line.rstrip("\r\n"), path, number, found)
            elif line.strip():
                header = next(csv.reader([line]))
                break
        if header is None:
            raise InputError(
                f"{path}: empty, expected a header row naming the columns "
                f"({', '.join(_columns(2))}[, z, surface_z])",
                argument="path",
            )
        names = [column.strip().lower() for column in header]
        try:
            with warnings.catch_warnings():  # no rows: reported below
                warnings.simplefilter("ignore", UserWarning)
                values = np.loadtxt(stream, delimiter=",", comments="#", ndmin=2)
        except ValueError as error:
            raise InputError(
                f"{path}: not a table of numbers under its header ({error}; rows are counted "
                "from the first row after the header)",
                argument="path",
            ) from None
    if values.size and values.shape[1] != len(names):
        raise InputError(
            f"{path}: the header names {len(names)} columns, the rows have {values.shape[1]}",
            argument="path",
        )
    if "facets" in found:
        found["facets"] = np.array(found["facets"], dtype=np.int64)
    return _named_columns(names, values.reshape(-1, len(names)), path), found


def _read_npy(path: Path) -> dict[str, np.ndarray]:
    """The columns of a .npy cloud: a structured array's fields, or a plain array's
    columns in the order x, y[, z], boundary, surface_x, surface_y[, surface_z]."""
    array = _load_numpy(path)
    if array.dtype.names is not None:
        return _named_columns([n.lower() for n in array.dtype.names], array, path)
    if array.ndim != 2 or array.shape[1] not in (5, 7):
        raise InputError(
            f"{path}: a plain .npy cloud is an (N, 5) (2D) or (N, 7) (3D) array with columns "
            f"{', '.join(_columns(2))} (z, surface_z added in 3D); got shape {array.shape}. "
            "A structured array with those field names works too",
            argument="path",
        )
    columns = _columns((array.shape[1] - 1) // 2)
    return {column: array[:, k] for k, column in enumerate(columns)}


def _named_columns(names: list[str], table: np.ndarray, path: Path) -> dict[str, np.ndarray]:
    """{name: column} of a 2D table (or a structured array), names unique."""
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise InputError(f"{path}: repeated column {', '.join(repeated)}", argument="path")
    if table.dtype.names is not None:
        return {n.lower(): np.asarray(table[n]) for n in table.dtype.names}
    return {name: table[:, k] for k, name in enumerate(names)}


def _arrays_from_table(table: dict[str, np.ndarray], path: Path) -> dict:
    """points, boundary and Γ from the named columns of a table."""
    dim = 3 if "z" in table else 2
    required = _columns(dim)
    missing = [column for column in required if column not in table]
    if missing:
        raise InputError(
            f"{path}: no column {', '.join(missing)} (found: {', '.join(table) or 'none'}); "
            f"a {dim}D cloud table needs the columns {', '.join(required)}",
            argument="path",
        )
    axes = AXES[:dim]
    points = _numbers(np.column_stack([table[a] for a in axes]), path, "columns x, y[, z]")
    surface = _numbers(
        np.column_stack([table[f"surface_{a}"] for a in axes]), path, "columns surface_*"
    )
    if len(points) == 0:
        raise InputError(f"{path}: the table has no rows", argument="path")
    return {
        "points": points,
        "boundary": boundary_flags(table["boundary"], f"{path}: column 'boundary'"),
        "surface": surface,
    }


def _read_npz(path: Path) -> dict:
    """points, boundary, Γ and the optional facets, dx, measure, name of a .npz cloud."""
    archive = _load_numpy(path)
    with archive:
        found = list(archive.files)
        missing = [key for key in NPZ_ARRAYS if key not in found]
        if missing:
            raise InputError(
                f"{path}: no array {', '.join(missing)} (found: {', '.join(found) or 'none'}); "
                "a .npz cloud holds points (N, d), boundary (N,), surface (N, d) and "
                "optionally facets, dx, measure, name",
                argument="path",
            )
        arrays = {
            "points": _numbers(archive["points"], path, "array 'points'"),
            "boundary": boundary_flags(archive["boundary"], f"{path}: array 'boundary'"),
            "surface": _numbers(archive["surface"], path, "array 'surface'"),
        }
        for key in ("dx", "measure"):
            if key in found:
                arrays[key] = _scalar(archive[key], path, key)
        if "name" in found:
            arrays["name"] = str(archive["name"])
        if "adapted" in found:
            arrays["adapted"] = _flag(archive["adapted"], "array 'adapted'", path)
        if "facets" in found:
            arrays["facets"] = archive["facets"]
    return arrays


def _read_mesh(path: Path, dim: int | None) -> dict:
    """points, boundary, Γ and facets of a mesh file meshio reads (:mod:`compatcloud.io`)."""
    meshio = _meshio()
    try:
        mesh = meshio.read(path)
    except meshio.ReadError as error:
        raise InputError(
            f"{path}: not a cloud file meshio can read ({error}); load_cloud reads .csv, "
            ".npy, .npz and mesh formats such as .vtu and .vtk",
            argument="path",
        ) from None
    except (OSError, ValueError, KeyError, IndexError, ElementTree.ParseError) as error:
        raise InputError(f"{path}: meshio cannot parse it ({error!r})", argument="path") from None
    except SystemExit:  # meshio exits when no reader of the suffix's formats succeeds
        raise InputError(
            f"{path}: meshio cannot read it (see its message above)", argument="path"
        ) from None
    missing = [key for key in ("boundary", "surface") if key not in mesh.point_data]
    if missing:
        raise InputError(
            f"{path}: no point data {', '.join(repr(m) for m in missing)} (found: "
            f"{', '.join(mesh.point_data) or 'none'}); a cloud's mesh file needs point data "
            "'boundary' (0/1) and 'surface' (Γ, d or 3 components), as write_vtk writes them",
            argument="path",
        )
    points = _numbers(mesh.points, path, "points")
    if dim is None:
        dim = 2 if points.shape[1] == 2 or not np.any(points[:, 2:]) else 3
    return {
        "points": _first_columns(points, dim, path, "points"),
        "boundary": boundary_flags(mesh.point_data["boundary"], f"{path}: point data 'boundary'"),
        "surface": _first_columns(
            _numbers(mesh.point_data["surface"], path, "point data 'surface'"),
            dim,
            path,
            "point data 'surface'",
        ),
        "facets": _facets_of(mesh, dim),
        **_mesh_field_data(mesh, path),
    }


def _mesh_field_data(mesh, path: Path) -> dict:
    """dx, measure and name from a mesh's field data (as :func:`write_vtk` writes them)."""
    found = {}
    for key in ("dx", "measure"):
        if key in mesh.field_data:
            found[key] = _scalar(mesh.field_data[key], path, f"field data {key}")
    if "adapted" in mesh.field_data:
        found["adapted"] = _flag(mesh.field_data["adapted"], "field data 'adapted'", path)
    if "name" in mesh.field_data:
        raw = np.asarray(mesh.field_data["name"]).ravel()
        try:
            found["name"] = bytes(raw.astype(np.uint8)).decode("utf-8")
        except (ValueError, UnicodeDecodeError):
            raise InputError(
                f"{path}: field data 'name' must be the UTF-8 bytes of a name", argument="path"
            ) from None
    return found


def _facets_of(mesh, dim: int) -> np.ndarray | None:
    """The ``line`` (2D) or ``triangle`` (3D) cells of a meshio mesh, or None."""
    blocks = [block.data for block in mesh.cells if block.type == FACET_CELLS[dim]]
    return np.concatenate(blocks).astype(np.int64) if blocks else None


def _first_columns(values: np.ndarray, dim: int, path: Path, what: str) -> np.ndarray:
    """The first ``dim`` columns of (N, ≥ dim) ``values``; the others must be zero."""
    if values.ndim != 2 or values.shape[1] < dim:
        raise InputError(
            f"{path}: {what} must have {dim} (or 3) components per node, got shape {values.shape}",
            argument="path",
        )
    rest = np.flatnonzero(np.any(values[:, dim:] != 0.0, axis=1))
    if rest.size:
        raise InputError(
            f"{path}: {what} of node {rest[0]} has a nonzero component beyond the {dim}D "
            f"cloud's ({values[rest[0]].tolist()})",
            argument="path",
            node=int(rest[0]),
        )
    return np.ascontiguousarray(values[:, :dim])


def _load_numpy(path: Path):
    """np.load without pickles, or InputError naming the file."""
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise InputError(f"{path}: not a NumPy file ({error})", argument="path") from None


def _numbers(values, path: Path, what: str) -> np.ndarray:
    """``values`` as float64, or InputError naming the file and ``what``."""
    try:
        return np.array(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{path}: {what} must hold numbers", argument="path") from None


def _scalar(value, path: Path, what: str) -> float:
    """A 0-d or 1-element array as a float."""
    array = _numbers(value, path, f"array {what!r}")
    if array.size != 1:
        raise InputError(
            f"{path}: array {what!r} must be a single number, got shape {array.shape}",
            argument="path",
        )
    return float(array.reshape(()))


def _flag(value, what: str, path: Path) -> bool:
    """A stored True/False: true/false (any case) or 1/0, as text or as an array of one."""
    raw = np.asarray(value).ravel()
    if raw.size == 1:
        item = raw[0].item() if hasattr(raw[0], "item") else raw[0]
        text = str(item).strip().lower()
        if text in ("true", "1"):
            return True
        if text in ("false", "0"):
            return False
    raise InputError(f"{path}: {what} must be true or false, got {value!r}", argument="path")
