"""Every FMI 2.0 type through the master, on the project's C test FMUs (tests/c_fmu/): a counter
with an Integer output, a pass-through of one variable of each type (direct feedthrough) and a
model that reads a file from its resources. Each alone equals ``fmpy.simulate_fmu``; typed
connections under both schemes; start values; CSV and SSP round trips; failures before the first
row; a study over the counter system."""

from __future__ import annotations

import csv
import json
import re
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from c_fmus import RESOURCE_DATA, SRC, build_all, build_c_fmu, needs_gcc
from cli_helpers import robocosim
from fmpy.ssp.ssd import read_ssd

from orchestration.cosim.adaptive import cosimulate_adaptive
from orchestration.cosim.master import cosimulate
from orchestration.errors import CoSimError, InputError
from orchestration.output.tables import read_results
from orchestration.system.files import load_system
from orchestration.system.model import Connection, Instance, System
from orchestration.system.ssp import NS, export_ssp, load_ssp

START_TEXT = 'say "hi", twice'  # string_in's start value in Passthrough.xml
TYPES = ("real", "int", "enum", "bool", "string")


@pytest.fixture(scope="module")
def cf(tmp_path_factory):
    needs_gcc()
    d = tmp_path_factory.mktemp("c_fmus")
    fmus = build_all(d)
    md = (SRC / "Passthrough.xml").read_text()
    fmus["no_start"] = build_c_fmu(
        "Passthrough",
        d,
        md.replace('<Integer start="7"/>', "<Integer/>"),
        fmu_name="PassthroughNoStart",
    )
    counter = (SRC / "Counter.xml").read_text()
    fmus["counter_flags"] = build_c_fmu(
        "Counter",
        d,
        counter.replace(
            'canHandleVariableCommunicationStepSize="true"',
            'canHandleVariableCommunicationStepSize="true" canGetAndSetFMUstate="true"',
        ),
        fmu_name="CounterFlags",
    )
    return fmus


def counter_to_pass(cf, period=0.125, **values) -> System:
    return System(
        [
            Instance("c", cf["counter"], {"period": period}),
            Instance("p", cf["passthrough"], dict(values)),
        ],
        [Connection("c.count", "p.int_in")],
        stop_time=1.0,
    )


def two_passes(cf, values: dict) -> System:
    """p1 (inputs given ``values``) feeds every output into the input of the same type of p2."""
    return System(
        [Instance("p1", cf["passthrough"], dict(values)), Instance("p2", cf["passthrough"])],
        [Connection(f"p1.{t}_out", f"p2.{t}_in") for t in TYPES],
        stop_time=1.0,
    )


VALUES = {
    "real_in": -0.25,
    "int_in": -12,
    "enum_in": 3,
    "bool_in": False,
    "string_in": 'a, "quoted" text',
}


# ---------------------------------------------------------------------- against FMPy
@pytest.mark.parametrize(
    "name,step,stop",
    [("counter", 0.25, 10.0), ("passthrough", 0.125, 1.0), ("resource", 0.125, 1.0)],
)
def test_each_alone_equals_fmpy_simulate_fmu(cf, name, step, stop):
    ours = cosimulate(System([Instance("x", cf[name])]), str(step), stop_time=stop).signals
    theirs = fmpy.simulate_fmu(str(cf[name]), step_size=step, output_interval=step, stop_time=stop)
    assert len(ours) == len(theirs) == round(stop / step) + 1
    np.testing.assert_array_equal(ours["time"], theirs["time"])
    for col in theirs.dtype.names[1:]:
        assert ours[f"x.{col}"].dtype == theirs[col].dtype, col  # int32, bool, float64
        np.testing.assert_array_equal(ours[f"x.{col}"], theirs[col], err_msg=col)
    if name == "counter":
        assert ours["x.count"][-1] == 10 and len(set(ours["x.count"])) == 11
    if name == "resource":
        np.testing.assert_array_equal(ours["x.value"][:4], RESOURCE_DATA)
    if name == "passthrough":  # FMPy records no String; ours keeps it
        assert ours["x.string_out"].dtype.kind == "U"
        assert set(ours["x.string_out"]) == {START_TEXT}


# ---------------------------------------------------------------------- typed coupling
def test_counter_to_pass_through_same_step_under_gauss_seidel_previous_under_jacobi(cf):
    gs = cosimulate(counter_to_pass(cf), "0.125", "gauss-seidel").signals
    ja = cosimulate(counter_to_pass(cf), "0.125", "jacobi").signals
    count = gs["c.count"]
    np.testing.assert_array_equal(count, np.arange(9))  # one period per step
    np.testing.assert_array_equal(ja["c.count"], count)
    assert gs["p.int_out"].dtype == np.int32
    np.testing.assert_array_equal(gs["p.int_out"], count)
    np.testing.assert_array_equal(ja["p.int_out"][1:], count[:-1])
    assert ja["p.int_out"][0] == count[0]  # exchanged in initialization


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_a_connection_of_each_type_transfers_the_value(cf, scheme):
    r = cosimulate(two_passes(cf, VALUES), "0.125", scheme)
    s = r.signals
    dtypes = {"real": "f", "int": "i", "enum": "i", "bool": "b", "string": "U"}
    for t in TYPES:
        for inst in ("p1", "p2"):
            col = s[f"{inst}.{t}_out"]
            assert col.dtype.kind == dtypes[t]
            assert list(col) == [VALUES[f"{t}_in"]] * len(s), (inst, t)
    assert r.metadata["column_types"]["p2.enum_out"] == "Enumeration"
    assert r.metadata["inputs_at_start_value"] == []


# ---------------------------------------------------------------------- start values
def test_unconnected_inputs_keep_their_start_values_and_are_listed(cf, tmp_path):
    r = cosimulate(counter_to_pass(cf), "0.125")
    s = r.signals
    assert r.metadata["inputs_at_start_value"] == [
        "p.real_in",
        "p.enum_in",
        "p.bool_in",
        "p.string_in",
    ]
    assert set(s["p.real_out"]) == {1.5} and set(s["p.enum_out"]) == {2}
    assert set(s["p.bool_out"]) == {True} and set(s["p.string_out"]) == {START_TEXT}
    # an input without a start value (which FMI 2.0 requires of an input) is refused in one line
    # naming it: FMPy's validation of the model description finds it first
    bad = System([Instance("q", cf["no_start"], {"real_in": 1.0})])
    with pytest.raises(InputError) as exc:
        bad.resolve()
    assert str(exc.value).startswith("instance 'q': ")
    assert re.search(
        r'modelDescription.xml: Variable "int_in" \(line \d+\) has no start value', str(exc.value)
    )
    assert "\n" not in str(exc.value)
    r = robocosim("inspect", str(cf["no_start"]))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr


# ---------------------------------------------------------------------- CSV
def _system_file(cf, path: Path) -> Path:
    path.write_text(f'''stop_time = 1.0
[[instances]]
name = "c"
fmu = "{cf["counter"]}"
[instances.parameters]
period = 0.125
start = 5
[[instances]]
name = "p"
fmu = "{cf["passthrough"]}"
[instances.parameters]
bool_in = false
enum_in = 3
string_in = 'a, "quoted" text'
[[connections]]
from = "c.count"
to = "p.int_in"
''')
    return path


def test_types_survive_the_csv_round_trip(cf, tmp_path):
    system = _system_file(cf, tmp_path / "sys.toml")
    out = tmp_path / "o"
    r = robocosim("run", "--system", str(system), "--step", "0.125", "--output", str(out))
    assert r.returncode == 0, r.stderr
    assert "note: unconnected inputs at their start values: p.real_in" in r.stdout
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["inputs_at_start_value"] == ["p.real_in"]
    back = read_results(out)
    ours = cosimulate(load_system(system), "0.125").signals
    assert back.dtype == ours.dtype
    for name in ours.dtype.names:
        np.testing.assert_array_equal(back[name], ours[name], err_msg=name)
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0] == ("time [s],c.count,p.real_out,p.int_out,p.enum_out,p.bool_out,p.string_out")
    # integers as integers, booleans as 0/1, strings quoted (quotes doubled)
    assert lines[2] == '0.125,6,1.5,6,3,0,"a, ""quoted"" text"'
    rows = list(csv.reader(lines))
    assert rows[-1] == ["1.0", "13", "1.5", "13", "3", "0", 'a, "quoted" text']


def test_all_real_results_csv_is_unchanged_in_content(cf, tmp_path):
    """The all-Real resource value column and time read back as the same doubles by numpy."""
    from orchestration.output.tables import write_csv

    s = cosimulate(
        System([Instance("x", cf["resource"])]), "0.125", stop_time=1.0, record=["x.value"]
    ).signals
    assert s.dtype == np.dtype([("time", "f8"), ("x.value", "f8")])
    write_csv(s, tmp_path / "r.csv")
    back = np.genfromtxt(tmp_path / "r.csv", delimiter=",", names=True, deletechars="")
    np.testing.assert_array_equal(back["x.value"], s["x.value"])


# ---------------------------------------------------------------------- SSP
def test_types_survive_the_ssp_round_trip(cf, tmp_path):
    system = two_passes(cf, VALUES)
    system.instances.insert(0, Instance("c", cf["counter"], {"period": 0.25, "start": 2}))
    system.instances[1].parameters.pop("int_in")
    system.connections.append(Connection("c.count", "p1.int_in"))
    path = export_ssp(system, tmp_path / "typed.ssp")
    read_ssd(str(path), validate=True)  # FMPy checks it against the schema
    root = ET.fromstring(zipfile.ZipFile(path).read("SystemStructure.ssd"))
    kinds = {
        (comp.get("name"), c.get("name")): c[0].tag.split("}")[1]
        for comp in root.iter(f"{{{NS['ssd']}}}Component")
        for c in comp.iter(f"{{{NS['ssd']}}}Connector")
    }
    items = [(i.get("name"), i.get("value")) for i in root.iter(f"{{{NS['ssc']}}}Item")]
    assert items == [("red", "1"), ("green", "2"), ("blue", "3")]  # one ssd:Enumerations entry
    assert kinds[("p2", "enum_in")] == "Enumeration" and kinds[("c", "count")] == "Integer"
    assert kinds[("p2", "string_in")] == "String" and kinds[("p2", "bool_out")] == "Boolean"
    back = load_ssp(path)
    assert back.stop_time == 1.0
    for a, b in zip(system.instances, back.instances):
        assert b.parameters == a.parameters
        assert [type(v) for v in b.parameters.values()] == [type(v) for v in a.parameters.values()]
    assert set(back.connections) == set(system.connections)
    x, y = cosimulate(system, "0.125").signals, cosimulate(back, "0.125").signals
    assert x.dtype == y.dtype and x.tolist() == y.tolist()
    assert list(y["p2.int_out"]) == [2, 2, 3, 3, 4, 4, 5, 5, 6]


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "sets,needle",
    [
        (["p.int_in=1.5"], "value '1.5' of 'p.int_in' is not an integer"),
        (
            ["p.enum_in=9"],
            "value '9' of 'p.enum_in' is not an item of the enumeration Colour "
            "(1 red, 2 green, 3 blue)",
        ),
        (["p.bool_in=maybe"], "value 'maybe' of 'p.bool_in' is not a Boolean"),
    ],
)
def test_bad_typed_values_are_one_line_with_status_2(cf, tmp_path, sets, needle):
    system = _system_file(cf, tmp_path / "sys.toml")
    args = [a for s in sets for a in ("--set", s)]
    r = robocosim(
        "run", "--system", str(system), "--step", "0.125", *args, "--output", str(tmp_path / "o")
    )
    assert r.returncode == 2 and needle in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_extrapolation_and_error_signals_are_for_real_variables(cf):
    s = counter_to_pass(cf)
    s.connections = [Connection("c.count", "p.int_in", extrapolation=1)]
    with pytest.raises(
        InputError,
        match="extrapolation applies to Real variables only "
        r"\('p.int_in' is Integer\)",
    ):
        cosimulate(s, "0.125")
    # the run's default extrapolates Real connections only: no error, no warning, hold here
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = cosimulate(counter_to_pass(cf), "0.125", extrapolation=1)
    assert r.metadata["extrapolation"] == {"p.int_in": 0}
    flags = System([Instance("c", cf["counter_flags"], {"period": 0.125})], stop_time=1.0)
    with pytest.raises(InputError, match="error signal 'c.count': 'c.count' is Integer"):
        cosimulate_adaptive(flags, error_signals=["c.count"])
    with pytest.raises(InputError, match="error signal 'c.\\*': 'c.count' is Integer"):
        cosimulate_adaptive(flags, error_signals=["c.*"])


def test_an_adaptive_run_records_every_type(cf, tmp_path):
    """Leaky (Real, rollback) in a loop through the pass-through, which saves its state too: the
    error control uses the Real connections, the other types are recorded in their dtypes."""
    from c_fmus import leaky_fmu

    values = {k: v for k, v in VALUES.items() if k != "real_in"}
    s = System(
        [Instance("l", leaky_fmu(tmp_path)), Instance("p", cf["passthrough"], values)],
        [Connection("l.y", "p.real_in"), Connection("p.real_out", "l.u")],
        stop_time=1.0,
    )
    r = cosimulate_adaptive(s, rtol=1e-4, atol=1e-6, min_step="1/1024", max_step="0.25")
    sig, a = r.signals, r.metadata["adaptive"]
    assert a["error_signals"] == ["l.y", "p.real_out"] and a["rollbacks"] > 0
    t = sig["time"]
    assert len(t) == 2 * a["accepted"] + 1 and t[-1] == 1.0
    # y' = y with the input held: y_{n+1} = (1 + h_n) y_n on the accepted points, exactly
    np.testing.assert_allclose(
        sig["l.y"], np.cumprod(np.concatenate([[1.0], 1.0 + np.diff(t)])), rtol=1e-13
    )
    np.testing.assert_array_equal(sig["p.real_out"], sig["l.y"])
    for t_ in ("int", "enum", "bool", "string"):
        assert list(sig[f"p.{t_}_out"]) == [VALUES[f"{t_}_in"]] * len(t), t_
    assert sig["p.int_out"].dtype == np.int32 and sig["p.bool_out"].dtype == np.bool_
    assert sig["p.string_out"].dtype.kind == "U"


# ---------------------------------------------------------------------- failures
def test_a_failure_before_the_first_row_is_named_without_a_traceback(cf, tmp_path):
    s = System([Instance("r", cf["resource"], {"file": "missing.txt"})], stop_time=1.0)
    with pytest.raises(CoSimError) as exc:
        cosimulate(s, "0.125")
    assert str(exc.value).startswith(
        "instance 'r': fmi2ExitInitializationMode at t = 0.0 s "
        "returned fmi2Error: [Error] cannot open resource file "
        "'missing.txt'"
    )
    assert len(exc.value.result.signals) == 0
    sysfile = tmp_path / "r.toml"
    sysfile.write_text(f'[[instances]]\nname = "r"\nfmu = "{cf["resource"]}"\n')
    out = tmp_path / "o"
    r = robocosim(
        "run",
        "--system",
        str(sysfile),
        "--step",
        "0.125",
        "--set",
        "r.file=missing.txt",
        "--output",
        str(out),
    )
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert (
        "robocosim: run failed: instance 'r': fmi2ExitInitializationMode at t = 0.0 s" in r.stderr
    )
    assert "no rows were kept" in r.stderr
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["rows"] == 0 and "cannot open resource file" in meta["error"]
    # the resource file given by name is read
    r = robocosim(
        "run",
        "--system",
        str(sysfile),
        "--step",
        "0.125",
        "--set",
        "r.file=data.txt",
        "--output",
        str(out),
    )
    assert r.returncode == 0, r.stderr


def test_inspect_says_what_the_default_experiment_lacks(cf):
    r = robocosim("inspect", str(cf["counter"]))
    assert r.returncode == 0, r.stderr
    assert "default experiment 0 .. 10 s, no step size" in r.stdout and "None" not in r.stdout
    assert any(
        line.split()[:4] == ["count", "output", "1", "Integer"] for line in r.stdout.splitlines()
    )


# ---------------------------------------------------------------------- study
def test_a_study_over_the_counter_system_runs(cf, tmp_path):
    import io

    from orchestration.study import StudyConfig, prepare, run_study

    system = _system_file(cf, tmp_path / "sys.toml")
    cfg = StudyConfig()
    cfg.update(
        {
            "system": str(system),
            "output": str(tmp_path / "s"),
            "workers": 1,
            "schemes": "gauss-seidel,jacobi",
            "extrapolation": "0",
            "steps": "1/8,1/4,1/2",
        }
    )
    res = run_study(prepare(cfg), stream=io.StringIO(), report=True)
    assert len(res.rows) == 6
    assert all(r["status"] == "stable" for r in res.rows), [r["reason"] for r in res.rows]
    # the only connection is Integer: no Real coupling metric, the run is still carried
    assert all(r["coupling_defects"] == {} for r in res.rows)
    assert all(r["do_step_calls"] > 0 for r in res.rows)
