"""The shape of the code: layers import only downwards (import-linter, contracts in
pyproject.toml), and no function in ``orchestration`` is longer than 60 lines or more complex
than 15 (radon's cyclomatic complexity)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
from radon.complexity import cc_visit

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 60
MAX_COMPLEXITY = 15
PACKAGES = sorted(
    p.name
    for p in (ROOT / "orchestration").iterdir()
    if p.is_dir() and (p / "__init__.py").exists()
)


def test_layers_import_only_downwards():
    lint = Path(sys.executable).with_name("lint-imports")
    r = subprocess.run(
        [str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]


def test_the_layer_check_counts_type_hints_too():
    """An import under ``if TYPE_CHECKING:`` is an import: the contracts do not exclude them."""
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    assert config.get("exclude_type_checking_imports", False) is False


def _functions(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node


def _offenders(files: list[Path]) -> list[str]:
    out = []
    for f in files:
        rel = f.relative_to(ROOT)
        for fn in _functions(f):
            lines = fn.end_lineno - fn.lineno + 1
            if lines > MAX_LINES:
                out.append(f"{rel}:{fn.lineno} {fn.name}: {lines} lines")
        for block in cc_visit(f.read_text()):
            items = [block] + list(getattr(block, "methods", []))
            for b in items:
                if b.complexity > MAX_COMPLEXITY and getattr(b, "letter", "F") in ("F", "M"):
                    out.append(f"{rel}:{b.lineno} {b.name}: complexity {b.complexity}")
    return sorted(set(out))


@pytest.mark.parametrize("package", ["."] + PACKAGES)
def test_functions_are_short_and_simple(package):
    base = ROOT / "orchestration"
    files = sorted(base.glob("*.py")) if package == "." else sorted((base / package).rglob("*.py"))
    offenders = _offenders([f for f in files if "__pycache__" not in f.parts])
    assert not offenders, "\n".join(offenders)


def test_no_test_module_imports_another():
    """Shared fixtures live in conftest.py, shared helpers in modules that are not test modules."""
    imports = []
    for f in sorted((ROOT / "tests").glob("test_*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            imports += [f"{f.name}: {n}" for n in names if n.split(".")[0].startswith("test_")]
    assert not imports, "\n".join(imports)


def _imported_modules(path: Path) -> set[str]:
    """The ``orchestration`` modules a file imports, at the top or inside a function."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return {m for m in found if m.startswith("orchestration.")}


def test_no_two_modules_of_a_package_import_each_other():
    """Not even lazily, inside a function: a circle hides which module is the base."""
    for package in PACKAGES:
        files = {
            f"orchestration.{package}.{f.stem}": f
            for f in (ROOT / "orchestration" / package).glob("*.py")
            if f.stem != "__init__"
        }
        imports = {m: _imported_modules(f) & set(files) for m, f in files.items()}
        for m, targets in imports.items():
            for t in targets:
                assert m not in imports[t], f"{m} and {t} import each other"
