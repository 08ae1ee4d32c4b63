"""Scenes: one experiment declared in a TOML file and validated before any work starts.

A scene names a task (``diffusion``, ``correction``, ``adaptation``, ``advection``,
``tradeoff``), the domain and cloud it runs on, the operators, the task's parameters and
the outputs wanted::

    task = "correction"

    [domain]
    shape = "disc"               # unit_square rectangle disc polygon l_shape box unit_cube ball
    radius = 0.5

    [cloud]
    generator = "halton"         # halton grid jittered random (or file = "points.npz")
    n = [20, 28, 40]             # nodes per unit length, dx = 1/n: one run per n

    [operators]
    gradient = "r1"              # sph r0 r1 mls adami
    hfac = 1.3

    [correction]
    constrain = "interior"

    [outputs]
    json = "correction.json"

    [reduced]                    # what `compatcloud run --reduced` changes (tests)
    cloud.n = [12, 16]

:func:`load_scene` reads and checks everything before anything is computed or written:
an unknown key, a wrong type, a value out of range, a setting the task does not use,
a domain that cannot be built (a polygon that crosses itself, a surface file that is
missing, open or flat) or an output that cannot be written raises
:class:`~compatcloud.errors.SceneError` naming the dotted key (``cloud.n``) and its line
in the file (tomllib gives no positions, so :class:`KeyLines` finds the line by scanning
the text for the key within its table). Overrides (``--set cloud.n=[12,16]``)
are TOML values checked the same way. The schema is the dataclasses below: their fields
are the keys, with their types, ranges and defaults.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError, SceneError
from ..geometry import generators
from ..geometry.cloud import Cloud
from ..geometry.generators import SHAPES, domain_cloud, shape_domain
from ..io import load_cloud
from ..operators.kernels import DEFAULT_KERNEL, KERNELS
from ..operators.nodal import DEFAULT_HFAC, GRADIENTS, VOLUMES
from .schema import Rule, setting
from .study import default_ns
from .tasks import TASKS as REGISTRY
from .tasks import Task

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python < 3.11
    import tomli as tomllib

__all__ = [
    "SHAPES",
    "TASKS",
    "CloudRecipe",
    "KeyLines",
    "Scene",
    "load_scene",
    "parse_override",
    "scene_from_dict",
]

TASKS = tuple(REGISTRY)
"""What a scene can do: the tasks of :data:`compatcloud.workflow.tasks.TASKS`."""

TASK_TABLES = {name: task.tables() for name, task in REGISTRY.items()}
"""The parameter tables each task reads (``adaptation`` in a diffusion or trade-off
scene: the options of the ``adapted`` method)."""

PLOTS = {name: task.plot for name, task in REGISTRY.items() if task.plot}
"""What ``outputs.plot`` draws, per task (a task without a plot is not listed)."""

VTK_TASKS = tuple(name for name, task in REGISTRY.items() if task.vtk)
"""Tasks whose clouds and fields ``outputs.vtk`` can write."""


# --- the schema -----------------------------------------------------------------------


@dataclass(frozen=True)
class DomainSpec:
    """``[domain]``: the region Ω (theory §1)."""

    shape: str = setting("unit_square", "str", "the domain", choices=tuple(SHAPES))
    lower: tuple | None = setting(None, "point", "lower corner (rectangle, box)")
    upper: tuple | None = setting(None, "point", "upper corner (rectangle, box)")
    center: tuple | None = setting(None, "point", "centre (disc, ball)")
    radius: float | None = setting(None, "float", "radius (disc, ball)", low=0.0, strict=True)
    vertices: tuple | None = setting(None, "points", "the polygon's vertices")
    holes: tuple | None = setting(None, "rings", "the polygon's holes: a list of vertex lists")
    file: str | None = setting(
        None, "str", "the closed surface of shape 'surface' (STL, OBJ, PLY, OFF, meshio formats)"
    )

    @property
    def dim(self) -> int:
        known = SHAPES[self.shape].dim
        return known if known is not None else _surface_dim(self.file)

    def parameters(self) -> dict:
        """The keyword arguments of the generator of ``shape`` (the ones given)."""
        keys = SHAPES[self.shape].keys
        return {k: getattr(self, k) for k in keys if getattr(self, k) is not None}


@dataclass(frozen=True)
class CloudSpec:
    """``[cloud]``: the nodes, generated at each resolution n or read from a file."""

    generator: str = setting(
        "halton", "str", "interior node generator", choices=generators.INTERIOR_KINDS
    )
    n: tuple | None = setting(
        None, "ints", "resolutions, nodes per unit length (default: by task and dimension)", low=3
    )
    seed: int | None = setting(None, "int", "seed of the random generators", low=0)
    jitter: float = setting(0.25, "float", "jitter of 'jittered', in dx", low=0.0, high=0.5)
    margin: float = setting(0.5, "float", "interior nodes keep margin·dx off ∂Ω", low=0.0)
    file: str | None = setting(
        None, "str", "points file (.csv, .npy, .npz or a mesh file: compatcloud.io.load_cloud)"
    )
    dx: float | None = setting(
        None,
        "float",
        "node spacing of cloud.file (default: the file's, else estimated from the nodes)",
        low=0.0,
        strict=True,
    )


@dataclass(frozen=True)
class OperatorSpec:
    """``[operators]``: the gradient family and its quadrature (theory §2–§3)."""

    gradient: str = setting("r1", "str", "gradient family", choices=GRADIENTS, lower=True)
    kernel: str = setting(DEFAULT_KERNEL, "str", "smoothing kernel", choices=KERNELS)
    hfac: float = setting(DEFAULT_HFAC, "float", "h = hfac·dx", low=0.0, strict=True)
    volumes: str = setting("shepard", "str", "nodal volumes", choices=VOLUMES)


@dataclass(frozen=True)
class OutputSpec:
    """``[outputs]``: what the run writes (paths relative to the output directory)."""

    table: bool = setting(True, "bool", "print the table")
    json: str | None = setting(None, "output", "the study as JSON")
    plot: str | None = setting(None, "output", "the task's figure (PNG)")
    cloud_plot: str | None = setting(None, "output", "advection: final clouds by |∇*_i 1|")
    vtk: str | None = setting(None, "output", "clouds and fields as a VTK series (prefix)")


COMMON_SECTIONS = {"domain": DomainSpec, "cloud": CloudSpec, "operators": OperatorSpec}
"""The tables every scene has (besides ``outputs``)."""

SECTIONS = {
    **COMMON_SECTIONS,
    **{name: task.spec for name, task in REGISTRY.items()},
    "outputs": OutputSpec,
}
"""The tables of a scene file and their schemas: the common ones, one per task (its
parameters) and the outputs."""

TOP_LEVEL = {
    "task": Rule("str", "what the scene does", choices=TASKS),
    "name": Rule("str", "a short name"),
    "description": Rule("str", "what the scene shows"),
}


@dataclass(frozen=True)
class CloudRecipe:
    """How to build the cloud of a run: ``recipe(n, interior=..., seed=...) -> Cloud``.

    Plain data (picklable, written to JSON): the domain, jitter and margin, or the file
    the points come from, with the spacing ``dx`` that overrides the file's (then n,
    interior and seed are ignored).
    """

    domain: DomainSpec | None
    jitter: float = 0.25
    margin: float = 0.5
    file: str | None = None
    dx: float | None = None

    @property
    def name(self) -> str:
        """The label of the runs: the domain's shape, or the file's name."""
        if self.file is not None:
            return Path(self.file).name
        if self.domain.file is not None:
            return Path(self.domain.file).name
        return self.domain.shape

    @property
    def dim(self) -> int | None:
        """The dimension of the clouds (None for a file, known once it is read)."""
        return None if self.file is not None else self.domain.dim

    def __call__(self, n: int, *, interior: str = "halton", seed: int | None = None) -> Cloud:
        if self.file is not None:
            return load_cloud(self.file, dx=self.dx)
        return domain_cloud(
            self.domain.shape,
            n,
            interior=interior,
            seed=seed,
            jitter=self.jitter,
            margin=self.margin,
            **self.domain.parameters(),
        )


@dataclass(frozen=True)
class Scene:
    """A validated scene: the tables as dataclasses, the dotted keys that were given
    (``given``), where the scene came from (``source``; ``cloud.file`` is resolved against
    its folder) and where its outputs go (``out_dir``)."""

    task: str
    name: str
    description: str
    domain: DomainSpec
    cloud: CloudSpec
    operators: OperatorSpec
    outputs: OutputSpec
    task_tables: Mapping[str, Any] = field(default_factory=dict)
    """The table of every task (``scene.<task>``: its defaults where not given)."""
    given: frozenset = frozenset()
    source: str | None = None
    out_dir: Path = Path()

    def __getattr__(self, name: str):
        """``scene.diffusion``, ``scene.adaptation``, …: the tables of the tasks."""
        if name.startswith("__") or name == "task_tables":
            raise AttributeError(name)
        try:
            return self.task_tables[name]
        except KeyError:
            raise AttributeError(f"a Scene has no attribute {name!r}") from None

    def with_table(self, name: str, table) -> Scene:
        """The scene with the table of task ``name`` replaced by ``table``."""
        return dataclasses.replace(self, task_tables={**self.task_tables, name: table})

    def operator_options(self) -> dict:
        """The scene's gradient, kernel, hfac and volumes, as keyword arguments."""
        o = self.operators
        return {"gradient": o.gradient, "kernel": o.kernel, "hfac": o.hfac, "volumes": o.volumes}

    @property
    def task_record(self) -> Task:
        """The :class:`~compatcloud.workflow.tasks.Task` of the scene's task."""
        return REGISTRY[self.task]

    @property
    def dim(self) -> int:
        """The space dimension d of the scene's cloud."""
        return self.domain.dim

    @property
    def ns(self) -> tuple[int, ...]:
        """The resolutions of the runs: ``cloud.n``, or the task's defaults for the
        domain's dimension (:func:`compatcloud.workflow.study.default_ns`; for a file cloud, the
        one of its dx)."""
        return self.cloud.n or default_ns(self.domain.shape, self.task)

    @property
    def interior(self) -> str:
        """The interior generator's name, or ``"file"``."""
        return "file" if self.cloud.file else self.cloud.generator

    def recipe(self) -> CloudRecipe:
        """The :class:`CloudRecipe` of the scene's clouds."""
        c = self.cloud
        if c.file is not None:
            return CloudRecipe(None, file=c.file, dx=c.dx)
        return CloudRecipe(self.domain, c.jitter, c.margin)

    def output_path(self, key: str) -> Path | None:
        """The path of ``outputs.<key>`` (relative paths are under ``out_dir``)."""
        value = getattr(self.outputs, key)
        return None if value is None else self.out_dir / value

    def tables(self) -> list[str]:
        """The tables this scene reads: its cloud, operators, task tables and outputs."""
        names = ["cloud"] if self.cloud.file else ["domain", "cloud"]
        names.append("operators")
        names += [t for t in TASK_TABLES[self.task] if t in self.used_tables()]
        return names + ["outputs"]

    def used_tables(self) -> set[str]:
        """The task tables the scene reads (``adaptation`` when a method is adapted)."""
        used = {self.task}
        if self.task_record.reads_adaptation and "adapted" in getattr(self, self.task).methods:
            used.add("adaptation")
        return used

    def as_dict(self) -> dict:
        """The scene as plain data (what it reads, with the defaults filled in)."""
        data = {"task": self.task, "name": self.name, "description": self.description}
        for table in self.tables():
            data[table] = dataclasses.asdict(getattr(self, table))
        return data


# --- finding the line of a key ------------------------------------------------------

_BARE = r"[A-Za-z0-9_-]+"
_QUOTED = r'"(?:[^"\\]|\\.)*"|\'[^\']*\''
_KEY_PART = rf"(?:{_BARE}|{_QUOTED})"
_HEADER = re.compile(rf"^\s*\[\[?\s*(?P<key>{_KEY_PART}(?:\s*\.\s*{_KEY_PART})*)\s*\]\]?\s*$")
_DOTTED = re.compile(rf"^\s*{_KEY_PART}(?:\s*\.\s*{_KEY_PART})*\s*$")
_KEY = re.compile(rf"^\s*(?P<key>{_KEY_PART}(?:\s*\.\s*{_KEY_PART})*)\s*=(?P<rest>.*)$")


def _key_parts(text: str) -> tuple[str, ...]:
    return tuple(p.strip("\"'") for p in re.findall(rf"{_BARE}|{_QUOTED}", text))


def _outside_strings(line: str):
    """The characters of ``line`` outside TOML strings, up to a comment."""
    quote = None
    for char in line:
        if quote:
            quote = None if char == quote else quote
        elif char in "\"'":
            quote = char
        elif char == "#":
            return
        else:
            yield char


class KeyLines:
    """The line of every key of a TOML text, by its full dotted path.

    Scans the lines: a ``[table]`` header sets the current table, a ``key = value`` line
    (outside a multi-line array or inline table) gives the line of ``table.key``.
    """

    def __init__(self, text: str):
        self.lines: dict[tuple[str, ...], int] = {}
        table: tuple[str, ...] = ()
        depth = 0
        for number, line in enumerate(text.splitlines(), start=1):
            code = "".join(_outside_strings(line))
            balance = sum(c in "[{" for c in code) - sum(c in "]}" for c in code)
            if depth > 0:
                depth += balance
                continue
            header = _HEADER.match(code)
            if header:
                table = _key_parts(header["key"])
                self.lines.setdefault(table, number)
                continue
            key = _KEY.match(line)
            if key:
                self.lines.setdefault(table + _key_parts(key["key"]), number)
                depth = max(0, balance)

    def line(self, path: Sequence[str]) -> int | None:
        """The line of ``path`` or of its longest prefix that has one, else None."""
        path = tuple(path)
        for end in range(len(path), 0, -1):
            if path[:end] in self.lines:
                return self.lines[path[:end]]
        return None


# --- where a key came from ------------------------------------------------------------


class _Locator:
    """Where each key of the merged scene was set: a line of the file (of the key itself
    or, under ``--reduced``, of the ``[reduced]`` table), or a ``--set`` override."""

    def __init__(self, source: str | None, lines: KeyLines | None):
        self.source = source
        self.lines = lines
        self.origins: dict[tuple[str, ...], tuple[str | None, tuple[str, ...] | None]] = {}

    def set_from(self, path: tuple[str, ...], source: str | None, file_path) -> None:
        self.origins[path] = (source, file_path)

    def error(self, path: Sequence[str], message: str) -> SceneError:
        path = tuple(path)
        source, file_path = self.source, path
        for end in range(len(path), 0, -1):
            if path[:end] in self.origins:
                source, prefix = self.origins[path[:end]]
                file_path = None if prefix is None else prefix + path[end:]
                break
        line = None
        if file_path is not None and self.lines is not None:
            line = self.lines.line(file_path)
        return SceneError(message, key=".".join(path) or None, source=source, line=line)


# --- checking values ------------------------------------------------------------------


class _RuleError(Exception):
    """A value that breaks its rule (the message; the caller adds the key and line)."""


def _number(value, rule: Rule, what: str = "a number") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _RuleError(f"must be {what}, got {value!r}")
    if not math.isfinite(value):
        raise _RuleError(f"must be finite, got {value!r}")
    if rule.low is not None and (value <= rule.low if rule.strict else value < rule.low):
        raise _RuleError(f"must be {'>' if rule.strict else '≥'} {rule.low:g}, got {value!r}")
    if rule.high is not None and value > rule.high:
        raise _RuleError(f"must be ≤ {rule.high:g}, got {value!r}")
    return value


def _integer(value, rule: Rule) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _RuleError(f"must be an integer, got {value!r}")
    return int(_number(value, rule, "an integer"))


def _name(value, rule: Rule) -> str:
    if not isinstance(value, str) or not value:
        raise _RuleError(f"must be a non-empty string, got {value!r}")
    name = value.lower() if rule.lower else value
    if rule.choices is not None and name not in rule.choices:
        close = difflib.get_close_matches(name, rule.choices, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise _RuleError(f"unknown {value!r}{hint}; expected one of {', '.join(rule.choices)}")
    return name


def _items(value, rule: Rule, scalar_ok: bool) -> list:
    if scalar_ok and not isinstance(value, list):
        value = [value]
    if not isinstance(value, list):
        raise _RuleError(f"must be a list, got {value!r}")
    if rule.nonempty and not value:
        raise _RuleError("must not be empty")
    return value


def _point(value) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) not in (2, 3):
        raise _RuleError(f"must be a point [x, y] or [x, y, z], got {value!r}")
    return tuple(float(_number(v, Rule("float", ""))) for v in value)


def _ring(value, rule: Rule) -> tuple:
    points = tuple(_point(v) for v in _items(value, rule, scalar_ok=False))
    if len(points) < 3 or any(len(p) != 2 for p in points):
        raise _RuleError("must be a list of at least 3 points [x, y]")
    return points


def _coerce(value, rule: Rule):
    """``value`` checked against ``rule`` and converted (lists to tuples, ints to float)."""
    kind = rule.kind
    if kind == "bool":
        if not isinstance(value, bool):
            raise _RuleError(f"must be true or false, got {value!r}")
        return value
    if kind == "int":
        return _integer(value, rule)
    if kind == "float":
        return float(_number(value, rule))
    if kind == "str":
        return _name(value, rule)
    if kind == "output":  # a path, or false for none (to turn an output off with --set)
        return None if value is False else _name(value, rule)
    if kind == "ints":
        return tuple(_integer(v, rule) for v in _items(value, rule, scalar_ok=True))
    if kind == "floats":
        return tuple(float(_number(v, rule)) for v in _items(value, rule, scalar_ok=True))
    if kind == "strs":
        return tuple(dict.fromkeys(_name(v, rule) for v in _items(value, rule, True)))
    if kind == "point":
        return _point(value)
    if kind == "points":
        return _ring(value, rule)
    if kind == "rings":
        return tuple(_ring(ring, rule) for ring in _items(value, rule, scalar_ok=False))
    raise AssertionError(kind)  # pragma: no cover - a schema typo


def _unknown(key: str, known: Sequence[str], where: str) -> str:
    close = difflib.get_close_matches(key, known, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return f"unknown key {key!r}{where}; {hint}known: {', '.join(known)}"


def _section(schema, table, path: tuple[str, ...], where: _Locator):
    """The dataclass ``schema`` from the TOML table ``table`` at ``path``."""
    if not isinstance(table, dict):
        raise where.error(path, f"must be a table ([{path[0]}]), got {table!r}")
    rules = {f.name: f.metadata["rule"] for f in dataclasses.fields(schema)}
    values = {}
    for key, value in table.items():
        if key not in rules:
            raise where.error(path + (key,), _unknown(key, list(rules), f" in [{path[0]}]"))
        try:
            values[key] = _coerce(value, rules[key])
        except _RuleError as bad:
            raise where.error(path + (key,), str(bad)) from None
    return schema(**values)


# --- reading the scene ----------------------------------------------------------------


def _given(data: dict) -> frozenset:
    keys = {name for name, value in data.items() if not isinstance(value, dict)}
    for table, values in data.items():
        if isinstance(values, dict):
            keys.add(table)
            keys.update(f"{table}.{key}" for key in values)
    return frozenset(keys)


def _merge(base: dict, extra: dict, prefix: tuple, where: _Locator, source, file_prefix):
    """Merges the nested ``extra`` into ``base`` in place, recording where keys came from."""
    for key, value in extra.items():
        path = prefix + (key,)
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _merge(base[key], value, path, where, source, file_prefix)
            continue
        base[key] = value
        where.set_from(path, source, None if file_prefix is None else file_prefix + path)


def parse_override(text: str) -> tuple[tuple[str, ...], Any]:
    """``"cloud.n=[12,16]"`` -> (("cloud", "n"), [12, 16]): a dotted key and a TOML value
    (a bare word that is no TOML value is taken as a string: ``operators.gradient=mls``)."""
    key, sep, value = text.partition("=")
    parts = _key_parts(key)
    if not sep or not _DOTTED.match(key):
        raise SceneError(
            f"expected KEY=VALUE with a dotted key, e.g. cloud.n=[12,16]; got {text!r}",
            key=None,
            source="--set",
            line=None,
        )
    try:
        parsed = tomllib.loads(f"value = {value}")["value"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return parts, parsed


def _parse(text: str, source: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        found = re.search(r"line (\d+)", str(error))
        raise SceneError(
            f"not valid TOML: {error}",
            key=None,
            source=source,
            line=int(found[1]) if found else None,
        ) from None


def load_scene(
    path,
    *,
    overrides: Sequence[str] = (),
    reduced: bool = False,
    out_dir=None,
) -> Scene:
    """The validated scene of the TOML file ``path``.

    ``reduced``: merge the file's ``[reduced]`` table over it (smaller sizes for tests
    and quick looks). ``overrides``: ``"dotted.key=TOML value"`` strings applied last.
    ``out_dir``: the directory relative output paths are under (default: the current
    one). ``cloud.file`` is relative to the scene file. Raises SceneError (naming the
    key and line) before anything is computed or written.
    """
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise SceneError(
            f"cannot read the scene: {error}", key=None, source=source, line=None
        ) from None
    data = _parse(text, source)
    where = _Locator(source, KeyLines(text))
    reduction = data.pop("reduced", None)
    if reduction is not None and not isinstance(reduction, dict):
        raise where.error(("reduced",), "must be a table [reduced] of keys to change")
    if reduction is not None and not reduced:
        # the [reduced] table is checked even when not used, so that it cannot rot
        trial = _Locator(source, where.lines)
        _build(_merged(data, reduction, trial, source), trial, path.parent, out_dir)
    if reduced:
        if reduction is None:
            raise SceneError(
                "--reduced needs a [reduced] table in the scene (the keys to change)",
                key="reduced",
                source=source,
                line=None,
            )
        data = _merged(data, reduction, where, source)
    for text_override in overrides:
        parts, value = parse_override(text_override)
        nested: dict = value
        for part in reversed(parts):
            nested = {part: nested}
        _merge(data, nested, (), where, f"--set {text_override}", None)
    return _build(data, where, path.parent, out_dir)


def _deep_copy(data: dict) -> dict:
    return {k: _deep_copy(v) if isinstance(v, dict) else v for k, v in data.items()}


def _merged(data: dict, reduction: dict, where: _Locator, source) -> dict:
    merged = _deep_copy(data)
    _merge(merged, reduction, (), where, source, ("reduced",))
    return merged


def scene_from_dict(data: dict, *, source: str | None = None, out_dir=None) -> Scene:
    """The validated scene of already-parsed TOML data (what the CLI shortcuts build)."""
    return _build(_deep_copy(data), _Locator(source, None), Path(), out_dir)


def _build(data: dict, where: _Locator, base_dir: Path, out_dir) -> Scene:
    for key, value in data.items():
        if key in SECTIONS:
            continue
        if key not in TOP_LEVEL:
            raise where.error((key,), _unknown(key, [*TOP_LEVEL, *SECTIONS], " (or table)"))
        try:
            _coerce(value, TOP_LEVEL[key])
        except _RuleError as bad:
            raise where.error((key,), str(bad)) from None
    if "task" not in data:
        raise where.error(("task",), f"the scene needs a task, one of {', '.join(TASKS)}")
    sections = {
        name: _section(schema, data.get(name, {}), (name,), where)
        for name, schema in SECTIONS.items()
    }
    cloud = sections["cloud"]
    if cloud.file is not None:
        cloud = dataclasses.replace(cloud, file=str(base_dir / cloud.file))
        sections["cloud"] = cloud
    if sections["domain"].file is not None:
        resolved = str(base_dir / sections["domain"].file)
        sections["domain"] = dataclasses.replace(sections["domain"], file=resolved)
    scene = Scene(
        task=data["task"],
        name=data.get("name", data["task"]),
        description=data.get("description", ""),
        domain=sections["domain"],
        cloud=sections["cloud"],
        operators=sections["operators"],
        outputs=sections["outputs"],
        task_tables={name: sections[name] for name in REGISTRY},
        given=_given(data),
        source=where.source,
        out_dir=Path(out_dir) if out_dir is not None else Path(),
    )
    return _checked(scene, where)


# --- what the keys mean together --------------------------------------------------------


def _checked(scene: Scene, where: _Locator) -> Scene:
    """``scene`` after the checks that involve several keys (SceneError otherwise)."""
    _check_tables(scene, where)
    _check_domain(scene, where)
    scene = _check_cloud(scene, where)
    scene = _check_task(scene, where)
    _check_outputs(scene, where)
    return scene


def _check_tables(scene: Scene, where: _Locator) -> None:
    used = scene.used_tables()
    for table in REGISTRY:
        if table in scene.given and table not in used:
            if table in TASK_TABLES[scene.task]:
                reason = f"it configures the 'adapted' method, not in {scene.task}.methods"
            else:
                reason = f"this scene's task is {scene.task!r}"
            raise where.error((table,), f"[{table}] is not used: {reason}")
    if scene.task_record.check is not None:
        scene.task_record.check(scene, where)


def _check_domain(scene: Scene, where: _Locator) -> None:
    domain = scene.domain
    shape = SHAPES[domain.shape]
    for key in ("lower", "upper", "center", "radius", "vertices", "holes", "file"):
        value = getattr(domain, key)
        if value is None:
            continue
        if key not in shape.keys:
            takes = [name for name, other in SHAPES.items() if key in other.keys]
            raise where.error(
                ("domain", key), f"{domain.shape} takes no {key} (only {', '.join(takes)} do)"
            )
        if key in ("lower", "upper", "center") and len(value) != shape.dim:
            raise where.error(
                ("domain", key),
                f"must have {shape.dim} coordinates for a {domain.shape}, got {value}",
            )
    for key in shape.needs:
        if getattr(domain, key) is None:
            raise where.error(("domain", key), f"a {domain.shape} needs its {key}")
    if domain.lower is not None or domain.upper is not None:
        lower = domain.lower or (0.0,) * shape.dim
        upper = domain.upper or (1.0,) * shape.dim
        if any(lo >= up for lo, up in zip(lower, upper)):
            key = "upper" if domain.upper is not None else "lower"
            raise where.error(("domain", key), f"needs lower < upper, got {lower} and {upper}")
    _check_geometry(domain, where)


def _check_geometry(domain: DomainSpec, where: _Locator) -> None:
    """SceneError unless the domain the clouds fill can be built
    (:func:`compatcloud.geometry.generators.shape_domain`: a polygon's rings simple and apart, a
    surface file that exists, reads, is closed, encloses a volume and does not cross
    itself), naming the key at fault: the parameter the error names, else the file
    of a surface, else the shape."""
    try:
        shape_domain(domain.shape, **domain.parameters())
    except InputError as error:
        keys = SHAPES[domain.shape].keys
        if error.argument in keys:
            key = error.argument
        else:
            key = "file" if "file" in keys else "shape"
        raise where.error(("domain", key), str(error)) from None


def _check_cloud(scene: Scene, where: _Locator) -> Scene:
    cloud = scene.cloud
    if cloud.file is None:
        if cloud.dx is not None:
            raise where.error(
                ("cloud", "dx"), "sets the spacing of cloud.file; a generated cloud's is 1/n"
            )
        return scene
    if "domain" in scene.given:
        raise where.error(("domain",), "a cloud read from cloud.file brings its own boundary")
    for key in ("generator", "n", "seed", "jitter", "margin"):
        if f"cloud.{key}" in scene.given:
            raise where.error(("cloud", key), "not used with cloud.file (the points are given)")
    try:
        points = load_cloud(cloud.file, dx=cloud.dx)
    except InputError as error:
        raise where.error(("cloud", "file"), str(error)) from None
    if points.facets is None and "adaptation" in scene.used_tables():  # nodes are moved
        raise where.error(
            ("cloud", "file"),
            f"moving nodes needs the boundary facets: {cloud.file} has none (a .npz "
            "'facets' array, or the line/triangle cells of a mesh file)",
        )
    n = max(3, round(1.0 / points.dx))  # the run's label: nodes per unit length
    shape = "unit_cube" if points.dim == 3 else "unit_square"  # stands for the dimension
    return dataclasses.replace(
        scene,
        cloud=dataclasses.replace(cloud, n=(n,)),
        domain=dataclasses.replace(scene.domain, shape=shape),
    )


def _check_task(scene: Scene, where: _Locator) -> Scene:
    """``scene`` with the defaults that depend on the domain filled in (the advection's
    velocity, the diffusion's case: the task's ``complete``), after checking they fit it."""
    complete = scene.task_record.complete
    return scene if complete is None else complete(scene, where)


@functools.lru_cache(maxsize=8)
def _surface_dim(file: str | None) -> int:
    """The dimension of the surface in ``file`` (3 when none is given yet)."""
    if file is None:
        return 3
    from ..geometry.surfaces import read_surface

    return read_surface(file)[0].shape[1]


def _check_outputs(scene: Scene, where: _Locator) -> None:
    outputs = scene.outputs
    if outputs.plot is not None:
        if scene.task not in PLOTS:
            raise where.error(
                ("outputs", "plot"), f"a {scene.task} has no plot (plots: {', '.join(PLOTS)})"
            )
    if outputs.cloud_plot is not None and scene.task_record.draw_clouds is None:
        drawing = [name for name, task in REGISTRY.items() if task.draw_clouds]
        raise where.error(
            ("outputs", "cloud_plot"), f"only {', '.join(drawing)} scenes draw their final clouds"
        )
    if outputs.vtk is not None:
        if scene.task not in VTK_TASKS:
            raise where.error(
                ("outputs", "vtk"),
                f"VTK output is for {', '.join(VTK_TASKS)} scenes, not {scene.task}",
            )
    paths = {}
    for key in ("json", "plot", "cloud_plot", "vtk"):
        value = getattr(outputs, key)
        if value is None:
            continue
        target = scene.output_path(key)
        if target in paths:
            raise where.error(("outputs", key), f"also the path of outputs.{paths[target]}")
        paths[target] = key
        try:
            _check_output_path(key, target)
        except InputError as error:
            raise where.error(("outputs", key), str(error)) from None


def _check_output_path(key: str, target: Path) -> None:
    """InputError unless ``outputs.<key>`` at ``target`` can be written: a figure's
    suffix for the plots; for ``vtk``, a prefix, its directory (the series' ``.pvd``
    files and their folders of snapshots go there)."""
    from .paths import check_output, plot_suffixes

    if key == "vtk":
        check_output(target.parent, "outputs.vtk", directory=True, label="")
    elif key in ("plot", "cloud_plot"):
        check_output(target, f"outputs.{key}", suffixes=plot_suffixes(), what="a figure", label="")
    else:
        check_output(target, f"outputs.{key}", label="")
