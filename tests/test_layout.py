"""The layout (docs/architecture.md), read from the source: every module has a
layer, nothing imports upward or in a cycle, the library never imports the CLI or
the studies, every docstring says what its module may import, no file or class
is too large, and the command line starts without the numerical stack."""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

import faultwatch

PACKAGE = Path(faultwatch.__file__).resolve().parent

#: The layers, low to high: a module may import from its own layer or lower only
#: (module-level, function-level and ``import_module``/``__import__`` string
#: imports alike).
LAYERS = (
    "kernels",
    "protocol & maths",
    "detectors",
    "data in/out",
    "pipelines",
    "live",
    "studies",
    "cli",
)

#: Every module of src/faultwatch -> its layer ("io" is ``io/__init__.py``,
#: "__init__" the top-level package). A new module needs a row here.
MODULES: dict[str, str] = {
    # kernels
    "__init__": "kernels",  # lazy (PEP 562): imports exceptions; the rest by name
    "exceptions": "kernels",
    "_kernels": "kernels",
    # the detector protocol and the maths on arrays
    "_base": "protocol & maths",
    "_validation": "protocol & maths",
    "stats": "protocol & maths",
    "components": "protocol & maths",
    "thresholds": "protocol & maths",
    "sequential": "protocol & maths",
    "frozen": "protocol & maths",
    "wavelets": "protocol & maths",
    "contributions": "protocol & maths",
    "alarms": "protocol & maths",
    "observers": "protocol & maths",
    "moments": "protocol & maths",
    "hinge": "protocol & maths",
    "plants": "protocol & maths",
    "plants._base": "protocol & maths",
    "plants._control": "protocol & maths",
    "plants._faults": "protocol & maths",
    "plants._motor": "protocol & maths",
    "plants._profiles": "protocol & maths",
    "plants._simulate": "protocol & maths",
    "plants._tank": "protocol & maths",
    "plants.thesis": "protocol & maths",
    "datasets": "protocol & maths",
    "datasets._tep": "protocol & maths",
    "datasets.tep_published": "protocol & maths",
    # detectors
    "monitor": "detectors",
    "pca_missing": "detectors",
    "dynamic": "detectors",
    "cva": "detectors",
    "cva_mewma": "detectors",
    "drift": "detectors",
    "residual": "detectors",
    "kalman": "detectors",
    "kalman.calibration": "detectors",
    "kalman.estimator": "detectors",
    "kalman.filtering": "detectors",
    "kalman.identification": "detectors",
    "kalman.kernels": "detectors",
    "kalman.model": "detectors",
    # data in and out
    "io": "data in/out",
    "io.batches": "data in/out",
    "io.checks": "data in/out",
    "io.columns": "data in/out",
    "io.dialect": "data in/out",
    "io.layout": "data in/out",
    "io.models": "data in/out",
    "io.outages": "data in/out",
    "io.outputs": "data in/out",
    "io.silent": "data in/out",
    "io.tables": "data in/out",
    "io.times": "data in/out",
    "quality": "data in/out",
    "operating": "data in/out",
    "metrics": "data in/out",
    "report": "data in/out",
    "plotting": "data in/out",
    "examples": "data in/out",
    # pipelines
    "scoring": "pipelines",
    "streaming": "pipelines",
    "dask": "pipelines",
    "alarmfile": "pipelines",
    "lines": "pipelines",
    "watch": "pipelines",
    "fleet": "pipelines",
    "testing": "pipelines",  # the conformance suite: fit, stream, save and load
    # the live dashboard
    "live": "live",
    "live.plant": "live",
    "live.server": "live",
    "live.sources": "live",
    "live.store": "live",
    # studies
    "studies": "studies",
    "studies.candidates": "studies",
    "studies.families": "studies",
    "studies.fresh": "studies",
    "studies.gaps": "studies",
    "studies.new_states": "studies",
    "studies.inject": "studies",
    "studies.scenarios": "studies",
    "studies.select": "studies",
    "studies.skab": "studies",
    "studies.suite": "studies",
    "studies.tep": "studies",
    "studies.thesis": "studies",
    # the command line
    "cli": "cli",
    "cli.__main__": "cli",
    "cli._common": "cli",
    "cli._quality": "cli",
    "cli.benchmark": "cli",
    "cli.fleet": "cli",
    "cli.lab": "cli",
    "cli.model": "cli",
    "cli.scale": "cli",
    "cli.serve": "cli",
    "cli.watch": "cli",
}

#: The one documented upward dependency: the detector registry in ``_base``
#: imports the built-in detector modules by name (``_BUILTIN_MODULES``), on first
#: use of the registry, so that ``import faultwatch`` and the CLI stay fast.
#: module -> (modules it may import although they are higher, why).
UPWARD_EXCEPTIONS: dict[str, tuple[frozenset[str], str]] = {
    "_base": (
        frozenset(
            {"monitor", "dynamic", "cva", "cva_mewma", "residual", "drift", "kalman"}
        ),
        "the detector registry loads the built-in detectors lazily, by name",
    ),
}

MAX_FILE_LINES = 1800
MAX_CLASS_LINES = 800


def _name(path: Path) -> str:
    """Table name of a source file: ``cli/model.py`` -> ``cli.model``."""
    parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts) or "__init__"


def _is_package(name: str) -> bool:
    return name == "__init__" or (PACKAGE / name.replace(".", "/")).is_dir()


SOURCES: dict[str, Path] = {_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


@dataclass(frozen=True)
class Import:
    """One dependency of a module on another module of faultwatch."""

    source: str
    target: str
    line: int
    how: str  # "module level", "in <function>", "string", "TYPE_CHECKING"

    def __str__(self) -> str:
        path = SOURCES[self.source]
        where = path.relative_to(PACKAGE) if path.is_relative_to(PACKAGE) else path
        return f"{self.source} imports {self.target} ({self.how}, {where}:{self.line})"


def _resolve(dotted: str) -> str | None:
    """The table name of the faultwatch module an absolute import reaches."""
    if dotted == "faultwatch":
        return "__init__"
    if not dotted.startswith("faultwatch."):
        return None
    parts = dotted.removeprefix("faultwatch.").split(".")
    for end in range(len(parts), 0, -1):
        candidate = ".".join(parts[:end])
        if candidate in SOURCES:
            return candidate
    return "__init__"


def _package_of(source: str) -> str:
    """Absolute package a relative import in ``source`` starts from."""
    if source == "__init__":
        return "faultwatch"
    if _is_package(source):
        return f"faultwatch.{source}"
    head = source.rpartition(".")[0]
    return f"faultwatch.{head}" if head else "faultwatch"


def _absolute(source: str, module: str | None, level: int) -> str:
    if not level:
        return module or ""
    base = _package_of(source).split(".")
    base = base[: len(base) - level + 1]
    return ".".join([*base, module] if module else base)


def _docstring_nodes(tree: ast.AST) -> set[int]:
    """ids of the docstring constants (not counted as string imports)."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(
            node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef
        ):
            body = node.body
            if (
                body
                and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
            ):
                found.add(id(body[0].value))
    return found


@cache
def _imports(source: str) -> tuple[Import, ...]:
    """Every dependency of ``source`` on a faultwatch module.

    ``import`` and ``from ... import`` at module level, inside functions and under
    ``if TYPE_CHECKING``; and string constants that name a faultwatch module
    exactly (``import_module("faultwatch.cli")``, ``__import__``, a table of
    module names).
    """
    tree = ast.parse(SOURCES[source].read_text(encoding="utf-8"))
    docstrings = _docstring_nodes(tree)
    found: list[Import] = []

    def add(dotted: str, line: int, how: str) -> None:
        target = _resolve(dotted)
        if target is None or target == source:
            return
        if how == "string" and source.startswith(f"{target}."):
            return  # its own package by name (importlib.resources.files)
        item = Import(source, target, line, how)
        if item not in found:
            found.append(item)

    def visit(node: ast.AST, how: str) -> None:
        for child in ast.iter_child_nodes(node):
            inner = how
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                inner = "TYPE_CHECKING"
            elif isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                inner = how if how != "module level" else f"in {child.name}()"
            if isinstance(child, ast.Import):
                for alias in child.names:
                    add(alias.name, child.lineno, how)
            elif isinstance(child, ast.ImportFrom):
                base = _absolute(source, child.module, child.level)
                for alias in child.names:
                    full = f"{base}.{alias.name}"
                    reached = _resolve(full)
                    is_module = reached is not None and (
                        f"faultwatch.{reached}" == full
                    )
                    add(full if is_module else base, child.lineno, how)
            elif (
                isinstance(child, ast.Constant)
                and isinstance(child.value, str)
                and id(child) not in docstrings
            ):
                text = child.value
                if text.startswith("faultwatch.") and _resolve(text) == (
                    text.removeprefix("faultwatch.")
                ):
                    add(text, child.lineno, "string")
            visit(child, inner)

    visit(tree, "module level")
    return tuple(found)


def _layer(name: str) -> int:
    return LAYERS.index(MODULES[name])


def _excepted(item: Import) -> bool:
    allowed, _ = UPWARD_EXCEPTIONS.get(item.source, (frozenset(), ""))
    return item.how == "string" and item.target in allowed


def _in_library(name: str) -> bool:
    return name.split(".")[0] not in ("cli", "studies")


# ---------------------------------------------------------------------------
# the table itself
# ---------------------------------------------------------------------------


def test_every_module_has_a_layer():
    unknown = sorted(set(SOURCES) - set(MODULES))
    assert not unknown, (
        f"modules without a layer: {unknown}; add each to MODULES in "
        "tests/test_layout.py (and to docs/architecture.md)"
    )
    gone = sorted(set(MODULES) - set(SOURCES))
    assert not gone, f"MODULES names modules that do not exist: {gone}; remove them"
    assert set(MODULES.values()) <= set(LAYERS)


def test_the_upward_exceptions_are_the_registry_only():
    assert set(UPWARD_EXCEPTIONS) == {"_base"}
    registry = {item.target for item in _imports("_base") if item.how == "string"}
    allowed, _ = UPWARD_EXCEPTIONS["_base"]
    assert registry <= allowed, registry - allowed


# ---------------------------------------------------------------------------
# (a) no import from a higher layer; (b) no cycle; (c) the library stays below
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("source", sorted(SOURCES))
def test_no_import_from_a_higher_layer(source):
    if source not in MODULES:
        pytest.fail(f"{source} has no layer: add it to MODULES in tests/test_layout.py")
    upward = [
        f"{item}: layer {MODULES[item.target]!r} is above {MODULES[source]!r}"
        for item in _imports(source)
        if item.target in MODULES
        and _layer(item.target) > _layer(source)
        and not _excepted(item)
    ]
    assert not upward, "\n".join(upward)


def _graph() -> dict[str, set[str]]:
    """Module -> the modules it imports when running (annotations and the
    documented registry exception left out)."""
    graph: dict[str, set[str]] = {name: set() for name in SOURCES}
    for name in SOURCES:
        for item in _imports(name):
            if item.how != "TYPE_CHECKING" and not _excepted(item):
                graph[name].add(item.target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def connect(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                connect(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            connect(node)
    return found


def test_no_import_cycle():
    graph = _graph()
    messages = []
    for component in _cycles(graph):
        members = set(component)
        edges = [
            str(item)
            for name in component
            for item in _imports(name)
            if item.target in members and item.how != "TYPE_CHECKING"
        ]
        messages.append(f"import cycle among {component}:\n  " + "\n  ".join(edges))
    assert not messages, "\n".join(messages)


def test_the_cycle_finder_finds_cycles():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


@pytest.mark.parametrize(
    "source", sorted(name for name in SOURCES if _in_library(name))
)
def test_the_library_never_imports_the_cli_or_the_studies(source):
    offenders = [
        f"{item} (the library never imports cli/ or studies/, in any form)"
        for item in _imports(source)
        if not _in_library(item.target)
    ]
    assert not offenders, "\n".join(offenders)


def test_the_import_reader_sees_every_form(tmp_path, monkeypatch):
    code = (
        '"""Doc naming faultwatch.cli (a docstring, not an import)."""\n'
        "from typing import TYPE_CHECKING\n"
        "import importlib\n"
        "from . import monitor\n"
        "from .studies.suite import run_suite\n"
        "if TYPE_CHECKING:\n"
        "    from .dask import open_client\n"
        "def late():\n"
        "    from .cli import main\n"
        "    importlib.import_module('faultwatch.watch')\n"
        "    __import__('faultwatch.fleet')\n"
    )
    monkeypatch.setitem(SOURCES, "zz_probe", tmp_path / "zz_probe.py")
    (tmp_path / "zz_probe.py").write_text(code, encoding="utf-8")
    monkeypatch.setattr(
        sys.modules[__name__],
        "_package_of",
        lambda source: "faultwatch",
    )
    _imports.cache_clear()
    try:
        seen = {(item.target, item.how) for item in _imports("zz_probe")}
    finally:
        _imports.cache_clear()
    assert seen == {
        ("monitor", "module level"),
        ("studies.suite", "module level"),
        ("dask", "TYPE_CHECKING"),
        ("cli", "in late()"),
        ("watch", "string"),
        ("fleet", "string"),
    }


# ---------------------------------------------------------------------------
# (g) never take a private name from another module
# ---------------------------------------------------------------------------

#: The benchmark scripts: clients of the package, held to the same rule.
BENCHMARKS: dict[str, Path] = {
    f"benchmarks/{path.name}": path
    for path in sorted(
        (Path(__file__).resolve().parents[1] / "benchmarks").glob("*.py")
    )
}


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _module_named(dotted: str) -> str | None:
    """The table name of the faultwatch module ``dotted`` names exactly, else None."""
    reached = _resolve(dotted)
    if reached is None:
        return None
    exact = "faultwatch" if reached == "__init__" else f"faultwatch.{reached}"
    return reached if exact == dotted else None


def _private_names_taken(source: str | None, path: Path) -> list[tuple[int, str]]:
    """Where ``path`` takes an underscore name from another faultwatch module.

    ``from faultwatch.x import _name`` (relative too) and ``x._name`` on a name
    bound to a faultwatch module by an import (``from . import x``, ``import
    faultwatch.x as x``, ``import faultwatch.x``), at module level or inside
    functions. Private modules (``_kernels``, ``plants._base``) and dunders are
    not private names; ``source`` is the table name of the module itself (None
    for a script outside the package).
    """
    tree = ast.parse(path.read_text(encoding="utf-8"))
    modules: dict[str, str] = {}  # local name -> faultwatch module it is bound to
    taken: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.asname and _module_named(alias.name):
                    modules[alias.asname] = _module_named(alias.name)
                elif not alias.asname and alias.name.split(".")[0] == "faultwatch":
                    modules["faultwatch"] = "__init__"
        elif isinstance(node, ast.ImportFrom):
            base = (
                _absolute(source, node.module, node.level)
                if source is not None
                else node.module or ""
            )
            owner = _module_named(base)
            for alias in node.names:
                submodule = _module_named(f"{base}.{alias.name}")
                if submodule is not None:
                    modules[alias.asname or alias.name] = submodule
                elif owner not in (None, source) and _is_private(alias.name):
                    taken.append((node.lineno, f"from {base} import {alias.name}"))
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and _is_private(node.attr)):
            continue
        chain: list[str] = []
        value = node.value
        while isinstance(value, ast.Attribute):
            chain.insert(0, value.attr)
            value = value.value
        if not (isinstance(value, ast.Name) and value.id in modules):
            continue
        bound = modules[value.id]
        head = "faultwatch" if bound == "__init__" else f"faultwatch.{bound}"
        dotted = ".".join([head, *chain])
        owner = _module_named(dotted)
        if owner in (None, source) or _module_named(f"{dotted}.{node.attr}"):
            continue  # an attribute of an object, the module itself, a submodule
        taken.append((node.lineno, f"{ast.unparse(node)} ({dotted})"))
    return sorted(taken)


@pytest.mark.parametrize("source", [*sorted(SOURCES), *BENCHMARKS])
def test_no_private_name_taken_from_another_module(source):
    if source in SOURCES:
        path, where = SOURCES[source], SOURCES[source].relative_to(PACKAGE)
        taken = _private_names_taken(source, path)
    else:
        path, where = BENCHMARKS[source], source
        taken = _private_names_taken(None, path)
    assert not taken, (
        "never take a private (underscore) name from another module: if two "
        "modules need it, it is public in the lower one\n"
        + "\n".join(f"{where}:{line}: {text}" for line, text in taken)
    )


def test_the_private_name_reader_sees_every_form(tmp_path, monkeypatch):
    code = (
        "import faultwatch.dask\n"
        "import faultwatch.alarms as al\n"
        "from . import alarms, _kernels\n"
        "from .plants import _base\n"
        "from .alarms import _run_lengths, hysteresis\n"
        "from .cli._common import _split_names as split\n"
        "def late():\n"
        "    from .studies.tep import _pct\n"
        "    return (alarms._delays_kernel, al._x, faultwatch.dask._compute,\n"
        "            _kernels.spe, _base.Plant, faultwatch.__version__,\n"
        "            alarms.AlarmDelayFilter._active)\n"
    )
    (tmp_path / "zz_probe.py").write_text(code, encoding="utf-8")
    monkeypatch.setattr(
        sys.modules[__name__], "_package_of", lambda source: "faultwatch"
    )
    taken = _private_names_taken("zz_probe", tmp_path / "zz_probe.py")
    assert {text for _, text in taken} == {
        "from faultwatch.alarms import _run_lengths",
        "from faultwatch.cli._common import _split_names",
        "from faultwatch.studies.tep import _pct",
        "alarms._delays_kernel (faultwatch.alarms)",
        "al._x (faultwatch.alarms)",
        "faultwatch.dask._compute (faultwatch.dask)",
    }


# ---------------------------------------------------------------------------
# (d) docstrings; (e) sizes; (f) no module-level __getattr__
# ---------------------------------------------------------------------------


def _may_import(source: str) -> str | None:
    doc = ast.get_docstring(ast.parse(SOURCES[source].read_text(encoding="utf-8")))
    for paragraph in (doc or "").split("\n\n"):
        if paragraph.strip().startswith("May import:"):
            return paragraph.strip()
    return None


@pytest.mark.parametrize("source", sorted(SOURCES))
def test_every_module_says_what_it_may_import(source):
    assert _may_import(source), (
        f"{SOURCES[source].relative_to(PACKAGE)}: the module docstring needs a "
        "paragraph starting 'May import:' naming what it may import"
    )


@pytest.mark.parametrize("source", sorted(SOURCES))
def test_no_file_or_class_is_too_large(source):
    path = SOURCES[source]
    text = path.read_text(encoding="utf-8")
    problems = []
    lines = text.count("\n") + (not text.endswith("\n") and bool(text))
    if lines > MAX_FILE_LINES:
        problems.append(f"{path.relative_to(PACKAGE)} has {lines} lines")
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ClassDef):
            size = node.end_lineno - node.lineno + 1
            if size > MAX_CLASS_LINES:
                problems.append(
                    f"{path.relative_to(PACKAGE)}: class {node.name} has {size} lines"
                )
    assert not problems, (
        "; ".join(problems)
        + f" (at most {MAX_FILE_LINES} per file, {MAX_CLASS_LINES} per class)"
    )


@pytest.mark.parametrize("source", sorted(SOURCES))
def test_no_module_level_getattr_but_the_lazy_package(source):
    tree = ast.parse(SOURCES[source].read_text(encoding="utf-8"))
    hooks = [
        node.lineno
        for node in tree.body
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and node.name == "__getattr__"
    ]
    if source == "__init__":
        assert hooks, "the top-level package is lazy (PEP 562 __getattr__)"
    else:
        assert not hooks, (
            f"{SOURCES[source].relative_to(PACKAGE)}:{hooks[0]}: a module-level "
            "__getattr__ (re-exports by a hook); import the name from its home"
        )


# ---------------------------------------------------------------------------
# the command line starts light; the top-level package is lazy but complete
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("source", sorted(n for n in SOURCES if n.startswith("cli")))
def test_the_cli_imports_nothing_heavy_at_module_level(source):
    heavy = ("numpy", "pandas", "scipy", "matplotlib", "pywt", "pyarrow")
    allowed = {"exceptions", "__init__"}
    tree = ast.parse(SOURCES[source].read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            names = [node.module or ""]
        else:
            continue
        for name in names:
            assert not name.startswith(heavy), (
                f"{source} imports {name} at module level"
            )
    for item in _imports(source):
        if item.how == "module level":
            assert item.target in allowed or item.target.startswith("cli"), (
                f"{item}: the CLI imports the library inside its handlers only"
            )


def test_help_and_version_do_not_load_the_numerical_stack():
    code = (
        "import sys, contextlib, io\n"
        "from faultwatch.cli import main\n"
        "for argv in (['--version'], ['--help'], ['fit', '--help']):\n"
        "    with contextlib.redirect_stdout(io.StringIO()):\n"
        "        try:\n"
        "            main(argv)\n"
        "        except SystemExit:\n"
        "            pass\n"
        "heavy = sorted(m for m in ('numpy', 'pandas', 'scipy', 'matplotlib')\n"
        "               if m in sys.modules)\n"
        "print(','.join(heavy))\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert run.stdout.strip() == ""


def test_the_top_level_package_is_lazy_but_complete():
    for name in faultwatch.__all__:
        assert getattr(faultwatch, name) is not None, name
    from faultwatch import PCAMonitor
    from faultwatch.monitor import PCAMonitor as direct

    assert PCAMonitor is direct
    assert faultwatch.stats.spe is faultwatch.spe
    with pytest.raises(AttributeError):
        faultwatch.no_such_thing  # noqa: B018


@pytest.mark.parametrize(
    "old", ["demo", "lab", "tep_benchmark", "experiments", "scenarios"]
)
def test_the_old_paths_are_gone(old):
    assert not (PACKAGE / f"{old}.py").exists()
    with pytest.raises(ModuleNotFoundError):
        __import__(f"faultwatch.{old}")
