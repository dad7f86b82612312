"""The repository documents itself: it names no design note kept outside it, and every
``docs/<name>.md <section>`` reference in its files names an existing file and section heading."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
SELF = str(Path(__file__).resolve().relative_to(ROOT))

# The names of the notes outside the repository, built from pieces so that this file does not
# contain them itself.
_OUTSIDE = ("ROBOT" + "_MODEL", "FEASI" + "BILITY", "COSIM" + "_NOTES", "TOOL" + "CHAIN")
OUTSIDE_NOTE = re.compile(r"\b(?:" + "|".join(_OUTSIDE) + r")\b")

_NUMBER = r"\d+(?:\.\d+)*"
# docs/<name>.md, optionally followed by "section" and a number or a range "1.3-1.4"; a
# reference wrapped onto the next line of a comment may have "#" between its parts
DOC_REF = re.compile(
    r"docs/([\w-]+)\.md(?:[\s#]+section)?(?:[\s#]+(" + _NUMBER + r")(?:-(" + _NUMBER + r"))?)?"
)
#: "section 2.2" or "sections 1-2" inside a docs/ file: one of its own headings
OWN_REF = re.compile(r"\bsections?\s+(" + _NUMBER + r")(?:-(" + _NUMBER + r"))?")
HEADING = re.compile(r"^#{2,6}\s+(" + _NUMBER + r")\.?\s", re.MULTILINE)


def _files() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
            cwd=ROOT,
            capture_output=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    paths = [ROOT / name for name in out.decode().split("\0") if name]
    return [p for p in paths if p.is_file()]


def _texts() -> dict[str, str]:
    return {
        str(p.relative_to(ROOT)): p.read_bytes().decode("utf-8", errors="ignore") for p in _files()
    }


def _sections() -> dict[str, set[str]]:
    return {p.stem: set(HEADING.findall(p.read_text())) for p in DOCS.glob("*.md")}


def _line(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def test_no_file_names_a_note_outside_the_repository():
    found = [
        f"{name}:{_line(text, m.start())}: {m.group(0)}"
        for name, text in _texts().items()
        for m in OUTSIDE_NOTE.finditer(text)
    ]
    assert not found, (
        "notes outside the repository are named (say it in docs/ instead):\n" + "\n".join(found)
    )


def test_docs_references_name_existing_files_and_sections():
    sections = _sections()
    bad, checked = [], 0
    for name, text in _texts().items():
        if name == SELF:
            continue  # its pattern examples are not references
        for m in DOC_REF.finditer(text):
            doc, numbers = m.group(1), [n for n in m.group(2, 3) if n]
            where = f"{name}:{_line(text, m.start())}: {m.group(0).strip()}"
            if doc not in sections:
                bad.append(f"{where}: no docs/{doc}.md")
                continue
            checked += 1
            bad += [
                f"{where}: docs/{doc}.md has no section {n}"
                for n in numbers
                if n not in sections[doc]
            ]
    assert not bad, "\n".join(bad)
    assert checked, "no docs/ reference found: the pattern no longer matches the references"


def test_docs_sections_cited_inside_docs_exist():
    sections = _sections()
    bad = []
    for doc in sections:
        text = (DOCS / f"{doc}.md").read_text()
        # references to another docs/ file are the test above's (keep the line count)
        text = DOC_REF.sub(lambda m: "\n" * m.group(0).count("\n"), text)
        bad += [
            f"docs/{doc}.md:{_line(text, m.start())}: {m.group(0)}"
            for m in OWN_REF.finditer(text)
            for n in m.group(1, 2)
            if n and n not in sections[doc]
        ]
    assert not bad, "\n".join(bad)


def test_the_patterns_match_what_they_should():
    assert OUTSIDE_NOTE.search("see " + _OUTSIDE[3] + ".md") and OUTSIDE_NOTE.search(
        "(" + _OUTSIDE[2] + " 3.4)"
    )
    assert not OUTSIDE_NOTE.search("the feasibility of a toolchain")
    m = DOC_REF.search("(docs/model.md 1.3-1.4)")
    assert m.group(1, 2, 3) == ("model", "1.3", "1.4")
    assert DOC_REF.search("docs/model.md section 1,").group(2) == "1"
    assert DOC_REF.search("# see docs/cosimulation.md\n    # 2.2 here").group(2) == "2.2"
    assert DOC_REF.search("[docs/model.md](docs/model.md)").group(2) is None
    assert OWN_REF.findall("(section 3.2) and sections 1-2") == [("3.2", ""), ("1", "2")]
    assert HEADING.findall("## 1. Arm\n### 1.1 Geometry (assumed)\n#### 10.2.3 x\n") == [
        "1",
        "1.1",
        "10.2.3",
    ]
