"""System files of the tests: an instance 'integ' closed through a gain instance 'gain'; the paper's
system."""

from __future__ import annotations

from pathlib import Path


def loop_toml(
    path: Path,
    integ: str | Path,
    gain: str | Path,
    head: str = "stop_time = 1.0",
    integ_parameters: str = "y0 = 1.0",
    gain_parameters: str = "k = -1.0",
) -> Path:
    """Write ``path``: ``head`` (top-level keys), instance 'integ' of ``integ`` with
    ``integ_parameters``, instance 'gain' of ``gain`` with ``gain_parameters`` (TOML lines; empty:
    none), connected integ.y -> gain.u and gain.y -> integ.u. FMU paths are written as given."""

    def params(text: str) -> str:
        return f"[instances.parameters]\n{text}\n" if text else ""

    path.write_text(f'''{head}
[[instances]]
name = "integ"
fmu = "{integ}"
{params(integ_parameters)}[[instances]]
name = "gain"
fmu = "{gain}"
{params(gain_parameters)}[[connections]]
from = "integ.y"
to = "gain.u"
[[connections]]
from = "gain.y"
to = "integ.u"
''')
    return path


def paper_toml(path: Path, fmu_dir: Path, fmi_version: int) -> Path:
    """A system file of the paper's system: its FMUs of ``fmi_version``, the parameters
    paper_system sets (none: the scenario's are the FMUs' defaults), wired by CONNECTIONS."""
    from orchestration.paper.connections import CONNECTIONS
    from orchestration.paper.wiring import paper_system

    system = paper_system(fmu_dir, fmi_version=fmi_version)
    lines = []
    for inst in system.instances:
        lines += ["[[instances]]", f'name = "{inst.name}"', f'fmu = "{inst.fmu}"']
        if inst.parameters:
            lines.append("[instances.parameters]")
            lines += [f"{k} = {v!r}" for k, v in inst.parameters.items()]
    for source, target in CONNECTIONS:
        lines += ["[[connections]]", f'from = "{source}"', f'to = "{target}"']
    path.write_text("\n".join(lines) + "\n")
    return path
