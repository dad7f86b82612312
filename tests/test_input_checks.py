"""Fault injection (issue 20, "wrong answers without a word"): inputs that ran on to a wrong
answer are refused in one line (exit status 2) or honoured, and a study's sweep, cache, workers
and validation hold what they announce.

Every test here failed on the code before the fix it covers.
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import pytest
from cli_helpers import one_line_exit_2
from script_fmus import build_test_fmus, rewrite_archive
from system_files import loop_toml

from orchestration.cli.common import parse_rates
from orchestration.cli.main import main
from orchestration.cosim.adaptive import cosimulate_adaptive
from orchestration.cosim.master import cosimulate
from orchestration.errors import InputError, UsageError
from orchestration.study import StudyConfig, executors, prepare, run_study, runner
from orchestration.study.config import MAX_RUNS, parse_step_range
from orchestration.system import model
from orchestration.system.files import load_system
from orchestration.system.model import Instance, System
from orchestration.system.ssp import export_ssp, load_ssp


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    """A folder with the test FMUs and the loop system ``loop.toml`` (FMU paths relative)."""
    d = tmp_path_factory.mktemp("input_checks")
    fmus = build_test_fmus(d)
    return loop_toml(d / "loop.toml", fmus["integrator"].name, fmus["gain"].name)


# ---------------------------------------------------------------------- the coupling order, rates
@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_an_instance_twice_in_the_order_is_refused(loop, tmp_path, capsys, scheme):
    """`--order controller,plant,plant` was accepted and the duplicate stepped twice per step."""
    out = tmp_path / "o"
    line = one_line_exit_2(
        capsys,
        *("run", "--system", str(loop), "--scheme", scheme, "--order", "gain,integ,integ"),
        *("--output", str(out), "--no-figures"),
    )
    assert "instance 'integ' is twice in the coupling order gain,integ,integ" in line
    assert not out.exists()
    system = load_system(loop)
    with pytest.raises(InputError, match="'integ' is twice in the coupling order"):
        cosimulate(system, "1/10", scheme, order=["gain", "integ", "integ"])
    with pytest.raises(InputError, match="'gain' is twice in the coupling order"):
        cosimulate_adaptive(system, scheme=scheme, order=["gain", "gain"])
    with pytest.raises(InputError, match="unknown instance 'plant' in the coupling order"):
        cosimulate(system, "1/10", scheme, order=["plant"])


def test_a_rate_given_twice_is_refused(loop, tmp_path, capsys):
    """`--rate gain=2 --rate gain=5` took the last one without a word."""
    with pytest.raises(UsageError, match=r"--rate: instance 'gain' is given twice"):
        parse_rates(["gain=2", "gain=5"])
    line = one_line_exit_2(
        capsys,
        *("run", "--system", str(loop), "--rate", "gain=2", "--rate", "gain=5"),
        *("--output", str(tmp_path / "o"), "--no-figures"),
    )
    assert line.endswith("--rate: instance 'gain' is given twice (gain=2 and gain=5)")


# ---------------------------------------------------------------------- SSP start time
def _ssp_with(src: Path, dest: Path, change) -> Path:
    """A copy of the SSP ``src`` whose SystemStructure.ssd text is passed through ``change``."""

    def edit(entries: dict[str, bytes]) -> None:
        entries["SystemStructure.ssd"] = change(entries["SystemStructure.ssd"].decode()).encode()

    return rewrite_archive(src, dest, edit)


def test_an_ssp_start_time_is_honoured(loop, tmp_path):
    """An SSP with startTime="5" ran from 0."""
    ssp = export_ssp(load_system(loop), tmp_path / "loop.ssp")
    moved = _ssp_with(
        ssp,
        tmp_path / "late.ssp",
        lambda t: t.replace('startTime="0.0"', 'startTime="5"').replace(
            'stopTime="1.0"', 'stopTime="6"'
        ),
    )
    system = load_ssp(moved)
    assert (system.start_time, system.stop_time) == (5.0, 6.0)
    res = cosimulate(system, "1/10")
    t = res.signals["time"]
    assert (t[0], t[-1], len(t)) == (5.0, 6.0, 11)
    assert res.metadata["start_time_s"] == 5.0
    assert list(t) == [(50 + k) / 10 for k in range(11)]  # exact points, not accumulated
    cfg = StudyConfig()  # a study of it runs from 5 s too
    cfg.update({"system": str(moved), "output": str(tmp_path / "s"), "step_range": "0.1:1:3"})
    assert (cfg.validate().start_time, cfg.stop_time, cfg.resolved_steps[-1]) == (5.0, 6.0, 1)
    again = export_ssp(system, tmp_path / "again.ssp")  # the start time is exported
    assert load_ssp(again).start_time == 5.0
    bad = _ssp_with(
        ssp, tmp_path / "bad.ssp", lambda t: t.replace('startTime="0.0"', 'startTime="INF"')
    )
    with pytest.raises(InputError, match="startTime 'INF' is not a finite number"):
        load_ssp(bad)


# ---------------------------------------------------------------------- instance names
@pytest.mark.parametrize(
    "name, needle",
    [
        ("", "instance #2 has an empty name ''"),
        ("  ", "instance #2 has an empty name '  '"),
        ("a.b", "instance name 'a.b' must not contain '.'"),
        ("integ", "duplicate instance name 'integ'"),
    ],
)
def test_empty_dotted_or_duplicate_instance_names_are_refused(loop, tmp_path, name, needle):
    """An empty instance name was accepted (columns `.x_D`)."""
    text = loop.read_text().replace('name = "gain"', f'name = "{name}"')
    (tmp_path / "s.toml").write_text(text)
    for f in (loop.parent / "TestIntegrator.fmu", loop.parent / "TestGain.fmu"):
        shutil.copy(f, tmp_path)
    with pytest.raises(InputError, match=needle) as exc:
        load_system(tmp_path / "s.toml")
    assert "s.toml" in str(exc.value)
    system = System([Instance("integ", tmp_path / "TestIntegrator.fmu"), Instance(name, "x.fmu")])
    with pytest.raises(InputError, match=needle):
        system.resolve()


def test_an_empty_component_name_in_an_ssp_is_refused(loop, tmp_path):
    ssp = export_ssp(load_system(loop), tmp_path / "loop.ssp")
    blank = _ssp_with(
        ssp,
        tmp_path / "blank.ssp",
        lambda t: t.replace('name="gain"', 'name=" "').replace('Element="gain"', 'Element=" "'),
    )
    with pytest.raises(InputError, match="blank.ssp.*empty name"):
        load_ssp(blank)


# ---------------------------------------------------------------------- study: sweep and cache
def _study_args(loop, out, *more) -> list[str]:
    return ["study", "--system", str(loop), "--output", str(out), "--no-report", *more]


def test_duplicate_sweep_values_are_merged_by_value(loop, tmp_path, capsys):
    """`--schemes jacobi,jacobi --param w=0,0,0.0` announced 12 runs and wrote 2 rows."""
    out = tmp_path / "s"
    code = main(
        _study_args(loop, out, "--steps", "1/10,1/20", "--schemes", "jacobi,jacobi")
        + ["--extrapolation", "0,0", "--param", "gain.k=-1,-1,-1.0", "--workers", "1"]
    )
    text = capsys.readouterr().out
    assert code == 0
    assert text.startswith("study: 2 runs (2 steps x 1 schemes x 1 extrapolation orders x 1 ")
    rows = (out / "runs.csv").read_text().strip().splitlines()
    assert len(rows) - 1 == 2  # the header and the announced runs
    cfg = StudyConfig()
    cfg.update({"params": {"a.x": [0, 0.0, 1, 1.0, True, "0"]}, "steps": ["1/10", 0.1, "0.1"]})
    assert cfg.params == {"a.x": [0, 1, True, "0"]}
    assert sorted(set(cfg.steps)) == [pytest.approx(0.1)]
    with pytest.raises(UsageError, match="parameter 'a.x' is swept twice"):
        cfg.update({"params": ["a.x=1", "a.x=2"]})


def _diffs(rows: list[dict]) -> dict:
    """Run id -> its difference from the reference (None for the reference itself: NaN)."""
    return {
        r["run_id"]: r["ref_max_output_diff"]
        if r["ref_max_output_diff"] == r["ref_max_output_diff"]
        else None
        for r in rows
    }


def _edit_row(entry: Path, key: str) -> float:
    data = json.loads(entry.read_text())
    data["result"]["row"][key] /= 1000
    entry.write_text(json.dumps(data, indent=1))
    return data["result"]["row"][key]


def test_an_edited_cache_row_is_run_again_with_a_note(loop, tmp_path):
    """A cache row edited by hand (a value divided by 1000) was used silently."""
    cfg = StudyConfig()
    cfg.update(
        {"system": str(loop), "output": str(tmp_path / "s"), "workers": 1}
        | {"steps": "1/10,1/20,1/40", "schemes": "jacobi", "extrapolation": "0"}
    )
    cfg = prepare(cfg)
    first = run_study(cfg, stream=io.StringIO(), report=False)
    want = _diffs(first.rows)
    coarse = max(first.rows, key=lambda r: r["step"])  # compared with the reference
    entry = tmp_path / "s" / "cache" / f"{coarse['run_id']}.json"
    _edit_row(entry, "ref_max_output_diff")
    notes = io.StringIO()
    again = run_study(cfg, stream=notes, report=False)
    lines = [x for x in notes.getvalue().splitlines() if "checksum" in x]
    assert len(lines) == 1, notes.getvalue()
    assert f"{coarse['run_id']}.* (jacobi, k = 0, H = 1/10 s) is damaged or edited" in lines[0]
    assert lines[0].endswith("running it again")
    assert again.cached == 2
    assert _diffs(again.rows) == want
    # entries of the format before (no checksum): run again after one note for them all
    for f in (tmp_path / "s" / "cache").glob("*.json"):
        data = json.loads(f.read_text())
        f.write_text(json.dumps({k: data[k] for k in ("result", "task", "npz")}))
    notes = io.StringIO()
    third = run_study(cfg, stream=notes, report=False)
    old = [x for x in notes.getvalue().splitlines() if "earlier robocosim" in x]
    assert len(old) == 1 and old[0].endswith("running them again"), notes.getvalue()
    assert third.cached == 0
    assert _diffs(third.rows) == want
    assert run_study(cfg, stream=io.StringIO(), report=False).cached == 3
    # entries of format 2 (whole, with their checksum; rows of another layout): run again after
    # one note, never read as rows of this format
    from orchestration.study.cache import _checksum

    for f in (tmp_path / "s" / "cache").glob("*.json"):
        body = {k: v for k, v in json.loads(f.read_text()).items() if k != "checksum"}
        body["format"] = 2
        body["result"]["row"]["max_force_error"] = None  # the layout before
        f.write_text(json.dumps(dict(body, checksum=_checksum(body))))
    notes = io.StringIO()
    fourth = run_study(cfg, stream=notes, report=False)
    old = [x for x in notes.getvalue().splitlines() if "earlier robocosim" in x]
    assert len(old) == 1 and "(format 2; this one writes format 3)" in old[0], notes.getvalue()
    assert fourth.cached == 0 and _diffs(fourth.rows) == want
    assert all("max_force_error" not in r for r in fourth.rows)


# ---------------------------------------------------------------------- study file types
@pytest.mark.parametrize(
    "line, needle",
    [
        ("schemes = 5", "schemes 5 must be scheme names"),
        ("params = 5", "params 5 must be a table"),
        ("output = 5", "output 5 must be a path"),
        ("steps = [{a=1}]", "--steps: {'a': 1} is not a step"),
        ('stability = {rel_tol="x"}', "stability.rel_tol 'x' must be finite and > 0"),
        ('metrics.force = "integ.y"', "metrics.force 'integ.y' must be a list of"),
        ('params = {"gain.k" = [[1]]}', "parameter 'gain.k': value [1] must be a number"),
        ('verdict.growth = "integ.y"', "verdict.growth 'integ.y' is not of the right type"),
        ("workers = 2.5", "--workers 2.5 must be an integer >= 1"),
    ],
)
def test_study_file_values_of_the_wrong_type_are_one_line(loop, tmp_path, capsys, line, needle):
    """These keys gave tracebacks (exit 1)."""
    f = tmp_path / "study.toml"
    f.write_text(f'system = "{loop}"\noutput = "{tmp_path / "o"}"\n{line}\n')
    if line.startswith("output"):
        f.write_text(f'system = "{loop}"\n{line}\n')
    got = one_line_exit_2(capsys, "study", "--config", str(f))
    assert needle in got
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------- study size and speed
def test_workers_are_capped_at_the_number_of_runs(loop, tmp_path, capsys, monkeypatch):
    """`study --workers 60` for one run started 60 interpreters."""
    started = []

    class Counted(executors.WorkerProcess):
        def __init__(self, *a, **kw):
            started.append(self)
            super().__init__(*a, **kw)

    monkeypatch.setattr(executors, "WorkerProcess", Counted)
    args = ["--steps", "1/10", "--schemes", "jacobi", "--extrapolation", "0", "--workers", "60"]
    assert main(_study_args(loop, tmp_path / "s", *args)) == 0
    assert "on 1 local worker process(es)" in capsys.readouterr().out.splitlines()[0]
    assert len(started) == 1


def test_a_sweep_too_large_is_refused_before_it_is_expanded(loop, tmp_path):
    """`step_range` with 10^9 points was a MemoryError; a product of parameter values too."""
    with pytest.raises(UsageError, match="N = 1000000000 steps, more than the 10000"):
        parse_step_range("1e-4:1e-2:1000000000")
    with pytest.raises(UsageError, match="N = 20000 steps"):
        parse_step_range([1e-4, 1e-2, 20000])
    cfg = StudyConfig()
    values = ",".join(str(-1 - k / 1000) for k in range(1000))
    cfg.update(
        {"system": str(loop), "output": str(tmp_path / "s"), "steps": "1/10"}
        | {"params": [f"gain.k={values}", f"integ.y0={values}"]}
    )
    with pytest.raises(UsageError, match=f"sweeps 4000000 runs .*more than the {MAX_RUNS}"):
        cfg.validate()


def test_a_study_validates_each_parameter_value_once(loop, tmp_path, capsys, monkeypatch):
    """Validation resolved the whole system for every parameter set (11.5 ms each): 10^4 sets
    sat silent for two minutes before the first line. Now each distinct value is checked once and
    the model descriptions are read once per instance."""
    reads = []
    read = model._read_instance

    def counted(*args, **kw):
        reads.append(args[0].name)
        return read(*args, **kw)

    monkeypatch.setattr(model, "_read_instance", counted)

    def stop(cfg, **kw):
        raise SystemExit(0)  # the announced line is out: no run is needed

    monkeypatch.setattr(runner, "run_study", stop)
    values = ",".join(str(-1 - k / 10**4) for k in range(10**4))
    argv = ["--steps", "1/10", "--schemes", "jacobi", "--extrapolation", "0"]
    with pytest.raises(SystemExit):
        main(_study_args(loop, tmp_path / "s", *argv, "--param", f"gain.k={values}"))
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("study: 10000 runs (1 steps x 1 schemes x 1 extrapolation orders")
    assert sorted(reads) == ["gain", "integ"]  # each instance's FMU read once


# ---------------------------------------------------------------------- one line, no work done
@pytest.mark.parametrize(
    "argv, prefix",
    [
        (["run", "--stop-time", "-1"], "robocosim run: error: --stop-time"),  # raised by us
        (["run", "--scheme", "euler"], "robocosim run: error: argument --scheme"),  # argparse
        (["reference", "--output-interval", "0"], "robocosim reference: error: --output-int"),
        (["nope"], "robocosim: error: argument COMMAND: invalid choice"),
    ],
)
def test_one_error_prefix_the_command_s(tmp_path, capsys, argv, prefix):
    try:
        status = main([*argv, "--output", str(tmp_path / "o")])
    except SystemExit as ended:
        status = ended.code
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and err[0].startswith(prefix), err


def test_a_step_that_does_not_fit_is_one_line_before_the_announcement(built_fmus, tmp_path, capsys):
    fmu_dir = next(iter(built_fmus.values())).parent
    argv = ["run", "--step", "0.0003", "--stop-time", "0.01", "--fmu-dir", str(fmu_dir)]
    assert main([*argv, "--output", str(tmp_path / "o")]) == 2
    out, err = capsys.readouterr()
    assert "co-simulation:" not in out, out
    assert len(err.strip().splitlines()) == 1, err
    assert "step 0.0003 s does not fit the interval" in err, err
    assert not (tmp_path / "o").exists()


def test_a_bad_adaptive_step_is_one_line_before_the_announcement(built_fmus, tmp_path, capsys):
    fmu_dir = next(iter(built_fmus.values())).parent
    argv = ["adaptive", "--stop-time", "0.01", "--min-step", "0.02", "--fmu-dir", str(fmu_dir)]
    assert main([*argv, "--output", str(tmp_path / "o")]) == 2
    out, err = capsys.readouterr()
    assert "co-simulation:" not in out and len(err.strip().splitlines()) == 1, (out, err)
    assert err.startswith("robocosim adaptive: error:") and not (tmp_path / "o").exists()
