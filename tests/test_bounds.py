"""Bounded work: inputs that would hang, exhaust memory or end in a traceback are refused in one
line (exit status 2) before the work starts."""

from __future__ import annotations

import threading

import pytest

from orchestration.cli.main import main
from plant_src import ParameterError, PlantParameters, RobotPlant
from plant_src.integrator import RosenbrockIntegrator


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("robocosim: error: "), err
    return err


# ---------------------------------------------------------------------- the plant's internal step
def _advance_in_thread(integrator: RosenbrockIntegrator, t0: float, t1: float):
    """What ``integrator.advance`` raised (None: returned), or "hangs" after 10 s."""
    plant = integrator.plant
    x = plant.initial_state()
    outcome: list = []

    def target() -> None:
        try:
            integrator.advance(x, t0, t1, (0.0, 0.0, 0.0))
            outcome.append(None)
        except Exception as exc:  # noqa: BLE001 - the test looks at what it is
            outcome.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(10.0)
    return outcome[0] if outcome else "hangs"


@pytest.mark.parametrize("tolerance", [1e-7, 0.0])
def test_an_internal_step_that_cannot_advance_time_is_an_error_at_once(tolerance):
    plant = RobotPlant(PlantParameters())
    integ = RosenbrockIntegrator(plant, max_step=1e-300, tolerance=tolerance)
    exc = _advance_in_thread(integ, 1.0, 1.001)
    assert isinstance(exc, FloatingPointError), exc
    assert "below the resolution of time" in str(exc) and "\n" not in str(exc)


def test_the_smallest_step_that_advances_time_still_integrates():
    plant = RobotPlant(PlantParameters())
    integ = RosenbrockIntegrator(plant, max_step=1e-6, tolerance=0.0)
    assert _advance_in_thread(integ, 0.0, 1e-5) is None
    assert integ.steps_taken == 10


def test_max_internal_step_has_a_lower_bound():
    with pytest.raises(ParameterError, match="max_internal_step.*>= 1e-08"):
        PlantParameters(max_internal_step=1e-300)
    assert PlantParameters(max_internal_step=1e-8).max_internal_step == 1e-8


@pytest.mark.parametrize(
    "flags,expected",
    [
        (["--set", "plant.max_internal_step=1e-300"], "must be >= 1e-08"),
        (
            ["--set", "plant.max_internal_step=1e-8", "--stop-time", "1e5"],
            "is below what time resolves over a run to 100000 s",
        ),
    ],
)
def test_run_refuses_a_plant_step_time_cannot_resolve(
    built_fmus, tmp_path, capsys, flags, expected
):
    fmu_dir = next(iter(built_fmus.values())).parent
    argv = ["run", "--fmu-dir", str(fmu_dir), "--output", str(tmp_path / "out"), *flags]
    assert main(argv) == 2
    err = _one_line_error(capsys)
    assert "max_internal_step" in err and expected in err
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------- the reference's memory
def test_reference_refuses_rows_that_do_not_fit_in_memory(tmp_path, capsys, monkeypatch):
    from orchestration.cosim import recorder

    monkeypatch.setattr(recorder, "available_memory", lambda: 4 * 1024**2)  # 4 MiB available
    out = tmp_path / "ref"
    argv = ["reference", "--stop-time", "20", "--no-figures", "--output", str(out)]
    assert main(argv) == 2
    err = _one_line_error(capsys)
    assert "needs 10.3 MB (2001 rows x 103 columns)" in err and "--output-interval" in err
    assert not out.exists()


def test_reference_counts_the_rows_it_records():
    from orchestration.paper.monolithic import row_count

    assert row_count(1e7, 0.01) == 10**9 + 1 and row_count(1.0, 0.01) == 101
