"""The layout (docs/architecture.md): the library never imports the CLI or the
studies, the command line starts without the numerical stack, old paths re-export."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

import faultwatch

PACKAGE = Path(faultwatch.__file__).resolve().parent

#: Old module paths kept one release as re-exports -> their new home.
SHIMS = {
    "experiments": "studies.thesis",
    "scenarios": "studies.suite",
    "tep_benchmark": "studies.tep",
    "lab": "cli.lab",
    "demo": "cli.lab",
}

#: Modules written for this layout; each docstring says what it may import.
LAYOUT_MODULES = [
    "cli/__init__.py",
    "cli/__main__.py",
    "cli/_common.py",
    "cli/model.py",
    "cli/lab.py",
    "cli/watch.py",
    "cli/benchmark.py",
    "studies/thesis.py",
    "studies/suite.py",
    "studies/tep.py",
    *(f"{name}.py" for name in SHIMS),
    "__init__.py",
    "watch.py",
]


def _imports(path: Path) -> list[tuple[str, str | None]]:
    """(absolute module imported, enclosing function or None) for every import."""
    package = ".".join(("faultwatch", *path.relative_to(PACKAGE).parent.parts))
    found: list[tuple[str, str | None]] = []

    def visit(node: ast.AST, function: str | None) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and ast.unparse(child.test) == "TYPE_CHECKING":
                continue  # annotations only
            inner = function
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                inner = function or child.name
            if isinstance(child, ast.Import):
                found.extend((alias.name, function) for alias in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    parts = package.split(".")[
                        : len(package.split(".")) - child.level + 1
                    ]
                    base = ".".join([*parts, base] if base else parts)
                found.append((base, function))
                found.extend(
                    (f"{base}.{alias.name}", function) for alias in child.names
                )
            visit(child, inner)

    visit(ast.parse(path.read_text(encoding="utf-8")), None)
    return found


def _library_modules() -> list[Path]:
    shims = {PACKAGE / f"{name}.py" for name in SHIMS}
    return [
        path
        for path in sorted(PACKAGE.rglob("*.py"))
        if path.relative_to(PACKAGE).parts[0] not in ("cli", "studies")
        and path not in shims
    ]


def test_the_library_never_imports_the_cli_or_the_studies():
    offenders = []
    for path in _library_modules():
        for module, function in _imports(path):
            if path.name == "watch.py" and function == "__getattr__":
                continue  # the deprecated aliases of the old `watch` command
            if module.startswith(("faultwatch.cli", "faultwatch.studies")):
                offenders.append(f"{path.relative_to(PACKAGE)} imports {module}")
    assert offenders == []


def test_the_cli_imports_nothing_heavy_at_module_level():
    heavy = ("numpy", "pandas", "scipy", "matplotlib", "pywt", "pyarrow")
    allowed = ("faultwatch.exceptions", "faultwatch.cli", "faultwatch.__version__")
    for path in sorted((PACKAGE / "cli").glob("*.py")):
        for module, function in _imports(path):
            if function is not None:
                continue
            assert not module.startswith(heavy), (path.name, module)
            if module.startswith("faultwatch"):
                assert module.startswith(allowed) or module == "faultwatch", (
                    path.name,
                    module,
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


@pytest.mark.parametrize(("old", "new"), sorted(SHIMS.items()))
def test_old_paths_re_export_the_new_homes(old, new):
    shim = importlib.import_module(f"faultwatch.{old}")
    home = importlib.import_module(f"faultwatch.{new}")
    assert "deprecated location, kept one release" in shim.__doc__.lower()
    for name in shim.__all__:
        if name != "add_parser" or old != "tep_benchmark":
            assert getattr(shim, name) is getattr(home, name), name
    if old == "tep_benchmark":  # the command moved to the CLI
        from faultwatch.cli.benchmark import add_parser

        assert shim.add_parser is add_parser
        assert shim.run_benchmark is home.run_benchmark
        assert shim._pca_method is home._pca_method


@pytest.mark.parametrize("relative", LAYOUT_MODULES)
def test_layout_modules_say_what_they_hold_and_may_import(relative):
    doc = ast.get_docstring(ast.parse((PACKAGE / relative).read_text(encoding="utf-8")))
    assert doc, relative
    assert "may import" in doc.lower(), relative
