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
