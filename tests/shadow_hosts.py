"""A host process whose sys.path has packages of the FMUs' names (``plant_src``,
``controller_src``, ``orchestration``, ``pythonfmu``) that raise on import: an FMU that imports
the host's modules instead of its own fails there."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

SHADOWED_NAMES = ("plant_src", "controller_src", "orchestration", "pythonfmu")

#: argv: stop time, step size, then the FMUs; prints the rows of F_n (plant) or u1 (controller)
#: of two FMPy runs of each, the shadow packages' import errors and the shadowed modules loaded
_SCRIPT = """
import json, sys
from fmpy import simulate_fmu
stop, step = float(sys.argv[1]), float(sys.argv[2])
def run(p):
    r = simulate_fmu(p, stop_time=stop, step_size=step, output_interval=step)
    return r["F_n" if "Plant" in p else "u1"].tolist()
rows = {p: [run(p) for _ in range(2)] for p in sys.argv[3:]}
errors = {}
for name in %r:
    try:
        __import__(name)
    except ImportError as exc:
        errors[name] = str(exc)
print(json.dumps({"rows": rows, "errors": errors,
                  "loaded": sorted(m for m in sys.modules if m.split(".")[0] in errors)}))
""" % (SHADOWED_NAMES,)


def shadow_packages(folder: Path) -> Path:
    """``folder`` with a package of each of SHADOWED_NAMES that raises 'host copy of NAME'."""
    for name in SHADOWED_NAMES:
        (folder / name).mkdir(parents=True, exist_ok=True)
        (folder / name / "__init__.py").write_text(f"raise ImportError('host copy of {name}')\n")
    return folder


def run_shadowed(
    paths, cwd: Path, stop_time: float = 0.05, step_size: float = 1e-3, timeout: float = 300
) -> dict:
    """Run the FMUs at ``paths`` with FMPy in a child process whose sys.path starts with the
    shadow packages (made in ``cwd``/shadow); its JSON output (``rows``, ``errors``, ``loaded``)."""
    shadow = shadow_packages(Path(cwd) / "shadow")
    env = {**os.environ, "PYTHONPATH": str(shadow)}
    r = subprocess.run(
        [sys.executable, "-c", _SCRIPT, str(stop_time), str(step_size), *map(str, paths)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout)


def check_shadowed_run(out: dict) -> None:
    """The shadow packages were first on the child's path and none of them is loaded."""
    assert out["errors"] == {n: f"host copy of {n}" for n in SHADOWED_NAMES}
    assert out["loaded"] == []  # the FMUs' modules live under private names only
