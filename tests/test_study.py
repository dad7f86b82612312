"""The study engine (issue 6): configuration and bad input, worker processes (crash isolation,
cache and resume, identical results), Dask on loopback, coupling metrics on analytical FMUs with
known answers, and the CLI end to end on the paper system.

The analytical system is y' = u (TestIntegrator, exact for polynomial inputs) closed through
u = k y (TestGain): Gauss-Seidel with hold is explicit Euler, y_{n+1} = (1 + k H) y_n.
"""

from __future__ import annotations

import io
import json
import math
import tempfile
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import robocosim
from script_fmus import build_test_fmus
from system_files import loop_toml

from orchestration.cosim.master import cosimulate
from orchestration.fmi.build import build_script_fmu
from orchestration.study import StudyConfig, load_config, prepare, run_study
from orchestration.study.config import geometric_steps
from orchestration.study.metrics import bond_energy, coupling_defects, received_values
from orchestration.study.runner import StudyProgress
from orchestration.system.files import load_system

HERE = Path(__file__).resolve().parent

# a test FMU that segfaults (a real SIGSEGV in the host process) when asked to step by more than
# crash_above seconds; otherwise the integrator y' = u
CRASHER = """
import ctypes

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class StudyCrasher(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.crash_above = 1.0
        self.u = 0.0
        self.y = 1.0
        self.register_variable(Real("crash_above", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if step_size > self.crash_above:
            ctypes.string_at(0)          # segmentation fault
        self.y += step_size * self.u
        return True
"""

# fields that legitimately differ between two executions of the same configuration
TIMING = {"wall_time_s", "real_time_factor"}


@pytest.fixture(scope="module")
def loop_files(tmp_path_factory):
    """System files: the integrator-gain loop, and the crasher-gain loop."""
    d = tmp_path_factory.mktemp("study_fmus")
    fmus = build_test_fmus(d)
    integ, gain = fmus["integrator"], fmus["gain"]
    script = d / "StudyCrasher.py"
    script.write_text(CRASHER)
    crasher = build_script_fmu(script, dest_dir=d)
    # FMU file names relative to the system file
    return {
        "loop": loop_toml(d / "loop.toml", integ.name, gain.name),
        "crash": loop_toml(d / "crash.toml", crasher.name, gain.name, integ_parameters=""),
    }


def _cfg(system: Path, out: Path, **kw) -> StudyConfig:
    cfg = StudyConfig()
    cfg.update(
        dict(
            {
                "system": str(system),
                "output": str(out),
                "workers": 2,
                "schemes": "gauss-seidel",
                "extrapolation": "0",
            },
            **kw,
        )
    )
    return prepare(cfg)


def _quiet() -> io.StringIO:
    return io.StringIO()


def _by_key(rows):
    return {
        (r["scheme"], r["extrapolation"], r["step_exact"], json.dumps(r["params"])): r for r in rows
    }


def _same(a: dict, b: dict, skip=()) -> bool:
    for k in set(a) | set(b):
        if k in TIMING or k in skip:
            continue
        x, y = a.get(k), b.get(k)
        if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
            continue
        if x != y:
            return False
    return True


# ---------------------------------------------------------------------- configuration
def test_geometric_steps_fit_the_stop_time_exactly():
    steps = geometric_steps(0.0, 80.0, 1e-4, 5e-2, 10)
    assert len(steps) == 10
    assert steps == sorted(steps)
    assert steps[0] == Fraction(1, 10000) and float(steps[-1]) == pytest.approx(5e-2, rel=0.01)
    for h in steps:
        assert (Fraction(80) / h).denominator == 1, h
    ratios = [float(b / a) for a, b in zip(steps, steps[1:])]
    assert all(1.9 < r < 2.1 for r in ratios), ratios
    # an awkward interval: every step still divides it
    for h in geometric_steps(0.0, 0.7, 0.01, 0.3, 6):
        assert (Fraction("0.7") / h).denominator == 1


def test_config_file_flags_and_the_written_config_round_trip(loop_files, tmp_path):
    f = tmp_path / "study.toml"
    f.write_text(f'''system = "{loop_files["loop"]}"
steps = ["1/10", "1/20"]
schemes = ["jacobi"]
extrapolation = [0, 1]
stop_time = 1.0
[params]
"gain.k" = [-1.0, -2.0]
[verdict]
growth = ["integ.y"]
''')
    cfg = load_config(f)
    cfg.update({"schemes": "gauss-seidel,jacobi", "output": str(tmp_path / "o")})  # a flag wins
    prepare(cfg)
    assert cfg.schemes == ["gauss-seidel", "jacobi"]
    assert cfg.resolved_steps == [Fraction(1, 20), Fraction(1, 10)]
    assert cfg.param_sets() == [{"gain.k": -1.0}, {"gain.k": -2.0}]
    assert cfg.reference == "finest" and cfg.metrics.kind == "generic"
    assert cfg.verdict.growth == ["integ.y"]
    d = cfg.to_dict()
    again = tmp_path / "o" / "config.json"  # where the study writes it: paths relative to it
    again.parent.mkdir()
    again.write_text(json.dumps(d))
    cfg2 = prepare(load_config(again))
    assert cfg2.to_dict() == d


@pytest.mark.parametrize(
    "args, message",
    [
        (["--step-range", "1e-2:1e-3:4"], "inverted"),
        (["--step-range", "1e-3:1e-2:0"], "empty"),
        (["--step-range", "1e-3:1e-2"], "LO:HI:N"),
        (["--steps", "0.3"], "does not fit"),
        (["--steps", ""], "empty"),
        (["--param", "gain.nope=1,2"], "unknown variable 'gain.nope'"),
        (["--param", "gain.k=abc"], "not a number"),
        (["--schemes", "jacobi,newton"], "unknown coupling scheme"),
        (["--extrapolation", "3"], "0, 1 or 2"),
        (["--reference", "monolithic"], "paper system"),
        (["--stop-time", "-1"], "--stop-time"),
    ],
)
def test_bad_input_is_one_line_with_status_2(loop_files, tmp_path, args, message):
    r = robocosim(
        "study", "--system", str(loop_files["loop"]), "--output", str(tmp_path / "o"), *args
    )
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("robocosim study: error:"), r.stderr
    assert message in lines[0], lines[0]
    assert not (tmp_path / "o" / "runs.csv").exists()  # nothing ran


def test_unknown_paper_parameter_is_refused_before_running(built_fmus, tmp_path):
    fmu_dir = next(iter(built_fmus.values())).parent
    r = robocosim(
        "study",
        "--fmu-dir",
        str(fmu_dir),
        "--output",
        str(tmp_path / "o"),
        "--param",
        "controller.w_nope=0,1",
        "--stop-time",
        "0.2",
        "--steps",
        "0.01",
    )
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "w_nope" in r.stderr


def test_a_reference_that_never_finishes_leaves_failed_rows(loop_files, tmp_path):
    # every step crashes: the finest, then the next one tried as the reference, is a failed row
    r = robocosim(
        "study",
        "--system",
        str(loop_files["crash"]),
        "--output",
        str(tmp_path / "o"),
        "--steps",
        "1/10,1/20",
        "--param",
        "integ.crash_above=0.01",
        "--schemes",
        "gauss-seidel",
        "--extrapolation",
        "0",
    )
    assert r.returncode == 0, (r.stdout, r.stderr)
    notes = [line for line in r.stderr.splitlines() if "reference run" in line]
    assert len(notes) == 2 and all("SIGSEGV" in line for line in notes), r.stderr
    assert "no step finished" in notes[1]
    rows = json.loads((tmp_path / "o" / "runs.json").read_text())
    assert sorted(r["step_exact"] for r in rows) == ["1/10", "1/20"]
    assert all(r["status"] == "failed" and "SIGSEGV" in r["reason"] for r in rows)


# ---------------------------------------------------------------------- progress
def test_progress_counts_and_eta_without_a_terminal():
    now = [0.0]
    out = io.StringIO()
    p = StudyProgress(10, out, clock=lambda: now[0])
    assert not p.enabled and p.eta() is None
    p.update("stable", cached=True)
    assert p.eta() is None  # a cached run says nothing about the cost
    now[0] = 4.0
    p.update("stable")
    p.update("diverged")
    p.update("failed")
    assert p.eta() == pytest.approx(4.0 / 3 * 6)
    assert "4/10 runs, 1 failed, 1 diverged, 1 cached" in p.text(), p.text()
    assert "4s elapsed, 8s left" in p.text(), p.text()
    assert out.getvalue() == ""  # not a TTY: nothing drawn

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    tty = Terminal()
    p = StudyProgress(2, tty, clock=lambda: 0.0)
    p.update("stable")
    p.update("failed")
    drawn = tty.getvalue()
    assert drawn.startswith("\r") and drawn.endswith(
        "2/2 runs, 1 failed, 0 diverged, 0 cached, 0s elapsed, 0s left"
    ), drawn
    p.close()
    assert tty.getvalue().endswith("\n")  # the line ends with the study
    asked = io.StringIO()  # not a terminal, but asked for
    p = StudyProgress(1, asked, show=True)
    p.update("diverged")
    p.close()
    assert "1/1 runs, 0 failed, 1 diverged" in asked.getvalue()
    assert StudyProgress(1, Terminal(), show=False).enabled is False


# ---------------------------------------------------------------------- metrics, exact
def test_received_values_reproduce_polynomials_exactly():
    n = np.arange(12, dtype=float)
    lin, quad = 3.0 - 0.5 * n, 1.0 + 0.25 * n - 0.125 * n**2
    u_end, u_mean = received_values(lin, 1, ahead=False)
    np.testing.assert_allclose(u_end[1:], lin[2:], rtol=0, atol=1e-12)  # linear: exact
    assert u_end[0] == lin[0]  # no history: hold
    np.testing.assert_allclose(u_mean[1:], (lin[1:-1] + lin[2:]) / 2, atol=1e-12)
    u_end, _ = received_values(quad, 2, ahead=False)
    np.testing.assert_allclose(u_end[2:], quad[3:], atol=1e-12)  # quadratic: exact
    u_end, _ = received_values(lin, 0, ahead=True)  # GS, source first
    np.testing.assert_array_equal(u_end, lin[1:])


def test_coupling_defect_and_energy_on_the_euler_loop(loop_files):
    system = load_system(loop_files["loop"])
    system.set("gain.k", -2.0)
    resolved = system.resolve()
    r = cosimulate(resolved, "1/20", "gauss-seidel", 1.0)
    d = coupling_defects(r.signals, r.metadata, resolved.connections)
    g = r.signals["gain.y"]
    assert d["integ.y -> gain.u"] == 0.0  # the gain got the integrator's new value
    assert d["gain.y -> integ.u"] == pytest.approx(np.max(np.abs(np.diff(g))), rel=1e-15)
    # energy with effort integ.u (= gain.y held) over the displacement integ.y
    y = r.signals["integ.y"]
    e_r, e_s = bond_energy(
        r.signals,
        r.metadata,
        resolved.connections,
        [{"effort": "integ.u", "flow": "gain.y", "displacement": "integ.y"}],
    )
    assert e_r == pytest.approx(np.sum(g[:-1] * np.diff(y)), rel=1e-14)
    assert e_s == pytest.approx(np.sum((g[:-1] + g[1:]) / 2 * np.diff(y)), rel=1e-14)
    # a constant loop (k = 0): no defect at all
    system.set("gain.k", 0.0)
    resolved = system.resolve()
    r = cosimulate(resolved, "1/20", "jacobi", 1.0)
    assert set(coupling_defects(r.signals, r.metadata, resolved.connections).values()) == {0.0}


def test_observed_orders_and_defect_order_in_a_study(loop_files, tmp_path):
    cfg = _cfg(
        loop_files["loop"], tmp_path / "s", steps="1/640,1/80,1/40,1/20", extrapolation="0,1"
    )
    res = run_study(cfg, stream=_quiet(), report=False)
    rows = {(r["extrapolation"], r["step_exact"]): r for r in res.rows}
    assert len(res.rows) == 8 and all(r["status"] == "stable" for r in res.rows)
    # Gauss-Seidel: first order with hold, second with linear extrapolation (rate ports)
    assert 0.9 < rows[(0, "1/20")]["observed_order"] < 1.15
    assert 1.8 < rows[(1, "1/20")]["observed_order"] < 2.3
    assert math.isnan(rows[(0, "1/640")]["observed_order"])
    # the reference (finest) itself has no difference from itself
    assert math.isnan(rows[(0, "1/640")]["ref_max_output_diff"])
    # connection defect |g_n - g_{n+1}| = O(H) with hold; linear extrapolation is smaller but
    # its largest defect is the first step's, made without history (a hold): also O(H)
    for k in (0, 1):
        ratio = rows[(k, "1/20")]["coupling_defect_max"] / rows[(k, "1/40")]["coupling_defect_max"]
        assert abs(math.log2(ratio) - 1.0) < 0.15, (k, ratio)
    assert rows[(1, "1/20")]["coupling_defect_max"] <= rows[(0, "1/20")]["coupling_defect_max"]
    assert all("max_force_error" not in r for r in res.rows)  # not the paper system
    assert all(r["do_step_calls"] == 2 * Fraction(r["step_exact"]) ** -1 for r in res.rows)


# ---------------------------------------------------------------------- execution
def test_a_segfaulting_run_is_failed_and_the_others_finish(loop_files, tmp_path):
    cfg = _cfg(
        loop_files["crash"],
        tmp_path / "s",
        steps="1/40,1/20,1/10,1/5",
        params=["integ.crash_above=0.07"],
    )
    res = run_study(cfg, stream=_quiet(), report=False)
    by_step = {r["step_exact"]: r for r in res.rows}
    assert len(by_step) == 4
    for h in ("1/10", "1/5"):
        assert by_step[h]["status"] == "failed"
        assert "SIGSEGV" in by_step[h]["reason"], by_step[h]["reason"]
    for h in ("1/40", "1/20"):
        assert by_step[h]["status"] == "stable", by_step[h]["reason"]
    csv_text = (tmp_path / "s" / "runs.csv").read_text()
    assert csv_text.count("SIGSEGV") == 2 and "param.integ.crash_above" in csv_text
    # the crashed workers' FMU unzip folders went with their temporary folders
    tmp = Path(tempfile.gettempdir())
    assert not [
        p.name for p in tmp.iterdir() if p.name.startswith(("robocosim_fmu_", "robocosim-worker-"))
    ]
    # the crash is a property of the configuration: cached, not run again
    again = run_study(cfg, stream=_quiet(), report=False)
    assert again.cached == 4
    assert all(_same(a, b) for a, b in zip(res.rows, again.rows))


def test_cache_resume_and_identical_results(loop_files, tmp_path):
    kw = dict(steps="1/80,1/40,1/20,1/10", schemes="jacobi,gauss-seidel", params=["gain.k=-1,-3"])
    cfg = _cfg(loop_files["loop"], tmp_path / "a", **kw)
    # "interrupted": the references and 3 of the 12 other runs
    part = run_study(cfg, stream=_quiet(), report=False, limit=3)
    assert len(part.rows) == 4 + 3
    full = run_study(cfg, stream=_quiet(), report=False)
    assert full.cached == len(part.rows) and len(full.rows) == 16
    cached = {r["run_id"]: r for r in part.rows}
    for r in full.rows:
        if r["run_id"] in cached:  # exactly what was stored (the orders need all steps)
            assert _same(r, cached[r["run_id"]], skip={"observed_order"}), r
            assert r["wall_time_s"] == cached[r["run_id"]]["wall_time_s"]
    # the same configuration from scratch in another folder: identical results
    fresh = run_study(_cfg(loop_files["loop"], tmp_path / "b", **kw), stream=_quiet(), report=False)
    assert fresh.cached == 0
    a, b = _by_key(full.rows), _by_key(fresh.rows)
    assert a.keys() == b.keys()
    assert all(_same(a[k], b[k]) for k in a)
    assert len({r["run_id"] for r in full.rows}) == 16
    # another FMU content makes other run ids (the cache key covers the FMU bytes)
    study = json.loads((tmp_path / "a" / "study.json").read_text())
    assert len(study["fmus"]) == 2 and all(len(s) == 64 for s in study["fmus"].values())


def test_stability_limit_of_the_euler_loop(loop_files, tmp_path):
    # y_{n+1} = (1 - 50 H) y_n: stable (bounded, not growing) iff H <= 2/50 = 1/25 s
    cfg = _cfg(
        loop_files["loop"],
        tmp_path / "s",
        steps="1/100,1/50",
        stability=True,
        params=["gain.k=-50"],
        verdict={"growth": ["integ.y"]},
    )
    cfg.stability_lo, cfg.stability_hi = 0.005, 0.1
    res = run_study(cfg, stream=_quiet(), report=False)
    (limit,) = res.limits
    assert limit.largest_stable == Fraction(1, 25), limit
    assert limit.smallest_unstable == Fraction(1, 24), limit
    study = json.loads((tmp_path / "s" / "study.json").read_text())
    assert study["stability_limits"][0]["largest_stable"] == "1/25"


@pytest.mark.slow
def test_dask_cluster_on_loopback_gives_the_local_results(loop_files, tmp_path):
    distributed = pytest.importorskip("distributed")
    kw = dict(steps="1/40,1/20,1/10", schemes="jacobi,gauss-seidel")
    local = run_study(
        _cfg(loop_files["loop"], tmp_path / "local", **kw), stream=_quiet(), report=False
    )
    import dask

    with (
        dask.config.set({"temporary-directory": str(tmp_path / "dask-scratch")}),
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
    ):
        cfg = _cfg(loop_files["loop"], tmp_path / "dask", scheduler=cluster.scheduler_address, **kw)
        remote = run_study(cfg, stream=_quiet(), report=False)
    a, b = _by_key(local.rows), _by_key(remote.rows)
    assert a.keys() == b.keys() and len(a) == 6
    assert all(_same(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_cli_end_to_end_on_the_paper_system(built_fmus, tmp_path):
    fmu_dir = next(iter(built_fmus.values())).parent
    out = tmp_path / "study"
    r = robocosim(
        "study",
        "--fmu-dir",
        str(fmu_dir),
        "--output",
        str(out),
        "--stop-time",
        "0.2",
        "--steps",
        "1/1000,1/500",
        "--schemes",
        "gauss-seidel",
        "--extrapolation",
        "0",
        "--param",
        "controller.w_delta=0,20000",
        "--workers",
        "2",
    )
    assert r.returncode == 0, r.stderr
    import csv

    rows = list(csv.DictReader((out / "runs.csv").open()))
    assert len(rows) == 4
    assert {row["param.controller.w_delta"] for row in rows} == {"0", "20000"}
    for row in rows:
        assert row["status"] == "stable", row["reason"]
        # 0.2 s: the first contact; the co-simulation is within 1 N of the monolithic run and
        # converges to it at first order
        assert 0 < float(row["ref_max_force_diff"]) < 1.0
        if row["step_exact"] == "1/500":
            assert 0.7 < float(row["observed_order"]) < 1.2, row
        assert 0 < float(row["ref_max_position_diff"]) < 1e-3
        assert float(row["coupling_defect_max"]) > 0 and math.isfinite(
            float(row["coupling_energy"])
        )
        assert int(row["do_step_calls"]) == 2 * round(0.2 / float(row["step"]))
    study = json.loads((out / "study.json").read_text())
    assert study["status_counts"] == {"stable": 4, "diverged": 0, "failed": 0}
    assert len(study["references"]) == 2  # one monolithic run per w_delta
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["steps"] == ["1/1000", "1/500"] and cfg["reference"] == "monolithic"
    assert (out / "report.md").is_file()
    # rerun from the written config: everything from the cache
    r2 = robocosim("study", "--config", str(out / "config.json"))
    assert r2.returncode == 0 and "4 from the cache" in r2.stdout, r2.stdout + r2.stderr


def test_a_worker_never_runs_stale_fmu_code(loop_files, tmp_path):
    """The same FMU model rebuilt with other code: a worker that loaded the old one hands the
    task to a fresh process, which runs the new code."""
    from orchestration.study.execute import run_isolated
    from orchestration.study.runner import _Study, _system_spec

    src = (HERE / "fmus_src" / "TestGain.py").read_text()
    new = src.replace("getter=lambda: self.k * self.u", "getter=lambda: self.k * self.u + 100.0")
    assert new != src
    (tmp_path / "v2").mkdir()
    (tmp_path / "v2" / "TestGain.py").write_text(new)
    gain2 = build_script_fmu(tmp_path / "v2" / "TestGain.py", dest_dir=tmp_path / "v2")
    text = loop_files["loop"].read_text()
    old_gain = next(line.split('"')[1] for line in text.splitlines() if "TestGain" in line)
    integ = next(line.split('"')[1] for line in text.splitlines() if "TestIntegrator" in line)
    sys2 = tmp_path / "loop2.toml"
    sys2.write_text(
        text.replace(f'"{old_gain}"', f'"{gain2}"').replace(
            f'"{integ}"', f'"{loop_files["loop"].parent / integ}"'
        )
    )
    results = []
    worker = None
    for system in (loop_files["loop"], sys2, loop_files["loop"]):
        cfg = _cfg(system, tmp_path / "o", steps="1/10")
        spec, fmus, files = _system_spec(cfg)
        task = _Study(cfg, spec, fmus, files).cosim_task(
            {}, Fraction(1, 10), "gauss-seidel", 0, None
        )
        before = worker
        result, worker = run_isolated(task, fmus, worker=worker)
        assert result["row"]["status"] == "stable", result["row"]["reason"]
        results.append((result, before is not None and worker is before))
    (r1, _), (r2, reused2), (r3, reused3) = results
    assert not reused2 and not reused3  # each change of content: a fresh process
    k = -1.0
    np.testing.assert_allclose(r1["plot"]["gain.y"], k * r1["plot"]["integ.y"])
    np.testing.assert_allclose(r2["plot"]["gain.y"], k * r2["plot"]["integ.y"] + 100.0)
    np.testing.assert_allclose(r3["plot"]["gain.y"], r1["plot"]["gain.y"])
    worker.close()


def test_the_report_shows_the_units_the_fmus_declare_and_the_kinds_choices(built_fmus, tmp_path):
    """The study engine names no signal of any system: the report's units are those the FMUs
    declare, with a kind's display units over them, and the overlaid signals are the kind's
    choice."""
    from orchestration.oscillator.system import write_oscillator_system
    from orchestration.study.runner import _report_config

    cfg = _cfg(write_oscillator_system(tmp_path / "osc", stop_time=1.0), tmp_path / "s")
    shown = _report_config(cfg, cfg.to_dict())["report"]
    assert shown["signals"] == []  # no kind: the first recorded columns
    assert shown["units"]["mass.x"] == ("m", 1.0) and shown["units"]["mass.v"] == ("m/s", 1.0)
    assert shown["metrics"] == {} and "ranking" not in shown  # the generic labels and ranking

    paper = StudyConfig()
    paper.kind = "orchestration.paper.study:KIND"  # what the command line passes
    paper.update({"fmu_dir": str(next(iter(built_fmus.values())).parent), "output": "x"})
    paper = prepare(paper)
    shown = _report_config(paper, paper.to_dict())["report"]
    assert shown["signals"] == ["plant.F_n", "controller.delta"]
    assert shown["units"]["plant.F_n"] == ("N", 1.0)  # from the plant FMU
    assert shown["units"]["controller.delta"] == ("mm", 1e3)  # the paper kind's display unit
    assert shown["metrics"]["ref_max_force_diff"] == ("max |F_n - F_n,ref|", "N", 1.0)
    assert "max_force_error" in shown["ranking"]  # the paper kind's labels and ranking


# ---------------------------------------------------------------------- study files, windows, a moved folder
def test_the_documented_study_file_parses():
    import textwrap
    import tomllib

    from orchestration.study import config

    block = config.__doc__.split("every key optional)::")[1].split("\n\n\n")[0]
    data = tomllib.loads(textwrap.dedent(block))
    cfg = config.StudyConfig.from_dict(data, Path("/somewhere"), "documented")
    assert cfg.stability and cfg.stability_lo == 1e-4 and cfg.stability_rel_tol == 0.01
    assert cfg.params == {"controller.w_delta": [0, 5000, 10000, 20000]}
    spec = config.MetricSpec.from_dict(config.GENERIC_METRICS, cfg.metric_overrides)
    assert spec.window == [0.02, 80.0] and spec.settle_time == 3.0
    assert config.MetricSpec.from_dict(config.GENERIC_METRICS, {}).window == [0.02]
    with pytest.raises(Exception, match=r"metrics.window \[0.5, 0.1\]"):
        config.MetricSpec.from_dict(config.GENERIC_METRICS, {"window": [0.5, 0.1]})


def test_reference_differences_in_the_window_leave_the_start_up_out():
    import numpy as np

    from orchestration.study.config import GENERIC_METRICS, MetricSpec
    from orchestration.study.metrics import reference_diffs

    t = np.linspace(0.0, 1.0, 1001)
    ref = {"time": t, "p.F": np.zeros_like(t)}
    # 5 N in the first 20 ms (the start-up), 0.1 N after
    run = {"time": t, "p.F": np.where(t < 0.02, 5.0, 0.1)}
    spec = MetricSpec.from_dict(GENERIC_METRICS, {"force": ["p.F"]})
    d = reference_diffs(run, ref, spec)
    assert d["ref_max_force_diff"] == 5.0 and d["ref_max_force_diff_window"] == 0.1
    spec.window = [0.0, 0.01]
    assert reference_diffs(run, ref, spec)["ref_max_force_diff_window"] == 5.0


@pytest.mark.slow  # three studies, each starting its worker
def test_a_study_folder_reruns_from_its_cache_where_it_is_and_moved(tmp_path):
    import json
    import os
    import shutil
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from cli_helpers import robocosim
    from script_fmus import build_test_fmus
    from system_files import loop_toml

    work = tmp_path / "a"
    work.mkdir()
    fmus = build_test_fmus(work)
    loop_toml(work / "loop.toml", fmus["integrator"].name, fmus["gain"].name)
    args = ["--steps", "1/10", "--schemes", "gauss-seidel", "--extrapolation", "0", "--no-report"]
    first = robocosim("study", "--system", "loop.toml", *args, "--output", "s1", cwd=work)
    assert first.returncode == 0, first.stderr
    cfg = json.loads((work / "s1" / "config.json").read_text())
    assert cfg["output"] == "." and cfg["system"] == os.path.join("..", "loop.toml")
    assert not any(str(v).startswith("/") for v in (cfg["fmu_dir"], cfg["system"]))
    again = robocosim("study", "--config", "s1/config.json", "--no-report", cwd=work)
    assert again.returncode == 0 and "1 from the cache" in again.stdout, again.stdout
    assert not (work / "s1" / "s1").exists()  # the folder itself, not one inside it
    moved = tmp_path / "elsewhere"
    shutil.copytree(work, moved)
    shutil.rmtree(work)  # nothing refers back to where it was
    there = robocosim("study", "--config", "s1/config.json", "--no-report", cwd=moved)
    assert there.returncode == 0 and "1 from the cache" in there.stdout, there.stdout + there.stderr
