"""Physics of the plant: kinematics, dynamics terms, contact, friction, integrator."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controller_src.parameters import ControllerParameters
from plant_src import (
    ROS2,
    ROS34PW2,
    ParameterError,
    PlantParameters,
    ReachError,
    RobotPlant,
    RosenbrockIntegrator,
    forward,
    inverse,
    jacobian,
)
from plant_src.kinematics import jacobian_dot_qdot

RNG = np.random.default_rng(1)
PLANT = RobotPlant()
GEOM = PLANT.geometry


def workspace_samples(n=200):
    """Joint angles over the Scorbot's travel (shoulder -35..130 deg, elbow -130..130 deg)."""
    return np.column_stack(
        [RNG.uniform(-2.5, 2.5, n), RNG.uniform(-0.6, 2.2, n), RNG.uniform(-2.25, 2.25, n)]
    )


def test_documented_values_at_start_pose():
    # start pose of the path started at theta0 = 0 (docs/model.md 4.4), and M and G there from
    # the lumped terms of docs/model.md 2.2 with the parameters of 2.3, derived independently
    q0 = inverse(GEOM, 0.5, 0.0, 0.10)
    np.testing.assert_allclose(q0, [0.0, 0.02472, -0.79350], atol=5e-6)
    np.testing.assert_allclose(
        PLANT.mass_matrix(q0),
        [[0.19525, 0, 0], [0, 0.13974, 0.04416], [0, 0.04416, 0.02556]],
        atol=5e-6,
    )
    np.testing.assert_allclose(PLANT.gravity(q0), [0, 4.9749, 0.8461], atol=5e-5)


def test_mass_matrix_symmetric_positive_definite_over_workspace():
    for q in workspace_samples():
        M = np.array(PLANT.mass_matrix(q))
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 1e-4, q


def test_Mdot_minus_2C_is_skew_symmetric():
    eps = 1e-6
    for q in workspace_samples(50):
        qd = RNG.normal(size=3)
        Mdot = sum(
            (np.array(PLANT.mass_matrix(q + eps * e)) - np.array(PLANT.mass_matrix(q - eps * e)))
            / (2 * eps)
            * qd[i]
            for i, e in enumerate(np.eye(3))
        )
        N = Mdot - 2 * np.array(PLANT.coriolis_matrix(q, qd))
        assert np.max(np.abs(N + N.T)) < 1e-8, q
        assert np.max(np.abs(N)) > 1e-4  # not trivially zero


def test_jacobian_matches_finite_differences():
    eps = 1e-7
    for q in workspace_samples(50):
        J = np.array(jacobian(GEOM, *q))
        Jfd = np.column_stack(
            [
                (np.array(forward(GEOM, *(q + eps * e))) - np.array(forward(GEOM, *(q - eps * e))))
                / (2 * eps)
                for e in np.eye(3)
            ]
        )
        np.testing.assert_allclose(J, Jfd, atol=1e-8)


def test_jacobian_dot_qdot_matches_finite_differences():
    eps = 1e-6
    for q in workspace_samples(20):
        qd = RNG.normal(size=3)
        fd = (
            (np.array(jacobian(GEOM, *(q + eps * qd))) - np.array(jacobian(GEOM, *(q - eps * qd))))
            / (2 * eps)
            @ qd
        )
        np.testing.assert_allclose(jacobian_dot_qdot(GEOM, q, qd), fd, atol=1e-7)


def test_inverse_kinematics_round_trip():
    for th in np.linspace(0, 2 * np.pi, 37):
        p = (0.35 + 0.15 * np.cos(th), 0.15 * np.sin(th), 0.10)
        q = inverse(GEOM, *p)
        assert q[2] < 0  # elbow up
        np.testing.assert_allclose(forward(GEOM, *q), p, atol=1e-12)
    # elbow-up poses with the tool in front of the column (r > 0)
    for q in np.column_stack(
        [RNG.uniform(-2.5, 2.5, 100), RNG.uniform(-0.5, 1.0, 100), RNG.uniform(-2.2, -0.1, 100)]
    ):
        if (
            math.hypot(*forward(GEOM, *q)[:2]) < 0.02
            or np.cos(q[1]) * GEOM.l2 + GEOM.l1 + (GEOM.l3 + GEOM.d5) * np.cos(q[1] + q[2]) <= 0.02
        ):
            continue  # tool on or behind the column axis: IK returns the mirrored pose
        np.testing.assert_allclose(inverse(GEOM, *forward(GEOM, *q)), q, atol=1e-9)


def test_inverse_kinematics_out_of_reach_names_point():
    with pytest.raises(ReachError, match=r"out of reach"):
        inverse(GEOM, 0.9, 0.0, 0.1)
    with pytest.raises(ReachError, match="column axis"):
        inverse(GEOM, 0.0, 0.0, 0.1)


def test_derivative_equals_terms_of_equation_1():
    plant = RobotPlant(PlantParameters(disturbance_amplitude=0.05))
    for q in workspace_samples(20):
        x = list(q) + list(RNG.normal(scale=0.2, size=3))
        u = RNG.normal(size=3)
        t = 1.3
        q, qd = np.array(x[:3]), np.array(x[3:])
        o = plant.outputs(t, x)
        lam = np.array([o.F_x, o.F_y, o.F_n])
        J = np.array(jacobian(plant.geometry, *q))
        rhs = (
            u
            + J.T @ lam
            - np.array(plant.coriolis_matrix(q, qd)) @ qd
            - np.array(plant.joint_friction(qd))
            - np.array(plant.gravity(q))
            - np.array(plant.disturbance(t))
        )
        qdd = np.linalg.solve(np.array(plant.mass_matrix(q)), rhs)
        np.testing.assert_allclose(
            plant.derivative(t, x, u), np.r_[qd, qdd], rtol=1e-10, atol=1e-10
        )


def state_at(x, y, depth):
    """State with the tool at (x, y), ``depth`` m below the plane z0, moving with joint rates 0.1."""
    q = inverse(GEOM, x, y, PLANT.params.z0 - depth)
    return list(q) + [0.1, -0.05, 0.08]


def test_normal_force_is_stiffness_times_penetration():
    p = PLANT.params
    for depth in (1e-4, 1e-3, 2e-3):
        o = PLANT.outputs(0.0, state_at(0.45, 0.05, depth))
        assert o.F_n == pytest.approx(p.Ke * depth, rel=1e-9)
        assert o.penetration == pytest.approx(depth, rel=1e-9)
    assert PLANT.outputs(0.0, state_at(0.45, 0.05, -1e-4)).F_n == 0.0  # no contact: no force
    # in the defect (x <= defect_x) the surface is defect_depth lower
    o = PLANT.outputs(0.0, state_at(0.21, 0.0, 1.5e-3))
    assert o.z_s == pytest.approx(p.z0 - p.defect_depth)
    assert o.F_n == pytest.approx(p.Ke * 0.5e-3, rel=1e-6)


def test_surface_defect_profile_is_continuous_and_monotone():
    p = PLANT.params
    xs = np.linspace(p.defect_x - 0.01, p.defect_x + p.defect_edge_width + 0.01, 2001)
    z = np.array([PLANT.surface_height(x, 0.0) for x in xs])
    assert z[0] == pytest.approx(p.z0 - p.defect_depth) and z[-1] == pytest.approx(p.z0)
    assert np.all(np.diff(z) >= -1e-15) and np.max(np.abs(np.diff(z))) < 1e-5
    lin = RobotPlant(PlantParameters(defect_edge_shape=1))
    xm = p.defect_x + 0.5 * p.defect_edge_width
    assert lin.surface_height(xm, 0.0) == pytest.approx(p.z0 - 0.5 * p.defect_depth)


def test_friction_opposes_sliding():
    p = PLANT.params
    for q1d in (0.05, -0.05):
        x = state_at(0.40, -0.05, 1e-3)
        x[3:] = [q1d, 0.02, -0.03]
        o = PLANT.outputs(0.0, x)
        ft = np.array([o.F_x, o.F_y])
        v = np.array([o.vx_D, o.vy_D])
        assert ft @ v < 0
        np.testing.assert_allclose(ft / np.linalg.norm(ft), -v / np.linalg.norm(v), atol=1e-12)
        assert np.linalg.norm(ft) == pytest.approx(p.mu * o.F_n, rel=1e-4)  # |v| >> eps_v


def frictionless_free_plant():
    return RobotPlant(PlantParameters(b1=0, b2=0, b3=0, fc1=0, fc2=0, fc3=0, mu=0, z0=-1.0))


@pytest.mark.parametrize("tol", [1e-9, 0.0])
def test_energy_is_conserved_without_friction_and_contact(tol):
    plant = frictionless_free_plant()
    x0 = (0.2, 0.6, -1.2, 0.8, -0.5, 0.7)
    integ = RosenbrockIntegrator(plant, max_step=2e-4, tolerance=tol)
    x = x0
    energies = [plant.energy(x)]
    for n in range(200):
        x = integ.advance(x, n * 5e-3, (n + 1) * 5e-3, (0.0, 0.0, 0.0))
        energies.append(plant.energy(x))
    drift = np.max(np.abs(np.array(energies) - energies[0]))
    assert drift < 1e-6 * max(1.0, abs(energies[0]))
    # and the motion is not trivial: kinetic energy changed by far more than the drift
    assert np.ptp(energies) < 1e-6 and abs(x[1] - x0[1]) > 0.1


def exact(plant, x, t0, t1, u):
    sol = solve_ivp(
        lambda t, y: plant.derivative(t, y.tolist(), u),
        (t0, t1),
        x,
        method="Radau",
        rtol=1e-12,
        atol=1e-14,
    )
    return sol.y[:, -1]


@pytest.mark.parametrize("method,order", [(ROS2, 2), (ROS34PW2, 3)])
def test_integrator_observed_order_on_free_motion(method, order):
    # smooth, non-stiff variant (viscous friction only, no contact: contact onset is a kink) so the
    # classical order is observable
    plant = RobotPlant(PlantParameters(fc1=0, fc2=0, fc3=0, mu=0, z0=-1.0))
    x = list(inverse(GEOM, 0.45, 0.05, 0.099)) + [0.3, -0.2, 0.4]
    u = (0.1, 4.0, 1.0)
    ref = exact(plant, x, 0.0, 0.04, u)
    errs = []
    for h in (4e-3, 2e-3, 1e-3):
        y = RosenbrockIntegrator(plant, h, method, tolerance=0.0).advance(x, 0.0, 0.04, u)
        errs.append(np.max(np.abs(np.array(y) - ref)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 0.8 * order) & (orders < 1.2 * order)), orders


def test_integrator_lands_on_interval_end_and_counts_substeps():
    plant = RobotPlant()
    integ = RosenbrockIntegrator(plant, max_step=1e-4, tolerance=0.0)
    x = plant.initial_state()
    integ.advance(x, 0.1, 0.1 + 1e-3, (0.0, 4.9, 0.85))
    assert integ.steps_taken == 10
    integ.advance(x, 0.2, 0.2 + 3.5e-4, (0.0, 4.9, 0.85))
    assert integ.steps_taken == 14
    integ.advance(x, 20.0, 20.001, (0.0, 4.9, 0.85))  # 20.001 - 20.0 > 1e-3 by rounding only
    assert integ.steps_taken == 24


def test_adaptive_integrator_error_is_controlled():
    plant = RobotPlant()
    x = state_at(0.45, 0.05, 1e-3)
    x[3:] = [0.03, -0.02, 0.04]
    u = (0.1, 4.0, 1.0)
    ref = exact(plant, x, 0.0, 0.02, u)
    errs = {}
    for tol in (1e-6, 1e-8):
        integ = RosenbrockIntegrator(plant, max_step=1e-3, tolerance=tol)
        y = x
        for n in range(20):
            y = integ.advance(y, n * 1e-3, (n + 1) * 1e-3, u)
        errs[tol] = np.max(np.abs(np.array(y[:3]) - ref[:3]))
        assert errs[tol] < 20 * tol
    assert errs[1e-8] < errs[1e-6]


@pytest.mark.parametrize("quadratic", [False, True])
def test_input_polynomial_matches_exact_solution(quadratic):
    plant = RobotPlant()
    x = state_at(0.45, 0.05, 1e-3)
    u0, du = np.array([0.1, 4.0, 1.0]), np.array([2.0, -3.0, 1.5])
    ddu = np.array([-300.0, 200.0, 100.0]) if quadratic else np.zeros(3)
    sol = solve_ivp(
        lambda t, y: plant.derivative(t, y.tolist(), tuple(u0 + du * t + ddu * t * t / 2)),
        (0, 0.01),
        x,
        method="Radau",
        rtol=1e-12,
        atol=1e-14,
    )
    integ = RosenbrockIntegrator(plant, 1e-3, tolerance=1e-10)
    y = integ.advance(x, 0.0, 0.01, tuple(u0), tuple(du), tuple(ddu))
    y_lower = integ.advance(x, 0.0, 0.01, tuple(u0), tuple(du) if quadratic else (0, 0, 0))
    assert np.max(np.abs(np.array(y) - sol.y[:, -1])) < 1e-8
    assert np.max(np.abs(np.array(y_lower) - sol.y[:, -1])) > 1e-7


@pytest.mark.parametrize(
    "name,value",
    [("Ke", -1.0), ("m2", 0.0), ("mu", float("nan")), ("max_internal_step", 0.0), ("lc2", 0.5)],
)
def test_invalid_parameters_name_parameter_and_value(name, value):
    with pytest.raises(ParameterError) as exc:
        PlantParameters({name: value})
    assert f"'{name}'" in str(exc.value) and repr(value) in str(exc.value)


def test_runtime_models_need_no_numpy():
    code = (
        "import sys, plant_src, controller_src, controller_src.sampled\n"
        "from plant_src import RobotPlant, RosenbrockIntegrator\n"
        "p = RobotPlant(); x = RosenbrockIntegrator(p).advance(p.initial_state(), 0, 1e-3, (0, 5, 1))\n"
        "c = controller_src.CooperativeController(); c.evaluate(0.5, c.initial_state(), "
        "p.outputs(0, x)[10:16] + (0, 0, 1, 0))\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('numpy', 'scipy')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_unrolled_four_stage_step_equals_the_generic_one():
    plant = RobotPlant(PlantParameters(disturbance_amplitude=0.05))
    for x, du in (
        (state_at(0.45, 0.05, 1e-3), (0.0, 0.0, 0.0)),
        (state_at(0.21, -0.02, 1.2e-3), (1.0, -2.0, 0.5)),
    ):  # in the defect's edge too
        x[3:] = [0.03, -0.02, 0.04]
        for tol in (1e-7, 0.0):
            a = RosenbrockIntegrator(plant, 1e-3, ROS34PW2, tol)
            b = RosenbrockIntegrator(plant, 1e-3, ROS34PW2, tol)
            b._step = b._step_generic
            u = (0.1, 4.0, 1.0)
            ya = a.advance(x, 2.0, 2.01, u, du, (30.0, -20.0, 5.0))
            yb = b.advance(x, 2.0, 2.01, u, du, (30.0, -20.0, 5.0))
            np.testing.assert_allclose(ya, yb, rtol=1e-10, atol=1e-12)  # sums associate differently
            assert a.steps_taken == b.steps_taken


@pytest.mark.parametrize("cls", [PlantParameters, ControllerParameters])
def test_parameter_annotations_are_the_declarations(cls):
    # the class annotations tell mypy the attributes ParameterSet sets from SPECS: the same names,
    # in the same order, each of its declared kind (an added parameter without one fails here)
    declared = [(p.name, p.kind.__name__) for p in cls.SPECS]
    assert list(cls.__annotations__.items()) == declared
    values = cls()
    assert all(type(getattr(values, name)).__name__ == kind for name, kind in declared)
