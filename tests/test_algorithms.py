"""The master's algorithms on fake slaves (models as Python functions, orchestration.cosim.slave):
Jacobi and Gauss-Seidel, multirate, input extrapolation, rollback in adaptive steps, the exact
time grid and the coupling order, each against values worked out by hand; no FMU, no compiler.

The step sizes are powers of two (or the grid is the subject), so the arithmetic is exact and
every value is compared with ==."""

from __future__ import annotations

import inspect
import math
from dataclasses import fields, replace
from fractions import Fraction

import numpy as np
import pytest

from orchestration.cosim.adaptive import cosimulate_adaptive
from orchestration.cosim.master import cosimulate
from orchestration.cosim.plan import algebraic_loop_warnings, coupling_order
from orchestration.cosim.slave import DISCARD, OK, Discard, FakeModel, FakeSlave, Slave
from orchestration.errors import CoSimError, FmuCallError, InputError
from orchestration.fmi.instance import FMI2, FMI3, FmuInstance, open_instance
from orchestration.system.model import Connection, Instance, System


def integrator(calls: list | None = None, **kw) -> FakeModel:
    """y' = u by explicit Euler (no feedthrough), y(0) = 1; ``calls`` gets (name, t) per step."""

    def step(x, u, t, h):
        if calls is not None:
            calls.append(("integ", t))
        return x + h * u["u"]

    return FakeModel(
        inputs={"u": 0.0}, outputs=["y"], state=1.0, step=step, out=lambda x, u: {"y": x}, **kw
    )


def gain(k: float = 2.0, calls: list | None = None) -> FakeModel:
    """y = k u (direct feedthrough)."""

    def step(x, u, t, h):
        if calls is not None:
            calls.append(("gain", t))

    return FakeModel(
        inputs={"u": 0.0},
        outputs=["y"],
        parameters={"k": k},
        step=step,
        out=lambda x, u: {"y": u["k"] * u["u"]},
        feedthrough=True,
    )


def loop(integ: FakeModel, g: FakeModel, rate_i: int = 1, **kw) -> System:
    return System(
        [Instance("integ", integ, rate=rate_i), Instance("gain", g)],
        [Connection("integ.y", "gain.u"), Connection("gain.y", "integ.u")],
        **kw,
    )


# ---------------------------------------------------------------------------- the protocol
def _members() -> list[str]:
    names = [n for n in vars(Slave) if not n.startswith("_") or n == "__enter__"]
    return sorted(set(names) | set(Slave.__annotations__))


@pytest.mark.parametrize("version", ["2.0", "3.0", None])
def test_instances_satisfy_the_slave_protocol(version):
    model = FakeModel(outputs=["y"])
    info = model.instance_info(Instance("a", "a.fmu"))
    if version is None:
        cls, obj = FakeSlave, FakeSlave(model, info, 0.0, 1.0)
    else:
        cls, obj = FmuInstance, open_instance(replace(info, fmi_version=version), 0.0, 1.0)
        assert obj.calls is (FMI3 if version == "3.0" else FMI2)
    assert isinstance(obj, Slave)
    for name in _members():
        want = getattr(Slave, name, None)
        if callable(want):
            have = inspect.signature(getattr(cls, name)).parameters
            assert list(have) == list(inspect.signature(want).parameters), name


class _Spy:
    """A fake slave that notes every attribute the master asks of it."""

    used: set[str] = set()

    def __init__(self, slave: FakeSlave) -> None:
        self.__dict__["slave"] = slave

    def __getattr__(self, name: str):
        _Spy.used.add(name)
        return getattr(self.slave, name)


class SpiedModel(FakeModel):
    def instantiate(self, info, start_time, stop_time):
        return _Spy(super().instantiate(info, start_time, stop_time))


def _spied(model: FakeModel) -> SpiedModel:
    return SpiedModel(**{f.name: getattr(model, f.name) for f in fields(model)})


def test_the_master_uses_exactly_the_slave_protocol():
    _Spy.used.clear()
    system = loop(_spied(integrator()), _spied(gain()))
    cosimulate(system, "0.25", stop_time=1.0)
    cosimulate_adaptive(system, stop_time=1.0, min_step="1/64", max_step="0.5")
    flags = FakeModel(inputs={"b": False}, outputs={"n": 0}, out=lambda x, u: {"n": int(u["b"])})
    system.instances.append(Instance("flags", _spied(flags), {"b": True}))
    r = cosimulate(system, "0.25", stop_time=1.0)  # the typed path
    assert r.signals["flags.n"].tolist() == [1] * 5
    protocol = set(_members())
    assert _Spy.used <= protocol
    # what only a watchdog, a failure or a Discard asks for
    assert protocol - _Spy.used == {"unzip_dir", "log", "name", "terminated"}


# ---------------------------------------------------------------------------- coupling
def test_gauss_seidel_order_and_values():
    calls: list = []
    r = cosimulate(loop(integrator(calls), gain(2.0, calls)), "0.25", "gauss-seidel", stop_time=1.0)
    assert r.metadata["order"] == ["integ", "gain"]  # the gain has feedthrough: it goes second
    assert calls == [(n, t) for t in (0.0, 0.25, 0.5, 0.75) for n in ("integ", "gain")]
    # y_{n+1} = y_n + h k y_n = 1.5 y_n; the gain sees the fresh y
    assert r.signals["integ.y"].tolist() == [1.0, 1.5, 2.25, 3.375, 5.0625]
    assert r.signals["gain.y"].tolist() == [2.0, 3.0, 4.5, 6.75, 10.125]


def test_jacobi_uses_the_last_communication_points_values():
    calls: list = []
    integ, g = integrator(calls), gain(2.0, calls)
    r = cosimulate(loop(integ, g), "0.25", "jacobi", stop_time=2.0)
    # y_{n+1} = y_n + h k y_{n-1} (y_{-1} = y_0, the consistent initial exchange)
    assert r.signals["integ.y"].tolist() == [1, 1.5, 2, 2.75, 3.75, 5.125, 7, 9.5625, 13.0625]
    assert r.signals["gain.y"].tolist() == [2, 2, 3, 4, 5.5, 7.5, 10.25, 14, 19.125]
    # every input was set before any instance stepped: the gain stepped with the old y
    stepped_with = [u["u"] for _, _, u, _ in g.instances[-1].history]
    assert stepped_with == [1, 1.5, 2, 2.75, 3.75, 5.125, 7, 9.5625]


def test_multirate_gauss_seidel_holds_between_the_slow_instances_points():
    r = cosimulate(loop(integrator(), gain(), rate_i=2), "0.25", "gauss-seidel", stop_time=2.0)
    assert r.metadata["do_step_calls"] == {"integ": 4, "gain": 8}
    # the integrator steps 2h = 0.5 with the gain's newest output: y += 0.5 * 2 y
    assert r.signals["integ.y"].tolist() == [1, 1, 2, 2, 4, 4, 8, 8, 16]
    assert r.signals["gain.y"].tolist() == [2, 2, 4, 4, 8, 8, 16, 16, 32]


def test_multirate_jacobi_sees_values_of_time_at_most_the_steps_start():
    integ = integrator()
    r = cosimulate(loop(integ, gain(), rate_i=2), "0.25", "jacobi", stop_time=2.0)
    assert [(t, h) for t, h, _, _ in integ.instances[-1].history] == [
        (0.0, 0.5),
        (0.5, 0.5),
        (1.0, 0.5),
        (1.5, 0.5),
    ]
    assert r.signals["integ.y"].tolist() == [1, 1, 2, 2, 3, 3, 5, 5, 8]
    assert r.signals["gain.y"].tolist() == [2, 2, 2, 4, 4, 6, 6, 10, 10]


def test_the_typed_path_computes_what_the_fast_path_computes():
    fast = cosimulate(loop(integrator(), gain()), "0.25", "jacobi", stop_time=2.0)
    typed_system = loop(integrator(), gain())
    counter = FakeModel(
        outputs={"n": 0}, state=0, step=lambda x, u, t, h: x + 1, out=lambda x, u: [x]
    )
    typed_system.instances.append(Instance("count", counter))
    typed = cosimulate(typed_system, "0.25", "jacobi", stop_time=2.0)
    assert typed.metadata["column_types"]["count.n"] == "Integer"
    assert typed.signals["count.n"].tolist() == list(range(9))
    for c in ("time", "integ.y", "gain.y"):
        assert typed.signals[c].tolist() == fast.signals[c].tolist()


@pytest.mark.parametrize("scheme", ["jacobi", "gauss-seidel"])
def test_the_fast_path_gathers_inputs_from_several_sources_in_any_order(monkeypatch, scheme):
    """The single-rate loop copies runs of consecutive source values into a receiver's inputs:
    sources interleaved, a value taken twice, values out of order and a feedback give what the
    general path gives."""
    from orchestration.cosim import fixed

    def source(x0: float) -> FakeModel:
        return FakeModel(
            inputs=["u"],
            outputs=["a", "b", "c"],
            state=x0,
            step=lambda x, u, t, h: x + h * (1.0 + u["u"]),
            out=lambda x, u: [x, 2.0 * x, 3.0 * x],
        )

    names = ["u1", "u2", "u3", "u4", "u5", "u6"]
    mix = FakeModel(
        inputs=names,
        outputs=["y"],
        out=lambda x, u: [sum(k * u[n] for k, n in enumerate(names, 1))],
        feedthrough=True,
    )
    wires = ["p.a", "p.b", "q.a", "p.c", "p.c", "q.b"]
    system = System(
        [Instance("p", source(1.0)), Instance("q", source(2.0)), Instance("m", mix)],
        [Connection(s, f"m.{n}") for s, n in zip(wires, names)] + [Connection("m.y", "q.u")],
    )
    fast = cosimulate(system, "0.25", scheme, stop_time=2.0)
    monkeypatch.setattr(fixed.FixedStepPlan, "single_rate", property(lambda self: False))
    general = cosimulate(system, "0.25", scheme, stop_time=2.0)
    assert fast.signals.tobytes() == general.signals.tobytes()
    assert fast.signals["m.y"][-1] != 0.0


def test_coupling_order_follows_feedthrough_and_breaks_loops_in_declaration_order():
    a, b, c = integrator(), gain(), gain()
    chain = System(
        [Instance("c", c), Instance("b", b), Instance("a", a)],
        [Connection("a.y", "b.u"), Connection("b.y", "c.u"), Connection("c.y", "a.u")],
    ).resolve()
    assert coupling_order(chain) == ["a", "b", "c"]  # cut at a's input (no feedthrough)
    assert coupling_order(chain, ["b"]) == ["b", "c", "a"]
    assert algebraic_loop_warnings(chain) == []
    both = System(
        [Instance("g1", gain()), Instance("g2", gain())],
        [Connection("g1.y", "g2.u"), Connection("g2.y", "g1.u")],
    ).resolve()
    assert coupling_order(both) == ["g1", "g2"]
    (w,) = algebraic_loop_warnings(both)
    assert "under gauss-seidel g1.u receives the value of the previous step" in w


def test_declared_dependencies_decide_whether_a_loop_is_algebraic():
    two = FakeModel(
        inputs=["u"],
        outputs=["direct", "delayed"],
        out=lambda x, u: {"direct": u["u"], "delayed": 0.0},
        feedthrough={"direct": ["u"]},
    )
    through_delayed = System(
        [Instance("m", two), Instance("g", gain())],
        [Connection("m.delayed", "g.u"), Connection("g.y", "m.u")],
    ).resolve()
    assert algebraic_loop_warnings(through_delayed) == []
    through_direct = System(
        [Instance("m", two), Instance("g", gain())],
        [Connection("m.direct", "g.u"), Connection("g.y", "m.u")],
    ).resolve()
    (w,) = algebraic_loop_warnings(through_direct, "jacobi")
    assert w.startswith("algebraic loop through instances g, m (m.direct -> g.u, g.y -> m.u)")


# ---------------------------------------------------------------------------- extrapolation
def _predictor(p) -> System:
    """A source of p(t) and a receiver whose output is its inputs' Taylor prediction over its
    step, u + du h + ddu h^2 / 2: with extrapolation order k exact for p of degree k."""
    source = FakeModel(
        outputs=["y"], state=0.0, step=lambda x, u, t, h: t + h, out=lambda x, u: {"y": p(x)}
    )
    receiver = FakeModel(
        inputs=["u", "du", "ddu"],
        outputs=["pred"],
        derivatives={"du": "u", "ddu": "du"},
        state=math.nan,
        step=lambda x, u, t, h: u["u"] + u["du"] * h + u["ddu"] * h * h / 2,
        out=lambda x, u: {"pred": x},
    )
    return System(
        [Instance("src", source), Instance("rcv", receiver)], [Connection("src.y", "rcv.u")]
    )


@pytest.mark.parametrize("order", [0, 1, 2])
def test_extrapolation_of_order_k_is_exact_on_polynomials_of_degree_k(order):
    coefficients = [3.0, -2.0, 4.0][: order + 1]

    def p(t):
        return sum(c * t**j for j, c in enumerate(coefficients))

    r = cosimulate(_predictor(p), "0.5", "jacobi", stop_time=4.0, extrapolation=order)
    t, pred = r.signals["time"], r.signals["rcv.pred"]
    # from the step with enough history on, the prediction is p at the step's end exactly
    assert [pred[n] for n in range(order + 1, len(t))] == [p(x) for x in t[order + 1 :]]
    # one degree more is not followed exactly
    more = _predictor(lambda t: p(t) + t ** (order + 1))
    r = cosimulate(more, "0.5", "jacobi", stop_time=4.0, extrapolation=order)
    assert r.signals["rcv.pred"][-1] != p(4.0) + 4.0 ** (order + 1)


def test_first_extrapolated_steps_use_the_history_there_is():
    r = cosimulate(_predictor(lambda t: t * t), "0.5", "jacobi", stop_time=2.0, extrapolation=2)
    # step 1: no history, the held value 0; step 2: a first-order slope (0.25 - 0) / 0.5 = 0.5
    # and no curvature: 0.25 + 0.5 * 0.5 = 0.5; from step 3 on t^2 exactly
    assert r.signals["rcv.pred"].tolist()[1:] == [0.0, 0.5, 2.25, 4.0]


# ---------------------------------------------------------------------------- the time grid
@pytest.mark.parametrize("step,stop,n", [("1/3", 2.0, 6), ("0.1", 8.0, 80), ("1/60", 1.0, 60)])
def test_the_grid_is_exact_and_ends_on_the_stop_time(step, stop, n):
    integ = integrator()
    r = cosimulate(loop(integ, gain()), step, stop_time=stop)
    slave = integ.instances[-1]
    H = Fraction(step)
    # every step began at the instance's own time (the fake refuses any other) ...
    assert [t for t, _, _, _ in slave.history] == [float(k * H) for k in range(n)]
    # ... and the last one ended on the stop time bit for bit
    assert slave.time == stop and r.signals["time"][-1] == stop
    assert r.signals["time"].tolist() == [float(k * H) for k in range(n + 1)]


def test_a_fake_refuses_a_step_off_its_own_time():
    info = integrator().instance_info(Instance("i", "-"))
    with FakeSlave(integrator(), info, 0.0, 1.0) as s:
        s.enter_initialization()
        s.exit_initialization()
        step = s.stepper()
        step(0.0, 0.1)
        step(0.1, 0.2)  # to 0.1 + 0.2 = 0.30000000000000004, not 0.3
        with pytest.raises(FmuCallError) as e:
            step(0.3, 0.1)
    assert str(e.value) == (
        "instance 'i': fmi2DoStep at t = 0.3 s returned fmi2Error: [Error] "
        "currentCommunicationPoint 0.3 != own time 0.30000000000000004"
    )


def test_a_failing_step_ends_the_run_with_the_rows_kept():
    def step(x, u, t, h):
        if t >= 0.5:
            raise ValueError("boom")
        return x + h * u["u"]

    integ = FakeModel(inputs=["u"], outputs=["y"], state=1.0, step=step, out=lambda x, u: [x])
    with pytest.raises(CoSimError) as e:
        cosimulate(loop(integ, gain()), "0.25", stop_time=1.0)
    assert str(e.value).splitlines()[0] == (
        "instance 'integ': fmi2DoStep at t = 0.5 s returned fmi2Error: [Error] ValueError: boom"
    )
    assert e.value.result.signals["integ.y"].tolist() == [1.0, 1.5, 2.25]


@pytest.mark.parametrize("rate", [1, 2])  # the fast path and the general one
def test_finite_outputs_whose_sum_overflows_are_finite(rate):
    big = FakeModel(outputs=["a", "b"], out=lambda x, u: [1e308, 1e308])
    r = cosimulate(System([Instance("big", big, rate=rate)]), "0.25", stop_time=1.0)
    assert r.signals["big.a"].tolist() == r.signals["big.b"].tolist() == [1e308] * 5
    bad = FakeModel(outputs=["a", "b"], out=lambda x, u: [1e308, math.inf])
    with pytest.raises(CoSimError, match="instance 'bad': non-finite output b after fmi2DoStep"):
        cosimulate(System([Instance("bad", bad, rate=rate)]), "0.25", stop_time=1.0)


# ---------------------------------------------------------------------------- rollback
def _decay(integ: FakeModel, k: float = -1.0) -> System:
    return loop(integ, gain(k), stop_time=2.0, error_signals=["integ.y"])


def test_rollback_restores_the_state_exactly():
    integ = integrator()
    r = cosimulate_adaptive(
        _decay(integ), rtol=1e-4, atol=1e-6, min_step="1/1024", max_step="1/4", initial_step="1/4"
    )
    s, a = r.signals, r.metadata["adaptive"]
    t, y = s["time"].tolist(), s["integ.y"].tolist()
    assert t[0] == 0.0 and t[-1] == 2.0 and a["rejected"] > 0
    # each kept value is one Euler step from the one before: no trial step left anything behind
    assert all(y[j + 1] == y[j] + (t[j + 1] - t[j]) * (-1.0 * y[j]) for j in range(len(t) - 1))
    slave = integ.instances[-1]
    assert slave.saved == []  # every saved state freed
    # every trial: a big step from t, then two half steps from t again
    hist = [(x, h) for x, h, _, _ in slave.history]
    assert len(hist) == 3 * a["trials"]
    for j, e in enumerate(a["log"]):
        (t0, H), (t1, h1), (t2, h2) = hist[3 * j : 3 * j + 3]
        assert t0 == t1 == e["t"] and H == e["H"] and h1 + h2 == H and t2 == t1 + h1


def test_a_discarded_step_is_retried_shorter_from_the_restored_state():
    def step(x, u, t, h):
        if h > 0.3:
            raise Discard(f"step {h} s too long")
        return x + h * u["u"]

    integ = FakeModel(inputs=["u"], outputs=["y"], state=1.0, step=step, out=lambda x, u: [x])
    r = cosimulate_adaptive(
        _decay(integ), rtol=1.0, atol=1.0, min_step="1/64", max_step="1", initial_step="1"
    )
    first, second = r.metadata["adaptive"]["log"][:2]
    assert first == {
        "t": 0.0,
        "H": 1.0,
        "error": math.inf,
        "accepted": False,
        "reason": "instance 'integ': discard",
    }
    assert (second["t"], second["H"], second["accepted"]) == (0.0, 0.25, True)
    hist = integ.instances[-1].history
    assert [(t, h, status) for t, h, _, status in hist[:2]] == [
        (0.0, 1.0, DISCARD),
        (0.0, 0.25, OK),
    ]
    assert r.signals["integ.y"].tolist()[:3] == [1.0, 0.875, 0.765625]


def test_a_discard_that_terminates_stops_the_run():
    def step(x, u, t, h):
        raise Discard("out of fuel", terminate=True)

    integ = FakeModel(inputs=["u"], outputs=["y"], state=1.0, step=step, out=lambda x, u: [x])
    with pytest.raises(CoSimError) as e:
        cosimulate_adaptive(_decay(integ), min_step="1/64", max_step="1", initial_step="1")
    assert str(e.value) == (
        "instance 'integ': fmi2DoStep in the trial step from t = 0.0 s (H = 1 s) returned "
        "fmi2Discard and reports itself terminated: [Discard] out of fuel"
    )
    assert integ.instances[-1].saved == []


@pytest.mark.parametrize(
    "missing", ["canGetAndSetFMUstate", "canHandleVariableCommunicationStepSize"]
)
def test_a_model_without_rollback_or_variable_steps_is_refused_before_it_runs(missing):
    integ = integrator(
        can_get_set_state=missing != "canGetAndSetFMUstate",
        can_variable_step=missing == "canGetAndSetFMUstate",
    )
    with pytest.raises(InputError) as e:
        cosimulate_adaptive(_decay(integ))
    assert str(e.value) == (
        "--adaptive needs rollback and variable steps: instance 'integ' (FakeModel('FakeModel')) "
        f"does not declare {missing}"
    )
    assert integ.instances == []


def test_init_makes_the_state_from_the_parameters_before_the_initial_exchange():
    integ = FakeModel(
        inputs=["u"],
        outputs=["y"],
        parameters={"y0": 1.0},
        init=lambda u: u["y0"],
        step=lambda x, u, t, h: x + h * u["u"],
        out=lambda x, u: [x],
    )
    system = loop(integ, gain())
    system.instances[0].parameters["y0"] = 4.0
    r = cosimulate(system, "1/4", stop_time=0.5)
    assert r.signals["gain.y"].tolist() == [8.0, 12.0, 18.0]  # y = 4, 6, 9: y += h 2 y


def test_a_fake_describes_itself_to_the_system_checks():
    with pytest.raises(InputError) as e:
        System([Instance("i", integrator())], [Connection("i.u", "i.y")]).resolve()
    assert str(e.value) == "connection i.u -> i.y: source 'i.u' is an input, not an output"
    with pytest.raises(InputError) as e:
        System([Instance("g", gain(), {"k": "fast"})]).resolve()
    assert str(e.value) == "value 'fast' of 'g.k' is not a number"
    assert System([Instance("g", gain(), {"k": 3.0})]).resolve().start_inputs == ["g.u"]
    r = cosimulate(System([Instance("g", gain(), {"k": "3", "u": 2})]), "1/2", stop_time=1.0)
    assert r.signals["g.y"].tolist() == [6.0, 6.0, 6.0]  # the values given, as Reals
    assert r.metadata["system"]["instances"][0]["fmu"] == "FakeModel('FakeModel')"


def test_the_fakes_match_the_analytical_fmus_bit_for_bit(analytic_fmus):
    fmu_loop = System(
        [
            Instance("integ", analytic_fmus["integrator"], {"y0": 1.0}),
            Instance("gain", analytic_fmus["gain"], {"k": 2.0}),
        ],
        [Connection("integ.y", "gain.u"), Connection("gain.y", "integ.u")],
    )
    for scheme in ("jacobi", "gauss-seidel"):
        real = cosimulate(fmu_loop, "0.1", scheme, stop_time=1.0, record=["*.y"]).signals
        fake = cosimulate(loop(integrator(), gain()), "0.1", scheme, stop_time=1.0).signals
        for c in ("time", "integ.y", "gain.y"):
            np.testing.assert_array_equal(fake[c], real[c])


@pytest.mark.parametrize(
    "kw,message",
    [
        ({"inputs": ["u"], "outputs": ["u"]}, "FakeModel('m'): variable 'u' is declared twice"),
        (
            {"inputs": {"u": [1.0]}},
            "FakeModel('m'): start value [1.0] of 'u' is not a float, int, bool or str",
        ),
        (
            {"inputs": ["u"], "derivatives": {"du": "u"}},
            "FakeModel('m'): derivative du of u: both must be inputs",
        ),
        (
            {"inputs": ["u"], "outputs": ["y"], "feedthrough": {"y": ["v"]}},
            "FakeModel('m'): feedthrough y <- ['v']: unknown 'v'",
        ),
    ],
)
def test_a_fake_models_declarations_are_checked_when_the_system_is(kw, message):
    with pytest.raises(InputError) as e:
        System([Instance("m", FakeModel(name="m", **kw))]).resolve()
    assert str(e.value) == message


@pytest.mark.parametrize(
    "out,message",
    [
        (lambda x, u: {}, "out gave no value of output 'y'"),
        (lambda x, u: [1.0, 2.0], "out: ValueError: zip() argument 2 is longer than argument 1"),
        (lambda x, u: {"y": "high"}, "out: ValueError: could not convert string to float: 'high'"),
        (lambda x, u: {"y": 1 / 0}, "out: ZeroDivisionError: division by zero"),
    ],
)
def test_outputs_a_model_cannot_give_are_an_fmi_error(out, message):
    model = FakeModel(outputs=["y"], out=out)
    with pytest.raises(CoSimError) as e:
        cosimulate(System([Instance("m", model)]), "1/2", stop_time=1.0)
    assert str(e.value).splitlines()[0] == (
        f"instance 'm': fmi2GetReal at t = 0.0 s returned fmi2Error: [Error] {message}"
    )
