"""One source of truth each: the plant's outputs, the paper's wiring, the FMU registry, value
conversion by FMI type, the version; the system-file schema; adapters without physics."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path
from types import SimpleNamespace

import pytest

from orchestration.errors import InputError

ROOT = Path(__file__).resolve().parents[1]


def test_the_plant_outputs_follow_from_its_ports():
    from plant_src.model import OUTPUT_NAMES, OUTPUT_PORTS, PlantOutputs

    assert OUTPUT_NAMES == PlantOutputs._fields == tuple(p.name for p in OUTPUT_PORTS)
    assert len(OUTPUT_NAMES) == 18 and OUTPUT_NAMES[:3] == ("x_D", "y_D", "z_D")


def test_every_paper_loop_uses_the_one_table_of_connections():
    from controller_src import INPUT_NAMES, OUTPUT_NAMES, ControllerOutputs
    from orchestration.paper.connections import CONNECTIONS, measurements, moments, sources_of
    from orchestration.paper.wiring import paper_system
    from plant_src.model import PlantOutputs

    system = paper_system("nowhere")
    assert [(c.source, c.target) for c in system.connections] == list(CONNECTIONS)
    assert sources_of("plant") == ["controller.u1", "controller.u2", "controller.u3"]
    assert sources_of("controller") == [f"plant.{n}" for n in INPUT_NAMES]
    po = PlantOutputs(*range(18))
    assert measurements(po) == tuple(getattr(po, n) for n in INPUT_NAMES)
    co = ControllerOutputs(*map(float, range(len(OUTPUT_NAMES))))
    assert moments(co) == (co.u1, co.u2, co.u3)
    # none of the closed loops spells the connections out again
    for name in ("wiring", "monolithic", "sampled", "fmu_docs"):
        text = (ROOT / "orchestration" / "paper" / f"{name}.py").read_text()
        for wiring in ('f"controller.u{i}"', ".u1, ", "INPUT_NAMES", "po.q1"):
            assert wiring not in text, (name, wiring)


def test_the_fmu_registry_is_the_one_list_of_paper_fmus():
    from orchestration.paper.fmus import FMU_NAMES, PAPER_FMUS, _sources
    from orchestration.paper.wiring import paper_system

    assert FMU_NAMES == ("RobotPlant", "CooperativeController")
    assert set(_sources()) == set(FMU_NAMES)
    assert all(f.script.is_file() for f in PAPER_FMUS.values())
    system = paper_system("d")
    assert [(i.name, Path(i.fmu).name) for i in system.instances] == [
        (f.instance, f.file_name) for f in PAPER_FMUS.values()
    ]


def test_the_version_is_written_in_pyproject_only():
    import orchestration

    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert orchestration.__version__ == pyproject["project"]["version"]
    assert "0.1.0" not in (ROOT / "orchestration" / "__init__.py").read_text()


def _var(typ, items=None):
    return SimpleNamespace(type=typ, items=items, declared_type="Mode" if items else None)


@pytest.mark.parametrize(
    "typ,value,python,text",
    [
        ("Real", "2.5", 2.5, "2.5"),
        ("Real", 3, 3.0, "3.0"),
        ("Integer", "7", 7, "7"),
        ("Integer", 7.0, 7, "7"),
        ("Boolean", "TRUE", True, "true"),
        ("Boolean", 0, False, "false"),
        ("Boolean", True, True, "true"),
        ("String", 12, "12", "12"),
    ],
)
def test_one_conversion_of_start_values_by_type(typ, value, python, text):
    from orchestration.fmi.types import check_value, python_value, ssp_text

    check_value("a.x", _var(typ), value)
    got = python_value(typ, value)
    assert got == python and type(got) is type(python)
    assert ssp_text(typ, value) == text


@pytest.mark.parametrize(
    "typ,value,message",
    [
        ("Real", "abc", "value 'abc' of 'a.x' is not a number"),
        ("Real", float("inf"), "value inf of 'a.x' is not finite"),
        ("Integer", 1.5, "value 1.5 of 'a.x' is not an integer"),
        ("Integer", True, "value True of 'a.x' is not an integer"),
        ("Integer", 2**31, "does not fit a 32-bit fmi2Integer"),
        ("Boolean", "yes", "value 'yes' of 'a.x' is not a Boolean"),
        ("Enumeration", 3, "is not an item of the enumeration Mode (1 on, 2 off)"),
    ],
)
def test_one_check_of_start_values_by_type(typ, value, message):
    from orchestration.fmi.types import check_value

    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        check_value("a.x", _var(typ, {1: "on", 2: "off"} if typ == "Enumeration" else None), value)


def _modules(*packages: str) -> list[Path]:
    """Every Python module under the folders ``packages`` of the repository, found, not listed."""
    found = [f for p in packages for f in sorted((ROOT / p).rglob("*.py"))]
    return [f for f in found if "__pycache__" not in f.parts]


def test_the_other_modules_convert_through_fmi_types():
    types = ROOT / "orchestration" / "fmi" / "types.py"
    modules = _modules("orchestration", "plant_src", "controller_src")
    assert types in modules and ROOT / "orchestration" / "fmi" / "instance.py" in modules
    for f in modules:
        if f != types:
            text = f.read_text()
            assert 'in ("true", "1")' not in text and "int(float(" not in text, f


@pytest.mark.parametrize(
    "data,message",
    [
        ([], "f: the top level must be a table/object"),
        ({"x": 1}, "f: unknown key 'x'"),
        ({"instances": {}}, "f: 'instances' and 'connections' must be arrays of tables"),
        ({"instances": [{"name": "a"}]}, "f: instance #1 needs 'name' and 'fmu'"),
        (
            {"instances": [{"name": "a", "fmu": "a.fmu", "r": 1}]},
            "f: instance 'a': unknown key 'r'",
        ),
        (
            {"instances": [{"name": "a", "fmu": 3}]},
            "f: instance 'a': fmu = 3 must be the path of an FMU file (a string)",
        ),
        (
            {"instances": [{"name": "a", "fmu": "a.fmu", "parameters": 1}]},
            "f: instance 'a': 'parameters' must be a table",
        ),
        ({"connections": [{"from": "a.y"}]}, "f: connection #1 needs 'from' and 'to'"),
        (
            {"connections": [{"from": "a.y", "to": "b.u", "order": 1}]},
            "f: connection #1: unknown key 'order'",
        ),
        ({"error_signals": "a.y"}, "f: 'error_signals' must be a list of 'instance.variable'"),
        ({"stop_time": "soon"}, "f: stop_time 'soon' is not a number of seconds"),
    ],
)
def test_system_files_are_checked_against_one_schema(data, message):
    from orchestration.system.files import system_from_dict

    with pytest.raises(InputError) as info:
        system_from_dict(data, Path("."), "f")
    assert str(info.value).startswith(message)


def test_a_valid_system_file_makes_its_system():
    from orchestration.system.files import system_from_dict

    s = system_from_dict(
        {
            "stop_time": 2,
            "instances": [{"name": "a", "fmu": "a.fmu", "rate": 2, "parameters": {"k": 1}}],
            "connections": [{"from": "a.y", "to": "a.u", "extrapolation": 1}],
            "error_signals": ["a.y"],
        },
        Path("/base"),
    )
    assert s.stop_time == 2.0 and s.error_signals == ["a.y"]
    assert (s.instances[0].fmu, s.instances[0].rate) == (Path("/base/a.fmu"), 2)
    assert s.instances[0].parameters == {"k": 1}
    assert (s.connections[0].source, s.connections[0].extrapolation) == ("a.y", 1)


_ALLOWED_ADAPTER_IMPORTS = ("pythonfmu", "orchestration.fmu_runtime", "plant_src", "controller_src")


#: every adapter script of orchestration/paper/adapters/, found there
_ADAPTERS = [f for f in _modules("orchestration/paper/adapters") if f.name != "__init__.py"]


def test_every_paper_fmu_has_its_adapter_found_here():
    from orchestration.paper.fmus import PAPER_FMUS

    assert sorted(f.stem for f in _ADAPTERS) == sorted(PAPER_FMUS)


@pytest.mark.parametrize("path", _ADAPTERS, ids=lambda f: f.stem)
def test_adapters_declare_ports_and_call_the_model_without_physics(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert node.module.startswith(_ALLOWED_ADAPTER_IMPORTS), node.module
        assert not isinstance(node, ast.Import), "only the models and the FMU runtime"
        if isinstance(node, ast.BinOp):  # the end of the step, t + h, is the only arithmetic
            assert isinstance(node.op, ast.Add) and ast.unparse(node) == "t + h", ast.unparse(node)
        assert not isinstance(node, (ast.For, ast.While)), "no loops: the model integrates"


def test_the_strongly_connected_sets_of_a_graph():
    from orchestration.system.model import _cycles

    two_loops_and_a_tail = [
        ("a.u", "a.y"),
        ("a.y", "b.u"),
        ("b.u", "b.y"),
        ("b.y", "a.u"),
        ("c.y", "a.u"),  # into the first loop, not in it
        ("b.y", "d.u"),  # from the first loop into the second
        ("d.u", "d.y"),
        ("d.y", "e.u"),
        ("e.u", "e.y"),
        ("e.y", "d.u"),
        ("e.y", "f.u"),  # out of the second
    ]
    got = sorted(sorted(s) for s in _cycles(two_loops_and_a_tail))
    assert got == [["a.u", "a.y", "b.u", "b.y"], ["d.u", "d.y", "e.u", "e.y"]]
    assert _cycles([("a.y", "b.u"), ("b.u", "b.y"), ("b.y", "c.u")]) == []
