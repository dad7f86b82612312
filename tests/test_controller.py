"""The cooperative neural law: reference, networks, Eqs. (5)-(30), sampled update."""

from __future__ import annotations

import math

import numpy as np
import pytest

import plant_src.model
from controller_src import (
    ControllerParameters,
    CooperativeController,
    ReferenceGenerator,
    preset,
)
from controller_src.rvfl import input_weights
from controller_src.sampled import SampledController
from plant_src import ParameterError, forward, jacobian

P = ControllerParameters()
REF = ReferenceGenerator(P)


def test_time_law_covers_the_circle_with_continuous_speed():
    ta, T, v = P.ramp_time, P.path_duration, P.path_v_max
    assert ta == pytest.approx(80 - 2 * math.pi * 0.15 / 0.012)
    assert REF.time_law(T)[0] == pytest.approx(2 * math.pi * P.path_radius, rel=1e-12)
    assert REF.time_law(T / 2)[1] == v
    for tb in (ta, T - ta):  # continuity of s, s' at the ramp ends
        a, b = REF.time_law(tb - 1e-9), REF.time_law(tb + 1e-9)
        assert abs(a[0] - b[0]) < 1e-10 and abs(a[1] - b[1]) < 1e-8
    ts = np.linspace(0, T, 4001)
    s = np.array([REF.time_law(t)[0] for t in ts])
    ds = np.array([REF.time_law(t)[1] for t in ts])
    np.testing.assert_allclose(np.gradient(s, ts), ds, atol=2e-5)
    assert np.all(np.diff(s) >= 0)


def test_reference_derivatives_are_consistent():
    ts = np.linspace(0.01, 79.99, 3000)
    r = np.array([REF(t) for t in ts])
    i = slice(1, -1)  # central differences only
    np.testing.assert_allclose(np.gradient(r[:, 0], ts)[i], r[i, 2], atol=1e-5)  # x_d' = vx_d
    np.testing.assert_allclose(np.gradient(r[:, 3], ts)[i], r[i, 5], atol=1e-4)  # vy_d' = ay_d
    np.testing.assert_allclose(np.gradient(r[:, 6], ts)[i], r[i, 7], atol=5e-2)  # F_d' = dF_d
    np.testing.assert_allclose(np.hypot(r[:, 0] - 0.35, r[:, 1]), 0.15, atol=1e-12)
    assert REF(0.0).F_d == 0.0 and REF(2.0).F_d == P.F_max and REF(40.0).F_d == P.F_max


def test_input_weights_are_seeded_uniform_and_distinct_per_network():
    a = input_weights(6, 15, 0, 1.0, 0)
    assert a == input_weights(6, 15, 0, 1.0, 0)
    assert a != input_weights(6, 15, 1, 1.0, 0) and a != input_weights(6, 15, 0, 1.0, 1)
    w = np.array(a)
    assert w.shape == (15, 7) and np.all(np.abs(w) <= 1.0) and np.std(w) > 0.4


def meas(q=(0.06, 0.03, -0.81), dq=(0.01, -0.02, 0.03), fx=-0.3, fy=0.2, fn=9.0, dfn=1.5):
    return tuple(q) + tuple(dq) + (fx, fy, fn, dfn)


def numpy_law(c: CooperativeController, t, w, m):
    """Independent NumPy transcription of Eqs. (5)-(30) for comparison."""
    p = c.params
    r = c.reference(t)
    q, dq = np.array(m[:3]), np.array(m[3:6])
    J = np.array(jacobian(c.geometry, *q))
    pos, vel = np.array(forward(c.geometry, *q)), J @ dq
    e = np.array([r.x_d, r.y_d]) - pos[:2]
    s_t = np.array([r.vx_d, r.vy_d]) - vel[:2] + np.array([p.Lambda_tau1, p.Lambda_tau2]) * e
    delta = p.z_nom - pos[2] - r.F_d / p.Ke_nom
    ddelta = -vel[2] - r.dF_d / p.Ke_nom
    s_n = (r.dF_d - m[9]) - p.w_delta * ddelta + p.Lambda_n * ((r.F_d - m[8]) - p.w_delta * delta)
    hb = p.sigmoid_slope / 2
    xin = [
        (pos[0] - p.path_cx) / p.path_radius,
        (pos[1] - p.path_cy) / p.path_radius,
        r.vx_d / p.path_v_max,
        r.vy_d / p.path_v_max,
    ]
    x_t = np.r_[1, xin, r.vx_d / p.path_v_max, r.vy_d / p.path_v_max]
    x_n = np.r_[1, xin, m[8] / p.F_max, r.F_d / p.F_max]
    phi_t = 2 / (1 + np.exp(-2 * hb * np.array(c.D_tau) @ x_t)) - 1  # bipolar sigmoid
    phi_n = 2 / (1 + np.exp(-2 * hb * np.array(c.D_n) @ x_n)) - 1
    n = c.n_hidden
    Wt = np.column_stack([w[:n], w[n : 2 * n]])
    Wn = np.array(w[2 * n :])
    f = np.r_[Wt.T @ phi_t, Wn @ phi_n]
    lam = np.array([m[6], m[7], -m[8]])
    r_t = -p.K_tau * s_t / (np.linalg.norm(s_t) + p.eps_robust_tau)
    r_n = -p.K_n * s_n / (abs(s_n) + p.eps_robust_n)
    s = np.r_[s_t, s_n]
    U = np.diag([p.K_Dtau1, p.K_Dtau2, p.K_Dn]) @ s + f - lam - np.r_[r_t, r_n]
    u = J.T @ np.array([U[0], U[1], -U[2]])
    G = [p.Gamma_tau1, p.Gamma_tau2]
    k = [p.k_tau1, p.k_tau2]
    dWt = np.column_stack(
        [G[j] * (phi_t * s_t[j] - k[j] * np.linalg.norm(s_t) * Wt[:, j]) for j in range(2)]
    )
    dWn = p.Gamma_n * (phi_n * s_n - p.k_n * abs(s_n) * Wn)
    return u, U, s, delta, np.r_[dWt[:, 0], dWt[:, 1], dWn]


@pytest.mark.parametrize("t", [0.7, 10.0, 40.0])
def test_law_matches_independent_transcription(t):
    c = CooperativeController()
    rng = np.random.default_rng(3)
    w = list(rng.normal(scale=2.0, size=c.n_states))
    m = meas()
    out, dw = c.evaluate(t, w, m)
    u, U, s, delta, dw_ref = numpy_law(c, t, w, m)
    np.testing.assert_allclose([out.u1, out.u2, out.u3], u, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose([out.U1, out.U2, out.U3], U, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose([out.s_tau1, out.s_tau2, out.s_n], s, rtol=1e-9, atol=1e-14)
    assert out.delta == pytest.approx(delta, rel=1e-12)
    np.testing.assert_allclose(dw, dw_ref, rtol=1e-8, atol=1e-12)
    # the four components add up to U (Eq. 14)
    for i in (1, 2, 3):
        parts = sum(getattr(out, f"U_{k}{i}") for k in ("PD", "comp", "lambda", "robust"))
        assert parts == pytest.approx(getattr(out, f"U{i}"), rel=1e-12, abs=1e-15)


def test_measured_velocity_inputs_change_the_tangential_network():
    w = [0.5] * 45
    a = CooperativeController().evaluate(5.0, w, meas())[0]
    b = CooperativeController(ControllerParameters(velocity_inputs=1)).evaluate(5.0, w, meas())[0]
    assert a.U_comp1 != b.U_comp1 and a.U_comp3 == b.U_comp3


def test_sampled_step_is_explicit_euler_with_outputs_at_new_weights():
    c = CooperativeController()
    w = list(np.random.default_rng(4).normal(size=45))
    m = meas()
    H = 1e-3
    sc = SampledController(c, m, t0=2.0)
    sc.weights = list(w)
    sc.step(2.0, H)
    one_call = SampledController(c, meas(fn=5.0), t0=2.0)
    one_call.weights = list(w)
    assert one_call.step_with(2.0, H, m) == sc.outputs()  # = set_measurements(m), step
    assert one_call.get_state() == sc.get_state()
    _, dw = c.evaluate(2.0 + H, w, m)
    np.testing.assert_allclose(sc.weights, np.array(w) + H * np.array(dw), rtol=1e-12, atol=1e-15)
    assert sc.outputs() == c.evaluate(2.0 + H, sc.weights, m)[0]
    # new measurements after the step: outputs recomputed (direct feedthrough)
    before = sc.outputs()
    sc.set_measurements(meas(fn=5.0))
    assert sc.outputs().U_lambda3 == 5.0 and before.U_lambda3 == 9.0
    # get/set state restores everything
    st = sc.get_state()
    sc.step(sc.time, H)
    after = sc.outputs()
    sc.set_state(st)
    sc.step(sc.time, H)
    assert sc.outputs() == after


def test_controller_uses_no_robot_dynamics(monkeypatch):
    def forbidden(*a, **k):
        raise AssertionError("the controller called the robot's dynamic model")

    for name in (
        "evaluate",
        "derivative",
        "mass_matrix",
        "coriolis_matrix",
        "gravity",
        "outputs",
        "contact_force",
        "surface_height",
    ):
        monkeypatch.setattr(plant_src.model.RobotPlant, name, forbidden)
    c = CooperativeController()
    out, dw = c.evaluate(3.0, c.initial_state(), meas())
    assert math.isfinite(out.u1) and len(dw) == 45


def test_presets():
    assert preset("default") == ControllerParameters().as_dict()
    t1 = ControllerParameters(preset("paper-table1"))
    assert (t1.K_Dtau1, t1.Gamma_tau1, t1.Gamma_n, t1.K_Dn, t1.w_delta) == (
        1.0,
        5.0,
        0.003,
        0.002,
        1e4,
    )
    with pytest.raises(ParameterError, match="unknown preset 'nope'"):
        preset("nope")


@pytest.mark.parametrize(
    "name,value",
    [
        ("K_Dn", float("nan")),
        ("Gamma_tau1", -5.0),
        ("n_hidden", 0),
        ("Ke_nom", 0.0),
        ("n_hidden", 2.5),
    ],
)
def test_invalid_controller_parameters(name, value):
    with pytest.raises(ParameterError) as exc:
        ControllerParameters({name: value})
    assert f"'{name}'" in str(exc.value) and repr(value) in str(exc.value)


def test_law_reference_values_match_the_full_reference():
    for t in (0.0, 0.7, 1.5, 40.0, 79.2, 81.0):
        r = REF(t)
        assert REF.law_values(t) == (r.x_d, r.y_d, r.vx_d, r.vy_d, r.F_d, r.dF_d)


def _vectors():
    """Weight vectors for the norm: random at several scales and lengths, and the edge cases."""
    rng = np.random.default_rng(21)
    for n in (2, 3, 15, 30, 45):
        for scale in (1e-300, 1e-8, 1.0, 3e5, 1e300):
            for _ in range(300):
                yield list(rng.normal(scale=scale, size=n))
    for _ in range(300):  # values spread over many binades, zeros among them
        v = list(np.exp(rng.uniform(-200, 200, size=30)) * rng.choice([-1.0, 0.0, 1.0], size=30))
        yield v
    tiny, big = 5e-324, 1.7e308
    yield from (
        [0.0] * 30,
        [-0.0, 0.0, -0.0],
        [2.5],
        [-2.5],
        [],
        [1.0, 1e-140, 0.0],  # a value below 2**-450 of the largest: left to math.hypot
        [1.0, math.inf, 2.0],
        [math.nan, 1.0, -math.inf],
        [math.nan, 1.0],
        [tiny, 3 * tiny, 0.0],
        [big, big, -big],
        [1e-310, 2e-310],
    )


def test_weight_norm_is_math_hypot_bit_for_bit(monkeypatch):
    """law._norm (the compiled build's weight norms, no float boxed) is CPython's hypot."""
    from array import array

    import controller_src.law as law
    from controller_src.law import _norm

    count = 0
    for v in _vectors():
        a = array("d", [1.5, *v, -7.0])
        got, want = _norm(a, 1, len(v) + 1), math.hypot(*v)
        assert got == want or (math.isnan(got) and math.isnan(want)), v
        count += 1
    assert count > 7000
    monkeypatch.setattr(law, "_HYPOT_ALGORITHM", False)  # another Python: math.hypot itself
    assert _norm(array("d", [3.0, 4.0, 12.0]), 0, 3) == 13.0


@pytest.mark.parametrize(
    "params",
    [{}, {"velocity_inputs": 1}, {"n_hidden": 7}, {"n_hidden": 1, "velocity_inputs": 1}],
    ids=["default", "measured-velocities", "7-neurons", "1-neuron"],
)
def test_compiled_kernel_equals_the_plain_loop(params, monkeypatch):
    """The typed-array loop of the compiled build (_adapt), run as plain Python, gives the plain
    loop's numbers bit for bit; the weights as list, tuple or array('d')."""
    from array import array

    import controller_src.law as law

    c = CooperativeController(ControllerParameters(params))
    rng = np.random.default_rng(5)
    cases = [(0.0, c.initial_state(), meas())]
    for t in (0.3, 12.0, 55.0):
        w = rng.normal(scale=0.7, size=c.n_states).tolist()
        cases.append((t, w, meas(fn=float(rng.uniform(0, 40)))))
    for t, w, m in cases:
        for step in (0.0, 1e-3):
            plain = c.evaluate(t, w, m, step)
            monkeypatch.setattr(law, "_COMPILED", True)
            for weights in (list(w), tuple(w), array("d", w)):
                kernel = c.evaluate(t, weights, m, step)
                assert kernel[0] == plain[0] and kernel[1:-1] == plain[1:-1]
                assert type(kernel[-1]) is array and list(kernel[-1]) == plain[-1]
            monkeypatch.setattr(law, "_COMPILED", False)
