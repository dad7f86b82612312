"""What a new user meets first: the help, the error lines, units in the results, the figures'
text, the study report's names and the documented examples."""

from __future__ import annotations

from pathlib import Path

import pytest

# --------------------------------------------------------------------------- study report


# --------------------------------------------------------------------------- study files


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
