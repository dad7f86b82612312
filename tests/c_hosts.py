"""The C hosts of tests/c_host/ (``host.c`` of FMI 2.0, ``host3.c`` of FMI 3.0): compiled with gcc,
no libpython linked, and their command line for the paper's plant and controller."""

from __future__ import annotations

import subprocess
from pathlib import Path

from fmpy import extract, read_model_description

HERE = Path(__file__).resolve().parent

#: the source of the C host of each FMI version
SOURCES = {2: "host.c", 3: "host3.c"}


def compile_host(fmi_version: int, exe: Path) -> Path:
    """``tests/c_host/`` host of ``fmi_version`` compiled into ``exe``."""
    import fmpy

    include = Path(fmpy.__file__).parent / "c-code"  # host3.c includes FMPy's FMI 3.0 headers
    source = HERE / "c_host" / SOURCES[fmi_version]
    cmd = ["gcc", "-O1", "-I", str(include), "-o", str(exe), str(source), "-ldl"]
    subprocess.run(cmd if fmi_version == 3 else cmd[:2] + cmd[4:], check=True)
    return exe


def host_args(
    exe: Path, fmus: dict, tmp_path: Path, n_steps: int, plant_token: str | None = None
) -> list[str]:
    """The host's command line for the plant and controller at ``fmus`` (name -> path), unzipped
    in ``tmp_path``; ``plant_token`` replaces the plant's GUID (FMI 2.0) or instantiation token."""
    dirs, tokens, vr, outs, ins = {}, {}, {}, {}, {}
    for name, path in fmus.items():
        md = read_model_description(str(path))
        dirs[name] = extract(str(path), unzipdir=str(tmp_path / name))
        tokens[name] = md.guid if md.fmiVersion.startswith("2") else md.instantiationToken
        vr[name] = {v.name: v.valueReference for v in md.modelVariables}
        outs[name] = [v.name for v in md.modelVariables if v.causality == "output"]
        ins[name] = [v.name for v in md.modelVariables if v.causality == "input"]
    pout, cin = outs["RobotPlant"], ins["CooperativeController"]
    return [
        str(exe),
        dirs["RobotPlant"],
        plant_token or tokens["RobotPlant"],
        dirs["CooperativeController"],
        tokens["CooperativeController"],
        str(n_steps),
        "1000",
        ",".join(str(vr["RobotPlant"][x]) for x in pout),
        ",".join(str(pout.index(x)) for x in cin),
        ",".join(str(vr["CooperativeController"][x]) for x in cin),
        ",".join(str(vr["CooperativeController"][f"u{i}"]) for i in (1, 2, 3)),
        ",".join(str(vr["RobotPlant"][f"u{i}"]) for i in (1, 2, 3)),
    ]
