"""The structure of the code: no module imports, directly or through others, a module
that imports it back (the imports inside functions count too; the imports for type
hints only, under ``if TYPE_CHECKING:``, do not: they never run), so that the modules
form layers a newcomer can read from the bottom up. The same holds for the Rust core: no
top-level module of ``rust/core/src`` (a file or a folder) uses, directly or through
others, one that uses it back, nor does any module of a folder with its siblings."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "python" / "compatcloud"
RUST_SRC = ROOT / "rust" / "core" / "src"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(tree: ast.AST):
    """The Import and ImportFrom nodes of ``tree`` outside ``if TYPE_CHECKING:`` blocks."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test).endswith("TYPE_CHECKING"):
            yield from (n for child in node.orelse for n in _imports_of(child))
            continue
        yield from _imports_of(node)


def _imports_of(node: ast.AST):
    if isinstance(node, (ast.Import, ast.ImportFrom)):
        yield node
    else:
        yield from _imports(node)


def import_graph() -> dict[str, set[str]]:
    """Each module of compatcloud → the modules of compatcloud it imports (the compiled
    ``_core`` left out: it imports nothing of Python's)."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        imported = set()
        for node in _imports(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                for alias in node.names:
                    if alias.name != "_core":
                        sub = f"{target}.{alias.name}"
                        imported.add(sub if sub in modules else target)
            elif isinstance(node, ast.Import):
                imported.update(alias.name for alias in node.names)
        graph[name] = {m for m in imported if m in modules and m != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
                on_stack.discard(component[-1])
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_graph_sees_the_imports():
    """The scan finds what is known to be there (so that an empty answer means no
    cycle, not a blind scan)."""
    graph = import_graph()
    assert "compatcloud.operators.nodal" in graph["compatcloud.corrections.order1"]
    assert "compatcloud.solves.solvers" in graph["compatcloud.solves.diffusion"]
    assert (
        "compatcloud.geometry.surfaces" in graph["compatcloud.geometry.generators"]
    )  # inside a function
    assert "compatcloud.workflow.packing" in graph["compatcloud.workflow.cli"]
    assert "compatcloud.workflow.tasks" in graph["compatcloud.workflow.scene"]
    assert "compatcloud.workflow.scene" not in graph["compatcloud.workflow.stages"]  # hints
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle():
    assert cycles(import_graph()) == []


# The Rust core. A module is a path of names from the crate root: () for lib.rs,
# ("operators",) for operators/mod.rs, ("operators", "kernel", "cubic_spline") for
# operators/kernel/cubic_spline.rs. Its uses are the `crate::`, `$crate::`, `super::` and
# `self::` paths of its code (comments, literals and `#[cfg(test)]` items left out),
# each resolved to the longest module that prefixes it; a path to an exported macro goes
# to the module that defines the macro, any other path to the root's own names to ().

Module = tuple[str, ...]


_RAW_STRING = re.compile(r'b?r(#*)"')


def _rust_code(text: str) -> str:
    """`text` with its comments removed and its string and char literals emptied (so
    that braces and paths can be matched in what is left)."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            i = text.find("\n", i)
            i = n if i < 0 else i
        elif text.startswith("/*", i):
            depth, i = 1, i + 2
            while i < n and depth:
                if text.startswith("/*", i):
                    depth, i = depth + 1, i + 2
                elif text.startswith("*/", i):
                    depth, i = depth - 1, i + 2
                else:
                    i += 1
        elif c in "br" and (raw := _RAW_STRING.match(text, i)) and not _ident_before(text, i):
            close = '"' + raw.group(1)
            i = text.index(close, raw.end()) + len(close)
            out.append('""')
        elif c == '"':
            i += 1
            while text[i] != '"':
                i += 2 if text[i] == "\\" else 1
            out.append('""')
            i += 1
        elif c == "'" and (text[i + 1] == "\\" or text[i + 2 : i + 3] == "'"):
            # a char literal (not a lifetime); an escape takes two characters at least
            i = text.index("'", i + (3 if text[i + 1] == "\\" else 2)) + 1
            out.append("' '")
        else:
            out.append(c)
            i += 1
    return "".join(out)


def _ident_before(text: str, i: int) -> bool:
    return i > 0 and (text[i - 1].isalnum() or text[i - 1] == "_")


def _block_end(code: str, start: int) -> int:
    """The index just after the brace that closes the one at `start`."""
    depth = 0
    for k in range(start, len(code)):
        depth += {"{": 1, "}": -1}.get(code[k], 0)
        if depth == 0:
            return k + 1
    raise ValueError("unbalanced braces")


_CFG_TEST = re.compile(r"#\[cfg\(test\)\]\s*(?:#\[[^\]]*\]\s*)*")
_TEST_MOD_FILE = re.compile(r"(?:pub(?:\([^)]*\))?\s+)?mod\s+(\w+)\s*;")


def _without_tests(code: str) -> tuple[str, set[str]]:
    """`code` without its `#[cfg(test)]` items, and the names of the modules declared
    `#[cfg(test)] mod name;` (test-only files)."""
    test_files = set()
    while m := _CFG_TEST.search(code):
        rest = code[m.end() :]
        if file := _TEST_MOD_FILE.match(rest):
            test_files.add(file.group(1))
        brace, semi = rest.find("{"), rest.find(";")
        if brace >= 0 and (semi < 0 or brace < semi):
            end = _block_end(code, m.end() + brace)
        else:
            end = m.end() + semi + 1
        code = code[: m.start()] + code[end:]
    return code, test_files


def _module_of(path: Path) -> Module:
    parts = path.relative_to(RUST_SRC).with_suffix("").parts
    return tuple(parts[:-1] if parts[-1] in ("mod", "lib") else parts)


_PATH_START = re.compile(r"(?<![\w$])(\$crate|crate|self|super)\s*::\s*")
_SEGMENT = re.compile(r"(?:super|\w+)")


def _paths(code: str, at: int) -> list[tuple[list[str], int]]:
    """The paths that begin at `at` (after `crate::` and the like): one, or several for a
    group `{a::b, c}`, each as its segments; with the index after them."""
    if code.startswith("{", at):
        end = _block_end(code, at)
        inner, found, depth, start = code[at + 1 : end - 1], [], 0, 0
        for k, ch in enumerate(inner + ","):
            depth += {"{": 1, "}": -1}.get(ch, 0)
            if ch == "," and depth == 0:
                item = inner[start:k].strip()
                if item:
                    found += [(p, end) for p, _ in _paths(item, 0)]
                start = k + 1
        return found
    m = _SEGMENT.match(code, at)
    if not m:
        return []
    head = [m.group(0)]
    after = re.match(r"\s*::\s*", code[m.end() :])
    if not after:
        return [(head, m.end())]
    rest = _paths(code, m.end() + after.end())
    return [(head + p, e) for p, e in rest] or [(head, m.end())]


def _rust_sources() -> dict[Module, str]:
    """The code of each module of the core, the test-only ones left out."""
    codes, test_only = {}, set()
    for path in sorted(RUST_SRC.rglob("*.rs")):
        module = _module_of(path)
        codes[module], tests = _without_tests(_rust_code(path.read_text(encoding="utf-8")))
        test_only |= {(*module, name) for name in tests}
    return {m: c for m, c in codes.items() if not any(m[: len(t)] == t for t in test_only)}


def _exported_macros(codes: dict[Module, str]) -> dict[str, Module]:
    """Each `#[macro_export]` macro (a name at the crate root) → the module defining it."""
    return {
        name: module
        for module, code in codes.items()
        for name in re.findall(r"#\[macro_export\]\s*macro_rules!\s*(\w+)", code)
    }


def rust_module_graph() -> dict[Module, set[Module]]:
    """Each module of the core (the test-only ones left out) → the modules it uses."""
    codes = _rust_sources()
    macros = _exported_macros(codes)
    graph = {}
    for module, code in codes.items():
        inline = [
            (m.start(), _block_end(code, m.end() - 1), m.group(1))
            for m in re.finditer(r"\bmod\s+(\w+)\s*\{", code)
        ]
        used, parsed = set(), 0
        for start in _PATH_START.finditer(code):
            if start.start() < parsed:
                continue  # inside the path before (`super::super::`, a group)
            here = list(module) + [name for a, b, name in inline if a < start.start() < b]
            paths = _paths(code, start.end())
            parsed = max((end for _, end in paths), default=start.end())
            for segments, _ in paths:
                kind = start.group(1)
                if kind in ("crate", "$crate"):
                    target = segments
                else:
                    base = here[:-1] if kind == "super" else here
                    while segments and segments[0] == "super":
                        base, segments = base[:-1], segments[1:]
                    target = base + segments
                used.add(_resolve(tuple(target), codes, macros))
        graph[module] = {m for m in used if m != module}
    return graph


def _resolve(path: Module, modules: dict, macros: dict[str, Module]) -> Module:
    for k in range(len(path), 0, -1):
        if path[:k] in modules:
            return path[:k]
    return macros.get(path[0], ()) if path else ()


def rust_layers(graph: dict[Module, set[Module]], folder: Module = ()) -> dict[str, set[str]]:
    """The modules just below `folder` (a file or a folder each) → those of them they use,
    through any of their own submodules. At the crate root, `lib` stands for lib.rs: it
    declares every top-level module, and a module that uses a name of the root uses it."""
    depth = len(folder)
    below = [m for m in graph if len(m) > depth and m[:depth] == folder]
    layers = {m[depth]: set() for m in below}
    for module in below:
        for target in graph[module]:
            if target[:depth] != folder:
                continue
            if len(target) > depth and target[depth] != module[depth]:
                layers[module[depth]].add(target[depth])
            elif target == () == folder:
                layers[module[depth]].add("lib")
    if folder == ():
        layers["lib"] = {name for name in layers if name != "lib"}
    return layers


def test_the_rust_graph_sees_the_uses():
    """The scan finds what is known to be there, and only outside the tests (so that no
    cycle means no cycle, not a blind scan)."""
    graph = rust_module_graph()
    layers = rust_layers(graph)
    assert {"api", "operators", "neighbours", "simd", "points", "csr"} <= set(layers)
    assert "tests" not in layers and "testing" not in layers  # #[cfg(test)] mod x;
    assert {"operators", "motion", "corrections"} <= layers["api"]
    assert {"neighbours", "simd", "csr", "points"} <= layers["operators"]
    assert "operators" in layers["motion"]
    operators = rust_layers(graph, ("operators",))
    assert {"families", "node_matrices"} <= operators["gradient"]
    assert "families" in operators["renormalisation"]
    kernel = ("operators", "kernel")
    assert kernel in graph[(*kernel, "cubic_spline")]  # `use super::Shape`
    macros = _exported_macros(_rust_sources())
    assert macros["by_dim"] == ("points",)
    assert macros["with_fixed_kernel"] == kernel
    # the tests of the grid compare it with the search: not a use of the search
    assert ("neighbours", "search") not in graph[("neighbours", "grid")]
    assert ("neighbours", "grid") in graph[("neighbours", "search")]
    assert rust_layers({("a",): {()}, ("b",): {("a",)}}) == {
        "a": {"lib"},
        "b": {"a"},
        "lib": {"a", "b"},
    }


def test_no_rust_module_cycle():
    graph = rust_module_graph()
    folders = {m[:k] for m in graph for k in range(len(m))}
    for folder in sorted(folders):
        assert cycles(rust_layers(graph, folder)) == [], folder


def test_lib_rs_only_declares_and_reexports():
    """lib.rs holds module declarations, re-exports and attributes, no items of its own."""
    code, _ = _without_tests(_rust_code((RUST_SRC / "lib.rs").read_text(encoding="utf-8")))
    items = re.sub(r"#!?\[[^\]]*\]|(?:pub\s+)?(?:mod\s+\w+|use\s+[^;]+);", "", code)
    assert items.split() == []


def _map_rows(heading: str) -> str:
    """The table of docs/architecture.md under the section whose title holds ``heading``."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text.split(heading, 1)[1].split("\n## ", 1)[0]
    return "\n".join(line for line in section.splitlines() if line.startswith("| `"))


def test_the_architecture_page_maps_every_folder_and_module():
    """docs/architecture.md is the map of the tree: its tables name every top-level
    module and folder of ``python/compatcloud`` and of ``rust/core/src``, and every
    module of the Python folders."""
    python_map = _map_rows("## `python/compatcloud`")
    entries = [
        p
        for p in PACKAGE.iterdir()
        if (p.suffix == ".py" and not p.name.startswith("_"))
        or (p.is_dir() and (p / "__init__.py").exists() and p.name != "workflow")
    ]
    assert len(entries) > 5
    for entry in entries:
        name = entry.stem if entry.suffix == ".py" else f"{entry.name}/"
        assert f"`{name}`" in python_map, f"{name} is not on the map"
        if entry.is_dir():
            row = next(line for line in python_map.splitlines() if f"`{name}`" in line)
            for module in entry.glob("*.py"):
                if module.name != "__init__.py":
                    assert f"`{module.stem}`" in row, f"{name}{module.name} is not on the map"
    rust_map = _map_rows("## `rust/core`")
    for entry in RUST_SRC.iterdir():
        if entry.name in ("lib.rs", "tests.rs", "testing.rs"):
            continue
        name = entry.name if entry.suffix == ".rs" else f"{entry.name}/"
        assert f"`{name}" in rust_map, f"rust/core/src/{name} is not on the map"
