"""The master's structure: the fast single-rate path computes bit for bit what the general
(multirate) path computes, and the typed metadata is what ``metadata.json`` gets."""

from __future__ import annotations

import json
import warnings

import pytest

from orchestration.cosim import fixed, master
from orchestration.cosim.adaptive import cosimulate_adaptive
from orchestration.cosim.master import cosimulate
from orchestration.cosim.result import ADAPTIVE_KEYS, FIXED_KEYS, RunMetadata
from orchestration.paper.wiring import paper_system
from orchestration.system.model import Connection, Instance, System

#: measured, not computed: they differ from run to run
TIMINGS = ("wall_time_s", "stepping_wall_time_s", "real_time_factor")


def loop(fmus) -> System:
    """y' = -y through the integrator (with input-rate ports) and the gain."""
    return System(
        [
            Instance("integ", fmus["integrator"], {"y0": 1.0}),
            Instance("gain", fmus["gain"], {"k": -1.0}),
        ],
        [Connection("integ.y", "gain.u"), Connection("gain.y", "integ.u")],
    )


def _run_both(monkeypatch, system, **kw):
    """The run on the path the master picks (which must be the fast one) and on the general."""
    used = []

    class Spy(fixed.SingleRate):
        def start(self):
            used.append(type(self))
            super().start()

    monkeypatch.setattr(master, "SingleRate", Spy)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fast = cosimulate(system, **kw)
        assert used == [Spy], "the fast path was not taken"
        monkeypatch.setattr(fixed.FixedStepPlan, "single_rate", property(lambda self: False))
        general = cosimulate(system, **kw)
    assert used == [Spy], "the general path was not taken"
    return fast, general


def _same(fast, general):
    assert fast.signals.dtype == general.signals.dtype
    assert fast.signals.tobytes() == general.signals.tobytes()
    a = {k: v for k, v in fast.metadata.items() if k not in TIMINGS}
    b = {k: v for k, v in general.metadata.items() if k not in TIMINGS}
    assert a == b and list(fast.metadata) == list(general.metadata)


@pytest.mark.parametrize("scheme", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("extrapolation", [0, 1, 2])
@pytest.mark.parametrize("decimation", [1, 3])
def test_fast_path_is_the_general_path_on_the_analytical_fmus(
    analytic_fmus, monkeypatch, scheme, extrapolation, decimation
):
    fast, general = _run_both(
        monkeypatch,
        loop(analytic_fmus),
        step="1/12",
        scheme=scheme,
        stop_time=1.0,
        extrapolation=extrapolation,
        decimation=decimation,
    )
    _same(fast, general)
    assert len(fast.signals) == 12 // decimation + 1 + (1 if 12 % decimation else 0)
    assert fast.metadata["extrapolation"]["integ.u"] == extrapolation


@pytest.mark.parametrize("scheme", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("extrapolation", [0, 1])
def test_fast_path_is_the_general_path_on_the_paper_system(
    built_fmus, monkeypatch, scheme, extrapolation
):
    system = paper_system(built_fmus["RobotPlant"].parent)
    fast, general = _run_both(
        monkeypatch, system, step="0.001", scheme=scheme, stop_time=0.2, extrapolation=extrapolation
    )
    _same(fast, general)
    assert fast.metadata["do_step_calls"] == {"plant": 200, "controller": 200}
    assert any(k > 0 for k in fast.metadata["extrapolation"].values()) == bool(extrapolation)


def test_typed_metadata_is_the_dict_written_to_json(analytic_fmus):
    r = cosimulate(loop(analytic_fmus), "1/10", stop_time=1.0)
    assert isinstance(r.run, RunMetadata)
    assert r.run.to_dict() == r.metadata
    assert list(r.metadata) == [k for k in FIXED_KEYS if k != "interrupted"]
    assert r.run.stats.rows == len(r.signals) == r.metadata["rows"] == 11
    assert r.run.fixed.base_steps == 10 and r.run["base_steps"] == 10
    assert json.loads(json.dumps(r.metadata, default=float)) == json.loads(
        json.dumps(r.run.to_dict(), default=float)
    )
    s = loop(analytic_fmus)
    s.stop_time = 1.0
    a = cosimulate_adaptive(s, min_step="1/64", max_step="1/4")
    assert list(a.metadata) == [k for k in ADAPTIVE_KEYS if k != "interrupted"]
    assert a.run.to_dict() == a.metadata
    assert a.metadata["adaptive"]["accepted"] == a.run.adaptive.accepted > 0
    assert list(a.metadata["adaptive"])[:4] == ["trials", "accepted", "rejected", "rollbacks"]
