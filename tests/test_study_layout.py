"""The study package's layout: the generic engine names no quantity of a system (a study kind
brings its own), and no class name is used twice in the project."""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "orchestration"
#: names of the paper system's signals and metrics (orchestration/paper/study.py has them)
PAPER_NAMES = re.compile(
    r"F_n|F_d|W_tau|W_n|force_drop|force_error|path_error|max_delta|in_defect|w_delta"
)


def _code(path: Path) -> str:
    """The module without its docstrings and comments (examples there may name a system)."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr):
            if isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
                body[0].value.value = ""
    return ast.unparse(tree)


def test_the_generic_study_engine_names_no_quantity_of_the_paper():
    found = {
        str(p.relative_to(ROOT)): sorted(set(PAPER_NAMES.findall(_code(p))))
        for p in sorted((ROOT / "study").rglob("*.py"))
    }
    assert {p: names for p, names in found.items() if names} == {}
    assert PAPER_NAMES.search(_code(ROOT / "paper" / "study.py"))  # the pattern does find them


def _protocol(node: ast.ClassDef) -> bool:
    return any(getattr(b, "id", getattr(b, "attr", "")) == "Protocol" for b in node.bases)


def test_no_two_classes_share_a_name():
    """(A Protocol may carry the name of the class it describes for a lower layer.)"""
    where = defaultdict(list)
    for p in sorted(ROOT.rglob("*.py")):
        for node in ast.walk(ast.parse(p.read_text())):
            if (
                isinstance(node, ast.ClassDef)
                and not node.name.startswith("_")
                and not _protocol(node)
            ):
                where[node.name].append(str(p.relative_to(ROOT)))
    assert {n: ps for n, ps in where.items() if len(ps) > 1} == {}
