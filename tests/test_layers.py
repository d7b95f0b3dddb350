"""The layering of the packages and the no-private-names rule, enforced.

Layers (``[tool.importlinter]`` in pyproject.toml): cli > dashboards > studies > agents >
lander; no package imports one above it. Private names (``_x``, not dunder) stay in their
module: no ``from X import _name``, no ``import a._b``, and no ``obj._name`` unless the
module itself defines ``_name`` (``self._x``/``cls._x`` are always fine). Each rule is
also run on a small copy with one deliberate break, so neither can pass vacuously.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("lander", "agents", "studies", "dashboards", "cli")
CHECKED = (*PACKAGES, "benchmarks")
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


# ------------------------------------------------------------------- layering


def lint_imports(root: Path) -> subprocess.CompletedProcess[str]:
    """``lint-imports`` with ``root``'s pyproject.toml, importing the packages in ``root``."""
    if not LINT_IMPORTS.is_file():
        pytest.fail(f"{LINT_IMPORTS} is missing: pip install -e '.[dev]' installs import-linter")
    return subprocess.run(
        [str(LINT_IMPORTS), "--config", str(root / "pyproject.toml"), "--no-cache"],
        cwd=root,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_no_package_imports_a_layer_above_it():
    result = lint_imports(ROOT)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "Contracts: 1 kept, 0 broken." in result.stdout


@pytest.mark.parametrize(
    ("where", "line"),
    [
        ("studies/_layer_probe.py", "import dashboards.report"),
        ("lander/_layer_probe.py", "from agents import dqn"),
        ("dashboards/_layer_probe.py", "def f():\n    from cli import main\n"),
    ],
)
def test_an_upward_import_breaks_the_layers_contract(tmp_path, where, line):
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    for package in PACKAGES:
        shutil.copytree(
            ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__")
        )
    (tmp_path / where).write_text(line + "\n")
    result = lint_imports(tmp_path)
    assert result.returncode != 0, result.stdout[-3000:]
    assert "0 kept, 1 broken" in result.stdout
    assert where.replace("/", ".").removesuffix(".py") in result.stdout


# -------------------------------------------------------------- private names


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _defined_names(tree: ast.Module) -> set[str]:
    """Every name the module defines: functions, classes, variables, attributes set."""
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store | ast.Del):
            names.add(node.attr)
        elif isinstance(node, ast.arg):
            names.add(node.arg)
    return names


#: Private names a library grants to the classes that extend it: each with where it does.
GRANTED = {
    # Ray Tune hands schedulers a wrapped controller whose whitelist names it
    # (``TuneController._wrapped``: ``runner_whitelist_attr``).
    "_set_trial_status": "ray.tune.execution.tune_controller",
}


def private_reaches(path: Path) -> list[str]:
    """``path:line: what`` for each private name of another module used in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    own = _defined_names(tree)
    siblings = {p.stem for p in path.parent.glob("*.py")}
    problems: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        line = getattr(node, "lineno", 0)
        where = f"{path}:{line}"
        if isinstance(node, ast.ImportFrom):
            module = node.module or ""
            parts = module.split(".")
            sibling = len(parts) == 1 and parts[0] in siblings  # e.g. benchmarks/_common.py
            if node.level == 0 and any(map(_private, parts)) and not sibling:
                problems.append((line, f"{where}: from {module} import (a private module)"))
            problems += [
                (line, f"{where}: from {module} import {a.name}")
                for a in node.names
                if _private(a.name)
            ]
        elif isinstance(node, ast.Import):
            problems += [
                (line, f"{where}: import {a.name}")
                for a in node.names
                if any(map(_private, a.name.split(".")[1:]))
            ]
        elif isinstance(node, ast.Attribute) and _private(node.attr):
            base = node.value
            if isinstance(base, ast.Name) and base.id in ("self", "cls"):
                continue
            if node.attr not in own and node.attr not in GRANTED:
                problems.append((line, f"{where}: {ast.unparse(base)}.{node.attr}"))
    return [text for _, text in sorted(problems)]


def test_no_private_name_is_used_outside_its_module():
    files = [f for d in CHECKED for f in sorted((ROOT / d).rglob("*.py"))]
    assert len(files) > 50, "the checked folders hold fewer modules than expected"
    problems = [p for f in files for p in private_reaches(f)]
    assert not problems, "private names used outside their module:\n" + "\n".join(problems)


def test_each_granted_private_name_is_still_granted():
    import importlib
    import inspect

    for name, module in GRANTED.items():
        assert f'"{name}"' in inspect.getsource(importlib.import_module(module)), name


def test_the_private_name_check_finds_each_kind_of_reach(tmp_path):
    (tmp_path / "_helpers.py").write_text("X = 1\n")
    module = tmp_path / "mod.py"
    module.write_text(
        textwrap.dedent("""\
        import optuna_dashboard._cli
        from _helpers import X
        from optuna._imports import try_import
        from studies.spec import _format_errors, parse_spec
        import studies.spec as spec


        class Driver:
            def __init__(self, study):
                self._cache = {}
                self.study = study

            def recover(self, t, other):
                self.study._storage.set_trial_user_attr(t._trial_id, "x", 1)
                other._cache.clear()
                return self.__class__.__name__, spec.__file__, self._cache
        """)
    )
    found = [p.split(": ", 1)[1] for p in private_reaches(module)]
    assert found == [
        "import optuna_dashboard._cli",
        "from optuna._imports import (a private module)",
        "from studies.spec import _format_errors",
        "self.study._storage",
        "t._trial_id",
    ]
