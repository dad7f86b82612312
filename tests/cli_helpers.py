"""Running the robocosim command line from the tests."""

from __future__ import annotations

import subprocess
import sys


def robocosim(*args, cwd=None) -> subprocess.CompletedProcess:
    """``python -m orchestration ARGS`` in a child process, output captured."""
    return subprocess.run(
        [sys.executable, "-m", "orchestration", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
    )


def one_line_exit_2(capsys, *argv) -> str:
    """``robocosim ARGV`` in this process: exit status 2 and one line ``robocosim CMD: error:
    ...`` on stderr, no traceback; returns that line."""
    from orchestration.cli.main import main

    code = main(list(argv))
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith(f"robocosim {argv[0]}: error:"), err
    assert "Traceback" not in err
    return lines[0]
