"""The package layout (issues 18, 28): modules by role, estimators/ holds estimators only, an
import of one of magbench's own modules inside a function says why it is not at module level,
and the import-linter contracts of pyproject.toml hold: the layer order (no import up a layer)
and no import cycle inside a package. The contracts see function-level imports too."""

import ast
import inspect
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import magbench
from magbench.estimators import REGISTRY, Estimator

ROOT = Path(magbench.__file__).parent
ROLES = {"sim", "io", "models", "solvers", "estimators", "analysis", "bench", "report"}
# modules at the top: the CLI, the plug-in scaffold, the exception hierarchy every layer raises,
# and the README's `magbench.testing.check_estimator` (a re-export of bench/testing.py); api.py: magbench.run
TOP = {"__init__.py", "cli.py", "scaffold.py", "errors.py", "testing.py", "api.py"}


def _own(node) -> bool:
    """An import statement of one of magbench's modules (relative, or absolute magbench.*)."""
    if isinstance(node, ast.ImportFrom):
        return node.level > 0 or (node.module or "").split(".")[0] == "magbench"
    if isinstance(node, ast.Import):
        return any(a.name.split(".")[0] == "magbench" for a in node.names)
    return False


def uncommented_function_imports(path: Path) -> list[int]:
    """Lines of imports of magbench modules inside a function without a comment: on the
    statement's own lines, or on the line above the first of a run of import statements."""
    lines = path.read_text().splitlines()
    bad = []
    for fn in ast.walk(ast.parse("\n".join(lines), str(path))):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for owner in ast.walk(fn):
            for field in ("body", "orelse", "finalbody", "handlers"):
                body = getattr(owner, field, None)
                if not isinstance(body, list):
                    continue
                reason = False  # a comment above the current run of imports
                for st in body:
                    if not isinstance(st, (ast.Import, ast.ImportFrom)):
                        reason = False
                        continue
                    above = lines[st.lineno - 2].strip() if st.lineno > 1 else ""
                    reason = reason or above.startswith("#")
                    own_lines = lines[st.lineno - 1:st.end_lineno]
                    if _own(st) and not (reason or any("#" in ln for ln in own_lines)):
                        bad.append(st.lineno)
    return sorted(set(bad))


def test_function_level_imports_of_magbench_modules_say_why():
    bad = {str(p.relative_to(ROOT.parent)): lines for p in sorted(ROOT.rglob("*.py"))
           if (lines := uncommented_function_imports(p))}
    assert not bad, ("imports of magbench modules inside functions without a comment saying why "
                     f"(lift them to module level, or give the reason on the line above): {bad}")


def test_the_check_sees_an_uncommented_function_level_import(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("import os\n\n\ndef f():\n    from .x import y\n    return y\n\n\n"
                 "def g():\n    # lazy: start-up time\n    from .x import y\n    from magbench import z\n"
                 "    return y, z\n\n\n"
                 "def h():\n    import json\n    from magbench.io import data  # a cycle\n    return json, data\n")
    assert uncommented_function_imports(f) == [5]


def lint_imports(project: Path) -> subprocess.CompletedProcess:
    """import-linter's check of the contracts in project/pyproject.toml on project/magbench
    (lint-imports puts its working directory first on sys.path); no cache written."""
    code = "import sys; from importlinter.cli import lint_imports; sys.exit(lint_imports(no_cache=True, no_logo=True))"
    return subprocess.run([sys.executable, "-c", code], cwd=project, capture_output=True, text=True, timeout=300)


def test_the_layer_and_cycle_contracts_hold():
    run = lint_imports(ROOT.parent)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "Contracts: 2 kept, 0 broken." in run.stdout, run.stdout


@pytest.fixture(scope="module")
def package_copy(tmp_path_factory) -> Path:
    """A copy of the package and its pyproject.toml, to break on purpose."""
    project = tmp_path_factory.mktemp("layers")
    shutil.copytree(ROOT, project / "magbench", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT.parent / "pyproject.toml", project)
    return project


def _add(path: Path, text: str):
    original = path.read_text()
    path.write_text(original + text)
    return original


@pytest.mark.parametrize("module, added, reported", [
    # a model that reaches up to the runner, inside a function
    ("models/tensor.py", "\n\ndef _up():\n    from ..bench import runner  # on purpose\n    return runner\n",
     "magbench.models.tensor -> magbench.bench.runner"),
    # one of the independent siblings importing the other
    ("solvers/newton.py", "\nfrom ..models import tensor  # on purpose\n",
     "magbench.solvers.newton -> magbench.models.tensor"),
    # a cycle inside one layer: fields <-> simulate
    ("sim/fields.py", "\n\ndef _cycle():\n    from . import simulate  # on purpose\n    return simulate\n",
     "No cycles are allowed in magbench.sim."),
], ids=["up-a-layer", "siblings", "cycle"])
def test_the_contracts_fail_on_a_deliberate_bad_import(package_copy, module, added, reported):
    path = package_copy / "magbench" / module
    original = _add(path, added)
    try:
        run = lint_imports(package_copy)
    finally:
        path.write_text(original)
    assert run.returncode == 1, run.stdout + run.stderr
    assert "Contracts: 1 kept, 1 broken." in run.stdout and reported in run.stdout, run.stdout


def test_modules_live_in_a_role_package():
    top = {p.name for p in ROOT.glob("*.py")}
    assert top <= TOP, f"modules at the top of magbench/ outside {sorted(TOP)}: {sorted(top - TOP)}"
    packages = {p.parent.name for p in ROOT.glob("*/__init__.py")}
    assert packages == ROLES, f"role packages: {sorted(packages)} != {sorted(ROLES)}"
    for pkg in ROLES:
        assert not [p for p in (ROOT / pkg).iterdir() if p.is_dir() and (p / "__init__.py").exists()], pkg


@pytest.mark.parametrize("path", sorted((ROOT / "estimators").glob("*.py")), ids=lambda p: p.name)
def test_estimators_holds_estimators_only(path):
    """estimators/: base.py (the contract), options.py (the option declarations) and one file per
    estimator, which defines a registered Estimator class; models, solvers and helpers live elsewhere."""
    if path.name in ("__init__.py", "base.py", "options.py"):
        return
    module = f"magbench.estimators.{path.stem}"
    registered = {target.partition(":")[0] for target in REGISTRY.values()}
    assert module in registered, f"{path.name} is in estimators/ but registers no estimator"
    mod = __import__(module, fromlist=["_"])
    own = [c for _, c in inspect.getmembers(mod, inspect.isclass)
           if issubclass(c, Estimator) and c.__module__ == module]
    assert own, f"{path.name} defines no Estimator class"


def test_package_data_names_packages_with_the_files():
    """pyproject's package-data: each key a package of magbench, each glob matching files (the
    HTML report's templates must ship in the wheel)."""
    import tomllib  # stdlib; only this test needs it

    setuptools = tomllib.loads((ROOT.parent / "pyproject.toml").read_text())["tool"]["setuptools"]
    data, mapped = setuptools["package-data"], setuptools.get("package-dir", {})
    assert "magbench.report" in data
    for package, globs in data.items():
        folder = ROOT.parent.joinpath(*mapped.get(package, package.replace(".", "/")).split("/"))
        assert (folder / "__init__.py").exists(), f"package-data: {package} is not a package"
        for g in globs:
            assert list(folder.glob(g)), f"package-data: {package}: {g} matches no file"


def test_no_tuning_narratives_or_dates_in_the_package():
    """Measurements that justify a default live in docs/design-notes.md, not in the code: no
    seed ranges ('seeds 1-20'), no 'Measured on/for' stories, no dates in package sources."""
    import re

    pattern = re.compile(r"seeds? \d+ ?[-–] ?\d+|20\d\d-\d\d-\d\d|[Mm]easured (on|for|weakest)")
    hits = [f"{p.relative_to(ROOT.parent)}:{i}: {line.strip()}"
            for p in sorted(ROOT.rglob("*.py")) for i, line in enumerate(p.read_text().splitlines(), 1)
            if pattern.search(line)]
    assert not hits, hits
