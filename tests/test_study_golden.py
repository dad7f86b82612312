"""A small study's rows are those of the engine before its restructuring (kinds, schema, task and
row dataclasses): ``golden/study_loop_runs.csv`` was written by that engine (commit 2594640) for
the same study, and every cell but the run ids, timings and the verdict's wording must match, as
text (floats as repr). The verdict's reason is worded by the one stability rule
(:func:`orchestration.study.stability.study_verdict`), which replaced the engine's own; the status
it gives must still match."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest
from script_fmus import build_test_fmus
from system_files import loop_toml

from orchestration.errors import UsageError
from orchestration.paper.study import TRACKING_KEYS
from orchestration.study import StudyConfig, prepare, run_study

GOLDEN = Path(__file__).resolve().parent / "golden" / "study_loop_runs.csv"
#: columns that differ between executions: run ids hash the FMU files' bytes
VARIABLE = {"run_id", "wall_time_s", "real_time_factor"}
#: worded by the verdict (the status column is compared)
VARIABLE |= {"reason"}
#: columns the engine before did not have: the reference differences in the metrics window
VARIABLE |= {"ref_max_force_diff_window", "ref_max_position_diff_window"}
#: columns of the paper's study kind (its tracking metrics), which the engine before gave every
#: study (NaN); a study of a system file has none of them now
PAPER_COLUMNS = set(TRACKING_KEYS)
VARIABLE |= PAPER_COLUMNS


def _stable_columns(path: Path) -> list[list[str]]:
    rows = list(csv.reader(path.open()))
    keep = [i for i, c in enumerate(rows[0]) if c not in VARIABLE]
    return [[r[i] for i in keep] for r in rows]


@pytest.mark.fmus
def test_a_small_study_gives_the_rows_of_the_engine_before(tmp_path):
    fmus = build_test_fmus(tmp_path)
    system = loop_toml(tmp_path / "loop.toml", fmus["integrator"].name, fmus["gain"].name)
    cfg = StudyConfig()
    cfg.update(
        {
            "system": str(system),
            "output": str(tmp_path / "out"),
            "workers": 2,
            "steps": "1/10,1/20,1/40",
            "schemes": "jacobi,gauss-seidel",
            "extrapolation": "0,1",
            "params": ["gain.k=-1,-3"],
            "verdict": {"growth": ["integ.y"]},
        }
    )
    result = run_study(prepare(cfg), stream=io.StringIO(), report=False)
    assert len(result.rows) == 24
    assert not PAPER_COLUMNS & set(result.rows[0])  # no column of the paper's kind
    got = _stable_columns(tmp_path / "out" / "runs.csv")
    want = _stable_columns(GOLDEN)
    assert got[0] == want[0]  # the same columns, in the same order
    assert len(got) == len(want)
    for g, w in zip(got[1:], want[1:]):
        assert g == w, [(c, a, b) for c, a, b in zip(want[0], g, w) if a != b]


# ---------------------------------------------------------------------- schema and kinds
def test_a_study_needs_a_system_file_or_a_kind(tmp_path):

    cfg = StudyConfig()
    cfg.update({"output": str(tmp_path / "o")})
    with pytest.raises(UsageError, match="no system to study"):
        prepare(cfg)


def test_kinds_are_found_by_their_dotted_path():
    from orchestration.paper.study import KIND
    from orchestration.study.kinds import StudyKind, load_kind

    assert load_kind(KIND.ref) is KIND and isinstance(KIND, StudyKind)
    for bad in ("orchestration.paper.study", "orchestration.paper.study:NOPE", "no_such_mod:K"):
        with pytest.raises(UsageError, match=bad.split(":")[0]):
            load_kind(bad)


def test_file_keys_and_flags_share_one_schema(tmp_path):
    from orchestration.study.config import SCHEMA, load_config

    # every file key is a flag key of update(), and each bad value is one usage error
    bad = {
        "workers": "x",
        "stop_time": "inf",
        "timeout": 0,
        "reference": "best",
        "scheduler": "host:1",
        "reference_rtol": "tight",
        "metrics": 3,
        "stability": {"nope": 1},
    }
    for key, value in bad.items():
        assert key in SCHEMA
        cfg = StudyConfig()
        with pytest.raises(UsageError) as exc:
            cfg.update({key: value})
        assert len(str(exc.value).splitlines()) == 1
    f = tmp_path / "s.toml"
    f.write_text('stepz = ["1/10"]\n')
    with pytest.raises(UsageError, match="unknown key 'stepz'"):
        load_config(f)


def test_rows_have_one_list_of_fixed_columns():
    from orchestration.paper.study import KIND, TRACKING_KEYS
    from orchestration.study.execute import ROW_KEYS, Row, kind_columns
    from orchestration.study.report import REQUIRED_KEYS

    assert REQUIRED_KEYS is ROW_KEYS  # one list, not a copy that could drift
    assert not set(TRACKING_KEYS) & set(Row.__dataclass_fields__)  # the paper's are the kind's
    assert kind_columns(KIND.row_columns) == list(TRACKING_KEYS)  # ... columns, each placed
    assert {after for after, _ in KIND.row_columns} <= set(ROW_KEYS) | {"ref_max_output_diff"}


def test_the_paper_kinds_columns_keep_their_place_in_runs_csv():
    """The paper's tracking columns, now the kind's, sit where the engine before put them."""
    from orchestration.paper.study import KIND
    from orchestration.study.execute import Row, csv_columns, kind_columns

    row = Row("id", "jacobi", 0.1, "1/10", 0, {"gain.k": -1}).as_dict()
    row.update(dict.fromkeys(kind_columns(KIND.row_columns), float("nan")))
    row.update(coupling_defects={"gain.y -> integ.u": 0.0, "integ.y -> gain.u": 0.0})
    row.update(ref_max_diff={"gain.y": 0.0, "integ.y": 0.0})
    window = {"ref_max_force_diff_window", "ref_max_position_diff_window"}
    window |= {"run_id", "wall_time_s", "real_time_factor"}  # not in the golden file
    want = next(csv.reader(GOLDEN.open()))
    got = [c for c in csv_columns([row], KIND.row_columns) if c not in window]
    assert got == want
    assert [c for c in csv_columns([row]) if c not in window] == [
        c for c in want if c not in PAPER_COLUMNS
    ]
