"""Every command and code block of README.md and docs/*.md runs.

The blocks are found by a CommonMark parser (markdown-it-py) and handled by their fence's language:

* ``bash``, ``sh``, ``shell``, ``console``: run by bash (``set -e``; in ``console`` only the lines
  after a ``$ `` prompt); ``python``: run as a script. Each in the document's own temporary copy
  of the repository (git's files, with the session's FMUs in ``fmus/``), one block after the other,
  so a block may use what an earlier block of the same document wrote.
* A block preceded by ``<!-- file: NAME -->`` is written to NAME in that copy instead (a system
  file that a later command reads, say).
* A block preceded by ``<!-- not run: why -->`` is left out; the reason is required.
* Any other language (``toml``, ``json``, ``text``...) is shown, not run. A block without a
  language, or an indented one, is an error: the reader cannot tell whether it runs.

Long runs are shortened: a ``robocosim run``/``study`` command (or ``python -m orchestration``)
gets ``--stop-time`` of at most :data:`SHORT` s (added where it has none), and a Python block's
``stop_time=X`` is lowered to it likewise. ``make`` would run the whole suite again or the full demo,
so a block with it must be marked ``not run``.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from cli_helpers import robocosim

markdown_it = pytest.importorskip("markdown_it")

ROOT = Path(__file__).resolve().parent.parent
SHORT = 0.2  # s, the longest stop time a documented run gets here
TIMEOUT = 600  # s per block
SHELLS = {"bash", "sh", "shell", "console"}
RUN = SHELLS | {"python", "py"}
MARK = re.compile(r"<!--\s*(not run|file)\s*:\s*(.*?)\s*-->", re.DOTALL)
CLI = re.compile(r"\b(robocosim|python3? -m orchestration)\s+(run|study)\b")
STOP = re.compile(r"--stop-time[ =](\S+)")
#: bash stops at the first failing command and names it
PROLOGUE = "set -euo pipefail\ntrap 'echo \"failed: $BASH_COMMAND\" >&2' ERR\n"
PY_STOP = re.compile(r"\bstop_time\s*=\s*([0-9][0-9_.eE+-]*)")


@dataclass
class Block:
    doc: str  # path relative to ROOT
    line: int  # first line of the block's content, 1-based
    lang: str
    text: str
    mark: tuple[str, str] | None  # ("not run", why) or ("file", name)

    @property
    def id(self) -> str:
        return f"{self.doc}:{self.line}"


def _docs() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def blocks(path: Path, root: Path = ROOT) -> list[Block]:
    """The code blocks of a Markdown file, each with the marker comment just before it."""
    tokens = markdown_it.MarkdownIt("commonmark").parse(path.read_text())
    out = []
    for i, tok in enumerate(tokens):
        if tok.type not in ("fence", "code_block"):
            continue
        mark = None
        if i and tokens[i - 1].type == "html_block":
            m = MARK.search(tokens[i - 1].content)
            mark = (m.group(1), m.group(2)) if m else None
        lang = tok.info.split()[0].lower() if tok.type == "fence" and tok.info.strip() else ""
        out.append(Block(str(path.relative_to(root)), tok.map[0] + 1, lang, tok.content, mark))
    return out


def all_blocks() -> list[Block]:
    return [b for p in _docs() for b in blocks(p)]


def shorten_shell(line: str) -> str:
    """``robocosim run/study ...`` with its stop time at most SHORT s."""
    m = CLI.search(line)
    if not m:
        return line
    stop = STOP.search(line, m.end())
    if stop:
        try:
            value = min(float(stop.group(1)), SHORT)
        except ValueError:
            return line
        return line[: stop.start(1)] + f"{value:g}" + line[stop.end(1) :]
    return line[: m.end()] + f" --stop-time {SHORT:g}" + line[m.end() :]


def shorten_python(text: str) -> str:
    def lower(m: re.Match) -> str:
        return m.group(0)[: m.start(1) - m.start(0)] + f"{min(float(m.group(1)), SHORT)!r}"

    return PY_STOP.sub(lower, text)


def shell_script(block: Block) -> str:
    lines = block.text.splitlines()
    if block.lang == "console":
        lines = [ln[2:] for ln in lines if ln.startswith("$ ")]
    body = "\n".join(shorten_shell(ln) for ln in lines)
    return f"{PROLOGUE}{body}\n"


@pytest.fixture(scope="session")
def doc_folders(tmp_path_factory, built_fmus):
    """A temporary copy of the repository per document, with the session's FMUs."""
    files = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
    ).stdout.split(b"\0")
    made: dict[str, Path] = {}

    def folder(doc: str) -> Path:
        if doc not in made:
            d = tmp_path_factory.mktemp("doc")
            for name in files:
                if name and (ROOT / name.decode()).is_file():
                    dest = d / name.decode()
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(ROOT / name.decode(), dest)
            for path in built_fmus.values():
                shutil.copy2(path, d / "fmus" / path.name)
            # with the marker of the folder they were built in: robocosim's to rebuild there
            shutil.copy2(path.parent / ".robocosim.json", d / "fmus" / ".robocosim.json")
            made[doc] = d
        return made[doc]

    return folder


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    return env


def _run(cmd: list[str], cwd: Path, block: Block) -> None:
    # a session of its own: on a timeout the whole group (a study's workers too) is ended
    proc = subprocess.Popen(
        cmd,
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=_env(),
        start_new_session=True,
    )
    try:
        out, _ = proc.communicate(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)  # robocosim stops cleanly on SIGTERM
        try:
            proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
        pytest.fail(f"{block.id}: did not finish within {TIMEOUT} s")
    if proc.returncode != 0:
        tail = "\n".join(out.strip().splitlines()[-15:])
        pytest.fail(f"{block.id}: {block.lang} block failed ({proc.returncode}):\n{tail}")


def test_every_code_block_says_whether_it_runs():
    """A reader (and this file) must tell from the fence whether a block runs."""
    bad = [
        f"{b.id}: {'indented' if not b.lang else 'fenced'} block without a language"
        for b in all_blocks()
        if not b.lang and b.mark is None
    ]
    bad += [
        f"{b.id}: 'not run' needs a reason"
        for b in all_blocks()
        if b.mark and b.mark[0] == "not run" and not b.mark[1]
    ]
    assert not bad, "\n".join(bad)


RUNNABLE = [
    b
    for b in all_blocks()
    if (b.mark is None and b.lang in RUN) or (b.mark is not None and b.mark[0] == "file")
]


#: a block of this many commands of the CLI or more takes over 10 s (marked slow)
SLOW_COMMANDS = 3
COMMAND = re.compile(r"^\s*(?:\$ )?(?:robocosim|python3? -m orchestration)\s", re.MULTILINE)


def _param(block: Block):
    slow = len(COMMAND.findall(block.text)) >= SLOW_COMMANDS
    return pytest.param(block, id=block.id, marks=[pytest.mark.slow] if slow else [])


@pytest.mark.parametrize("block", [_param(b) for b in RUNNABLE])
def test_block_runs(block: Block, doc_folders, tmp_path):
    cwd = doc_folders(block.doc)
    if block.mark and block.mark[0] == "file":
        dest = cwd / block.mark[1]
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(block.text)
        return
    if block.lang in SHELLS:
        script = shell_script(block)
        assert not re.search(r"(^|[;&|]\s*)make\b", script, re.M), (
            f"{block.id}: runs make (the whole suite or the demo): mark it <!-- not run: why -->"
        )
        _run(["bash", "-c", script], cwd, block)
    else:
        script = tmp_path / "block.py"
        script.write_text(shorten_python(block.text))
        _run([sys.executable, str(script)], cwd, block)


# ------------------------------------------------------------------ the machinery itself


def test_shortening():
    assert shorten_shell("robocosim run   # x") == "robocosim run --stop-time 0.2   # x"
    assert (
        shorten_shell("robocosim study --stop-time 10 --x") == "robocosim study --stop-time 0.2 --x"
    )
    assert shorten_shell("robocosim run --stop-time 0.1") == "robocosim run --stop-time 0.1"
    assert shorten_shell("robocosim build") == "robocosim build"
    assert shorten_python("f(stop_time=50.0, x=1)") == "f(stop_time=0.2, x=1)"
    assert shorten_python("f(stop_time = 0.1)") == "f(stop_time = 0.1)"


def test_blocks_and_markers(tmp_path):
    doc = tmp_path / "x.md"
    doc.write_text(
        "text\n\n<!-- not run: needs a Dask scheduler -->\n```bash\nrobocosim study\n```\n\n"
        "<!-- file: s.toml -->\n```toml\na = 1\n```\n\n<!-- not run: far away -->\n\ntext\n\n"
        "```python\nprint(1)\n```\n\n    indented\n"
    )
    found = [(b.line, b.lang, b.mark) for b in blocks(doc, tmp_path)]
    assert found == [
        (4, "bash", ("not run", "needs a Dask scheduler")),
        (9, "toml", ("file", "s.toml")),
        (17, "python", None),
        (21, "", None),
    ]
    script = shell_script(Block("x.md", 1, "console", "$ robocosim run\noutput\n", None))
    assert script == PROLOGUE + "robocosim run --stop-time 0.2\n"


# ---------------------------------------------------------------------- the README's quick-start commands
def test_readme_jacobi_quick_start_command_runs(tmp_path, built_fmus):
    (line,) = [
        ln.strip()
        for ln in (ROOT / "README.md").read_text().splitlines()
        if ln.strip().startswith("robocosim run --step") and "--scheme jacobi" in ln
    ]
    args = shlex.split(line.split("#")[0])[1:]
    args[args.index("--output") + 1] = str(tmp_path / "run2")
    fmu_dir = next(iter(built_fmus.values())).parent
    r = robocosim(*args, "--fmu-dir", str(fmu_dir))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "run2" / "results.csv").is_file()
