"""The master against small analytical FMUs with exactly known answers, and on the paper system."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from orchestration.cosim.master import cosimulate
from orchestration.cosim.plan import Extrapolation, Scheme, coupling_order
from orchestration.errors import CoSimError, InputError
from orchestration.system.model import Connection, Instance, System


def loop(fmus, k=2.0, y0=1.0, rate_i=1, rate_g=1):
    return System(
        [
            Instance("integ", fmus["integrator"], {"y0": y0}, rate_i),
            Instance("gain", fmus["gain"], {"k": k}, rate_g),
        ],
        [Connection("integ.y", "gain.u"), Connection("gain.y", "integ.u")],
    )


def hs(step, n):
    """The communication step sizes the master passes: float(t_{i+1}) - float(t_i)."""
    H = Fraction(step)
    return [float((i + 1) * H) - float(i * H) for i in range(n)]


def test_gauss_seidel_is_explicit_euler_exactly(analytic_fmus):
    k = 2.0
    r = cosimulate(loop(analytic_fmus, k), "0.1", Scheme.GAUSS_SEIDEL, stop_time=1.0)
    assert r.metadata["order"] == ["integ", "gain"]  # from the declared feedthrough
    y = r.signals["integ.y"]
    expected = [1.0]
    for h in hs("0.1", 10):
        expected.append(expected[-1] + h * (k * expected[-1]))
    np.testing.assert_array_equal(y, expected)
    np.testing.assert_array_equal(r.signals["gain.y"], k * y)  # gain sees the fresh value


def test_jacobi_has_a_one_step_delay(analytic_fmus):
    k = 2.0
    r = cosimulate(loop(analytic_fmus, k), "0.1", Scheme.JACOBI, stop_time=1.0)
    y = r.signals["integ.y"]
    h = hs("0.1", 10)
    expected = [1.0, 1.0 + h[0] * (k * 1.0)]  # first step: consistent initial values
    for i in range(1, 10):
        expected.append(expected[-1] + h[i] * (k * expected[-2]))
    np.testing.assert_array_equal(y, expected)
    # the gain's recorded output lags the integrator by one communication step
    np.testing.assert_array_equal(r.signals["gain.y"][1:], k * y[:-1])


@pytest.mark.parametrize(
    "step,stop,n",
    [
        ("0.1", 1.0, 10),
        ("1/60", 1.0, 60),
        ("0.001", 0.3, 300),
        ("1/3", 2.0, 6),
        ("0.01", 80.0, 8000),
    ],
)
def test_step_counts_and_final_time_on_awkward_grids(analytic_fmus, step, stop, n):
    r = cosimulate(
        loop(analytic_fmus),
        step,
        Scheme.GAUSS_SEIDEL,
        stop_time=stop,
        record=["integ.t", "integ.steps", "integ.last_h"],
    )
    s = r.signals
    assert len(s) == n + 1 and r.metadata["do_step_calls"] == {"integ": n, "gain": n}
    assert s["time"][-1] == stop and s["integ.t"][-1] == stop  # bit for bit
    assert s["integ.steps"][-1] == n
    H = Fraction(step)
    np.testing.assert_array_equal(s["time"], [float(i * H) for i in range(n + 1)])
    np.testing.assert_array_equal(s["integ.t"][1:], s["time"][1:])  # rows hold their own time


def test_decimation_keeps_first_and_last_row(analytic_fmus):
    r = cosimulate(loop(analytic_fmus), "0.1", stop_time=1.0, decimation=3, record=["integ.y"])
    np.testing.assert_allclose(r.signals["time"], [0, 0.3, 0.6, 0.9, 1.0])
    full = cosimulate(loop(analytic_fmus), "0.1", stop_time=1.0, record=["integ.y"]).signals
    np.testing.assert_array_equal(r.signals["integ.y"], full["integ.y"][[0, 3, 6, 9, 10]])


def test_multirate_transfer_is_held_between_the_receivers_points(analytic_fmus):
    k = 2.0
    H = Fraction(1, 10)
    r = cosimulate(loop(analytic_fmus, k, rate_i=2), "0.1", Scheme.GAUSS_SEIDEL, stop_time=1.0)
    s = r.signals
    assert r.metadata["do_step_calls"] == {"integ": 5, "gain": 10}
    y = s["integ.y"]
    # the integrator steps 2h with the gain's latest output: y(t + 2h) = (1 + 2hk) y(t)
    for m in range(5):
        h2 = float((2 * m + 2) * H) - float(2 * m * H)
        assert y[2 * m + 2] == y[2 * m] + h2 * (k * y[2 * m])
        assert y[2 * m + 1] == y[2 * m]  # held between its points
    # the gain sees the integrator's value of the newest point not after its own step end
    g = s["gain.y"]
    for n in range(1, 11):
        assert g[n] == k * y[n if n % 2 == 0 else n - 1]


def test_identical_to_a_hand_written_fmpy_loop(analytic_fmus, tmp_path):
    h = Fraction(1, 20)
    r = cosimulate(loop(analytic_fmus, 3.0, 0.5), h, Scheme.GAUSS_SEIDEL, stop_time=1.0)

    def open_(path, name):
        md = read_model_description(str(path))
        f = FMU2Slave(
            guid=md.guid,
            unzipDirectory=extract(str(path), str(tmp_path / name)),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        f.instantiate()
        return f, {v.name: v.valueReference for v in md.modelVariables}

    fi, vi = open_(analytic_fmus["integrator"], "i")
    fg, vg = open_(analytic_fmus["gain"], "g")
    for f in (fi, fg):
        f.setupExperiment(startTime=0.0, stopTime=1.0)
    fi.setReal([vi["y0"]], [0.5])
    fg.setReal([vg["k"]], [3.0])
    for f in (fi, fg):
        f.enterInitializationMode()
    fg.setReal([vg["u"]], fi.getReal([vi["y"]]))
    fi.setReal([vi["u"]], fg.getReal([vg["y"]]))
    for f in (fi, fg):
        f.exitInitializationMode()
    ys = [fi.getReal([vi["y"]])[0]]
    for n in range(20):
        t = float(n * h)
        fi.doStep(t, float((n + 1) * h) - t)
        fg.setReal([vg["u"]], fi.getReal([vi["y"]]))
        fg.doStep(t, float((n + 1) * h) - t)
        fi.setReal([vi["u"]], fg.getReal([vg["y"]]))
        ys.append(fi.getReal([vi["y"]])[0])
    for f in (fi, fg):
        f.terminate()
        f.freeInstance()
    np.testing.assert_array_equal(r.signals["integ.y"], ys)


def test_system_validation_names_the_offender(analytic_fmus):
    def bad(system, needle):
        with pytest.raises(InputError, match=needle):
            system.resolve()

    s = loop(analytic_fmus)
    s.connections.append(Connection("integ.nope", "gain.u"))
    bad(s, "unknown variable 'integ.nope'")
    s = loop(analytic_fmus)
    s.connections = [Connection("gain.u", "integ.u"), Connection("integ.y", "gain.u")]
    bad(s, "source 'gain.u' is an input, not an output")
    s = loop(analytic_fmus)
    s.connections = s.connections[:1]  # integ.u unconnected: it keeps its start value
    assert s.resolve().start_inputs == ["integ.u"]
    s = loop(analytic_fmus)
    s.instances[0].parameters["zzz"] = 1.0
    bad(s, "unknown variable 'integ.zzz'")
    s = loop(analytic_fmus)
    s.instances[1].fmu = analytic_fmus["gain"].parent / "missing.fmu"
    bad(s, "instance 'gain': FMU file .*missing.fmu' does not exist")
    s = loop(analytic_fmus)
    s.instances[0].rate = 0
    bad(s, "rate factor of instance 'integ' = 0")


@pytest.mark.parametrize(
    "step,needle",
    [
        ("0", "must be > 0"),
        ("-0.1", "must be > 0"),
        ("nan", "not a number"),
        ("0.3", "does not fit"),
        ("abc", "not a number"),
    ],
)
def test_bad_steps_are_refused(analytic_fmus, step, needle):
    with pytest.raises(InputError, match=needle):
        cosimulate(loop(analytic_fmus), step, stop_time=1.0)


def test_rate_factor_must_divide_the_grid(analytic_fmus):
    with pytest.raises(InputError, match="rate factor 3 of instance 'integ' does not divide"):
        cosimulate(loop(analytic_fmus, rate_i=3), "0.1", stop_time=1.0)


def test_failure_keeps_results_and_names_instance_call_time(analytic_fmus):
    s = loop(analytic_fmus, k=1e100)  # the loop gain overflows to inf at the third step
    with pytest.raises(CoSimError) as exc:
        cosimulate(s, "0.1", stop_time=1.0)
    msg = str(exc.value)
    assert "non-finite output" in msg and "instance '" in msg and "t = " in msg
    kept = exc.value.result.signals
    assert len(kept) == 3 and kept["time"][-1] == 0.2 and np.all(np.isfinite(kept["integ.y"]))
    assert "instance 'gain': non-finite output y after fmi2DoStep to t = 0.3 s" in msg


#: the gain's n-th call (without an initial exchange: two reads before the first step, no write
#: before the second) and the rows kept when it fails: all fail at t = 0.3 s
FAILING_CALLS = {"fmi2DoStep": (4, 4), "fmi2SetReal": (3, 4), "fmi2GetReal": (5, 3)}


@pytest.mark.parametrize("scheme", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("call", list(FAILING_CALLS))
def test_a_failing_call_of_a_step_names_its_call_and_time(analytic_fmus, monkeypatch, scheme, call):
    """The step loop checks the status of each FMI call it makes itself."""
    from orchestration.fmi.instance import FmuInstance

    nth, rows = FAILING_CALLS[call]
    made = FmuInstance._function

    def failing(self, name):
        function = made(self, name)
        if self.name != "gain" or name != call:
            return function
        n = [0]

        def counted(*args):
            n[0] += 1
            return 3 if n[0] == nth else function(*args)  # 3: fmi2Error

        return counted

    monkeypatch.setattr(FmuInstance, "_function", failing)
    with pytest.raises(CoSimError) as exc:
        cosimulate(loop(analytic_fmus), "0.1", scheme, stop_time=1.0, initial_exchange=False)
    assert (
        str(exc.value).splitlines()[0] == f"instance 'gain': {call} at t = 0.3 s returned fmi2Error"
    )
    assert exc.value.result.signals["time"].tolist() == [0.0, 0.1, 0.2, 0.3][:rows]


def test_explicit_order_is_used_and_checked(analytic_fmus):
    a = cosimulate(loop(analytic_fmus), "0.1", "gauss-seidel", stop_time=0.5, record=["integ.y"])
    b = cosimulate(
        loop(analytic_fmus),
        "0.1",
        "gauss-seidel",
        stop_time=0.5,
        record=["integ.y"],
        order=["gain", "integ"],
    )
    assert b.metadata["order"] == ["gain", "integ"]
    # gain first: it sees the integrator's old value, the integrator the gain's new output of it:
    # the same explicit Euler recurrence, one exchange later -> identical here
    np.testing.assert_array_equal(a.signals["integ.y"], b.signals["integ.y"])
    with pytest.raises(InputError, match="unknown instance 'nope'"):
        cosimulate(loop(analytic_fmus), "0.1", "gauss-seidel", stop_time=0.5, order=["nope"])
    assert coupling_order(loop(analytic_fmus).resolve()) == ["integ", "gain"]


def test_parse_step_is_exact():
    from orchestration.cosim.grid import parse_step

    assert parse_step("0.001") == Fraction(1, 1000)
    assert parse_step("1/60") == Fraction(1, 60)
    assert parse_step(1 / 60) == Fraction(1, 60)  # the float nearest to 1/60
    assert parse_step(1e-3) == Fraction(1, 1000)
    assert parse_step(Fraction(3, 7)) == Fraction(3, 7)


def _final_error(fmus, step, scheme, k):
    """|y(1) - e^-1| of y' = -y closed through the integrator-gain loop, extrapolation order k."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = cosimulate(
            loop(fmus, k=-1.0), step, scheme, stop_time=1.0, extrapolation=k, record=["integ.y"]
        )
    # k >= 1 in this loop with direct feedthrough (the gain) is warned about
    assert any("direct feedthrough" in str(w.message) for w in caught) == (k > 0)
    return abs(r.signals["integ.y"][-1] - np.exp(-1.0))


@pytest.mark.parametrize("k", [0, 1])
def test_gauss_seidel_global_error_falls_as_H_to_the_k_plus_1(analytic_fmus, k):
    steps = ["1/10", "1/20", "1/40", "1/80"]
    errs = [_final_error(analytic_fmus, h, "gauss-seidel", k) for h in steps]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 0.8 * (k + 1)) & (orders < 1.2 * (k + 1))), (errs, orders)


def test_quadratic_extrapolation_and_jacobi_orders_are_reported(analytic_fmus):
    """What k = 2 and Jacobi reach (reported in the README): k = 2 is second order here, because
    its first two steps have no history yet (hold, then linear) and their local errors dominate;
    Jacobi stays first order for every k (the receiving FMU lags one step behind its source)."""
    steps = ["1/20", "1/40", "1/80"]
    gs2 = [_final_error(analytic_fmus, h, "gauss-seidel", 2) for h in steps]
    o_gs2 = np.log2(np.array(gs2[:-1]) / np.array(gs2[1:]))
    assert np.all((o_gs2 > 1.6) & (o_gs2 < 2.4)), o_gs2
    for k in (0, 1, 2):
        ja = [_final_error(analytic_fmus, h, "jacobi", k) for h in steps]
        o = np.log2(np.array(ja[:-1]) / np.array(ja[1:]))
        assert np.all((o > 0.8) & (o < 1.2)), (k, o)


def test_extrapolation_needs_rate_ports(analytic_fmus):
    s = loop(analytic_fmus)
    s.connections = [
        Connection("integ.y", "gain.u", extrapolation=1),
        Connection("gain.y", "integ.u"),
    ]
    with pytest.raises(InputError, match="input 'gain.u' has 0 input-rate port"):
        cosimulate(s, "0.1", stop_time=1.0)
    # the run's default is lowered where an input has no rate port, with a note
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = cosimulate(
            loop(analytic_fmus), "0.1", stop_time=1.0, extrapolation=Extrapolation.LINEAR
        )
    texts = [str(w.message) for w in caught]
    assert any("lowered to what the inputs' rate ports allow for gain.u" in t for t in texts)
    assert any("gain.y -> integ.u is extrapolated (order 1)" in t for t in texts)
    assert r.metadata["extrapolation"] == {"gain.u": 0, "integ.u": 1}
    assert r.metadata["warnings"] == texts
