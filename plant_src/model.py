"""Robot arm on a compliant, uneven surface with friction: continuous-time model (plain floats).

State  x = (q1, q2, q3, q1', q2', q3')                       rad, rad/s
Input  u = (u1, u2, u3)                                      N m (joint moments, paper Fig. 4)

Dynamics (paper Eq. 1 in joint space, docs/model.md 2):

    M(q) q'' + C(q, q') q' + F(q') + G(q) + tau_d(t) = u + J(q)^T lambda

with lambda = (F_x, F_y, F_n) the force of the environment on the tool tip D in the base frame:

    F_n = Ke * max(z_s(x_D, y_D) - z_D, 0)                    unilateral linear spring (Pe = 1/Ke)
    (F_x, F_y) = -mu F_n v_t / sqrt(|v_t|^2 + eps_v^2)        smoothed Coulomb friction, v_t = (x_D', y_D')
    z_s(x, y) = z0 - defect_depth * w(x)                      nominal plane with a depression

The normal is taken as +z0 everywhere (the defect's slopes are <= 0.11).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from plant_src import _tuples
from plant_src.kinematics import Geometry, inverse
from plant_src.parameters import Parameter, ParameterError, ParameterSet, Port

__all__ = [
    "PlantParameters",
    "RobotPlant",
    "PlantOutputs",
    "OUTPUT_NAMES",
    "STATE_NAMES",
    "INPUT_PORTS",
    "OUTPUT_PORTS",
    "EDGE_COSINE",
    "EDGE_LINEAR",
]

EDGE_COSINE = 0
EDGE_LINEAR = 1

_P = Parameter
PLANT_SPECS: tuple[Parameter, ...] = (
    # geometry (Scorbot-ER 4u DH table, docs/model.md 1.1)
    _P("d1", 0.349, "m", "O0E: height of the shoulder axis above the base plane"),
    _P("l1", 0.016, "m", "EA: shoulder offset from the column axis", "nonnegative"),
    _P("l2", 0.221, "m", "AB: upper arm length", "positive"),
    _P("l3", 0.221, "m", "BC: forearm length", "positive"),
    _P("d5", 0.145, "m", "CD: wrist-to-tool length, collinear with BC", "nonnegative"),
    # inertia (docs/model.md 2.3, assumed Scorbot-like)
    _P("I1", 0.05, "kg.m2", "moment of inertia of the column about z0", "nonnegative"),
    _P("m2", 2.0, "kg", "mass of link AB", "positive"),
    _P("lc2", 0.10, "m", "centre of mass of AB, distance from A", "nonnegative"),
    _P(
        "I2",
        2.0 * 0.221**2 / 12.0,
        "kg.m2",
        "central transverse inertia of AB (m2 l2^2/12)",
        "nonnegative",
    ),
    _P("m3", 1.0, "kg", "mass of link BCD (forearm, wrist, gripper)", "positive"),
    _P("lc3", 0.12, "m", "centre of mass of BD, distance from B", "nonnegative"),
    _P(
        "I3",
        1.0 * 0.366**2 / 12.0,
        "kg.m2",
        "central transverse inertia of BD (m3 L3^2/12)",
        "nonnegative",
    ),
    _P("g", 9.81, "m/s2", "gravitational acceleration along -z0", "nonnegative"),
    # joint friction F(q') = b q' + fc tanh(q'/eps_q)
    _P("b1", 0.5, "N.m.s/rad", "viscous friction of joint 1 (a9)", "nonnegative"),
    _P("b2", 0.5, "N.m.s/rad", "viscous friction of joint 2 (a10)", "nonnegative"),
    _P("b3", 0.5, "N.m.s/rad", "viscous friction of joint 3 (a11)", "nonnegative"),
    _P("fc1", 0.3, "N.m", "Coulomb friction of joint 1 (a12)", "nonnegative"),
    _P("fc2", 0.3, "N.m", "Coulomb friction of joint 2 (a13)", "nonnegative"),
    _P("fc3", 0.3, "N.m", "Coulomb friction of joint 3 (a14)", "nonnegative"),
    _P(
        "eps_q",
        1e-3,
        "rad/s",
        "velocity scale of the smoothed joint Coulomb friction tanh(q'/eps_q)",
        "positive",
    ),
    # environment (docs/model.md 3)
    _P("z0", 0.10, "m", "height of the nominal (undisturbed) surface plane"),
    _P(
        "Ke",
        1.0e4,
        "N/m",
        "surface stiffness Ke = 1/Pe (paper Section 6: Pe = 1e-4 m/N)",
        "positive",
        assumed=False,
    ),
    _P("mu", 0.1, "1", "coefficient of dry friction between tool and surface", "nonnegative"),
    _P("eps_v", 1e-4, "m/s", "velocity scale of the smoothed surface friction", "positive"),
    _P(
        "defect_depth",
        0.001,
        "m",
        "depth h of the depression (paper Section 6: 0.001 m)",
        "nonnegative",
        assumed=False,
    ),
    _P(
        "defect_x",
        0.215,
        "m",
        "x at which the depression starts to rise (full depth for x <= defect_x)",
    ),
    _P("defect_edge_width", 0.015, "m", "width in x of the depression's edge", "nonnegative"),
    _P(
        "defect_edge_shape",
        EDGE_COSINE,
        "1",
        "edge profile: 0 = half cosine, 1 = linear ramp",
        kind=int,
        minimum=0,
        maximum=1,
    ),
    # bounded joint disturbance tau_d,i = A sin(omega t + i) (paper Psi, Eq. 1), off by default
    _P(
        "disturbance_amplitude",
        0.0,
        "N.m",
        "amplitude A of the joint disturbance (0 = off)",
        "nonnegative",
    ),
    _P(
        "disturbance_frequency",
        0.5,
        "rad/s",
        "angular frequency omega of the joint disturbance",
        "nonnegative",
    ),
    # initial state; defaults = inverse kinematics of the default path start (theta0 = 0.2 rad) onto
    # the surface, as the paper scenario derives them (tests/test_scenario.py checks the agreement)
    _P("q1_0", 0.0598876586058459, "rad", "initial angle of joint 1"),
    _P("q2_0", 0.034174698257177505, "rad", "initial angle of joint 2"),
    _P("q3_0", -0.8109165015329333, "rad", "initial angle of joint 3"),
    _P("dq1_0", 0.0, "rad/s", "initial velocity of joint 1"),
    _P("dq2_0", 0.0, "rad/s", "initial velocity of joint 2"),
    _P("dq3_0", 0.0, "rad/s", "initial velocity of joint 3"),
    # integrator
    # at least the integrator's smallest step (RosenbrockIntegrator.MIN_STEP): below it no step
    # can be taken, and a step that time cannot resolve would never end the doStep
    _P(
        "max_internal_step",
        1e-3,
        "s",
        "largest internal step of the plant integrator",
        "positive",
        minimum=1e-8,
    ),
    _P(
        "internal_tolerance",
        1e-7,
        "rad",
        "error tolerance of the adaptive internal steps on q (100x on q' in rad/s); 0 = fixed steps",
        "nonnegative",
    ),
    _P(
        "integrator_method",
        1,
        "1",
        "internal integrator: 0 = ROS2 (order 2), 1 = ROS34PW2 (order 3)",
        kind=int,
        minimum=0,
        maximum=1,
    ),
)


class PlantParameters(ParameterSet):
    """All plant parameters; defaults as in docs/model.md (assumed unless the paper gives them)."""

    SPECS = PLANT_SPECS
    OWNER = "plant"

    # the values, for type checkers: one attribute per declaration in SPECS, of its kind (tested)
    d1: float
    l1: float
    l2: float
    l3: float
    d5: float
    I1: float
    m2: float
    lc2: float
    I2: float
    m3: float
    lc3: float
    I3: float
    g: float
    b1: float
    b2: float
    b3: float
    fc1: float
    fc2: float
    fc3: float
    eps_q: float
    z0: float
    Ke: float
    mu: float
    eps_v: float
    defect_depth: float
    defect_x: float
    defect_edge_width: float
    defect_edge_shape: int
    disturbance_amplitude: float
    disturbance_frequency: float
    q1_0: float
    q2_0: float
    q3_0: float
    dq1_0: float
    dq2_0: float
    dq3_0: float
    max_internal_step: float
    internal_tolerance: float
    integrator_method: int

    def _check_consistency(self) -> None:
        if self.lc2 > self.l2:
            raise ParameterError(
                f"plant parameter 'lc2' = {self.lc2!r} exceeds l2 = {self.l2!r}", "lc2", self.lc2
            )
        if self.lc3 > self.l3 + self.d5:
            raise ParameterError(
                f"plant parameter 'lc3' = {self.lc3!r} exceeds l3 + d5 = {self.l3 + self.d5!r}",
                "lc3",
                self.lc3,
            )

    @property
    def geometry(self) -> Geometry:
        return Geometry(self.d1, self.l1, self.l2, self.l3, self.d5)


STATE_NAMES = ("q1", "q2", "q3", "dq1", "dq2", "dq3")

INPUT_PORTS = (
    (
        Port("u1", "N.m", "input moment of joint 1 (column)"),
        Port("u2", "N.m", "input moment of joint 2 (shoulder)"),
        Port("u3", "N.m", "input moment of joint 3 (elbow)"),
    )
    + tuple(
        Port(
            f"du{i}",
            "N.m/s",
            f"rate of u{i} over the communication step (input extrapolation; 0 holds u{i})",
            derivative_of=f"u{i}",
        )
        for i in (1, 2, 3)
    )
    + tuple(
        Port(
            f"ddu{i}",
            "N.m/s2",
            f"second derivative of u{i} over the communication step "
            f"(input extrapolation; default 0)",
            derivative_of=f"du{i}",
        )
        for i in (1, 2, 3)
    )
)

#: the plant's outputs, declared once: PlantOutputs and OUTPUT_NAMES follow from them
OUTPUT_PORTS = (
    Port("x_D", "m", "x of the tool tip D, base frame"),
    Port("y_D", "m", "y of the tool tip D, base frame"),
    Port("z_D", "m", "z of the tool tip D, base frame"),
    Port("vx_D", "m/s", "x velocity of D"),
    Port("vy_D", "m/s", "y velocity of D"),
    Port("vz_D", "m/s", "z velocity of D"),
    Port("F_x", "N", "x force of the surface on D (friction; force sensor, base frame)"),
    Port("F_y", "N", "y force of the surface on D (friction; force sensor, base frame)"),
    Port("F_n", "N", "normal contact force of the surface on D (along +z0)"),
    Port("dF_n", "N/s", "rate of the normal contact force"),
    Port("q1", "rad", "angle of joint 1"),
    Port("q2", "rad", "angle of joint 2"),
    Port("q3", "rad", "angle of joint 3"),
    Port("dq1", "rad/s", "velocity of joint 1"),
    Port("dq2", "rad/s", "velocity of joint 2"),
    Port("dq3", "rad/s", "velocity of joint 3"),
    Port("z_s", "m", "true surface height under D"),
    Port("penetration", "m", "z_s - z_D: surface deformation while in contact (negative: gap)"),
)

#: Plant outputs (what sensors measure), SI units: one field per port of OUTPUT_PORTS, in order
PlantOutputs = NamedTuple(  # type: ignore[misc]  # mypy cannot follow fields from OUTPUT_PORTS
    "PlantOutputs", [(p.name, float) for p in OUTPUT_PORTS]
)
PlantOutputs.__doc__ = "Plant outputs (what sensors measure), SI units: the fields of OUTPUT_PORTS."

OUTPUT_NAMES = PlantOutputs._fields


class RobotPlant:
    """The robot-surface model in continuous-time form.

    Methods return plain tuples; no NumPy is used, so the code runs inside an FMU in any host.
    """

    def __init__(self, params: PlantParameters | None = None) -> None:
        p = params if params is not None else PlantParameters()
        self.params = p
        self.geometry = p.geometry
        L3 = p.l3 + p.d5
        self._L3 = L3
        # lumped dynamic parameters a1..a8 (docs/model.md 2.2)
        self.a = (
            p.I1 + (p.m2 + p.m3) * p.l1**2,
            p.m2 * p.lc2**2 + p.I2 + p.m3 * p.l2**2,
            p.m3 * p.lc3**2 + p.I3,
            p.m3 * p.l2 * p.lc3,
            p.l1 * (p.m2 * p.lc2 + p.m3 * p.l2),
            p.m3 * p.l1 * p.lc3,
            (p.m2 * p.lc2 + p.m3 * p.l2) * p.g,
            p.m3 * p.lc3 * p.g,
        )
        a1, a2, a3, a4, a5, a6, a7, a8 = self.a
        x_flat = p.defect_x + p.defect_edge_width  # the surface is flat (z0) from here on
        # constants of the hot paths, each tuple unpacked at once (attribute look-ups cost in
        # CPython; the compiled build holds them as C values)
        self._k = (
            a1,
            a2,
            a3,
            a4,
            a5,
            a6,
            a7,
            a8,
            p.l1,
            p.l2,
            L3,
            p.d1,
            p.b1,
            p.b2,
            p.b3,
            p.fc1,
            p.fc2,
            p.fc3,
            p.eps_q,
            p.Ke,
            p.mu,
            p.eps_v,
            x_flat,
            p.z0,
            p.disturbance_amplitude != 0.0,
        )
        # of outputs and _contact
        self._kg = (p.l1, p.l2, L3, p.d1)
        self._kc = (p.Ke, p.mu, p.eps_v, x_flat, p.z0)
        # of _surface
        self._ks = (
            p.z0,
            p.defect_depth,
            p.defect_x,
            x_flat,
            p.defect_edge_width,
            p.defect_edge_shape == EDGE_LINEAR,
        )
        #: the Jacobian terms of the last ``_evaluate`` with ``jacobians`` (see there)
        self._jac = (0.0,) * 12

    # ----------------------------------------------------------------- initial state
    def initial_state(self) -> tuple[float, ...]:
        p = self.params
        return (p.q1_0, p.q2_0, p.q3_0, p.dq1_0, p.dq2_0, p.dq3_0)

    def pose_on_surface(self, x: float, y: float) -> tuple[float, float, float]:
        """Joint angles that put D on the undeformed true surface above (x, y) (zero force)."""
        return inverse(self.geometry, x, y, self.surface_height(x, y))

    # ----------------------------------------------------------------- surface
    def surface_height(self, x: float, y: float) -> float:
        """True surface height z_s(x, y), m."""
        return self._surface(x)[0]

    def _surface(self, x: float) -> tuple[float, float]:
        """(z_s, dz_s/dx) at x."""
        z0, h, xa, x_flat, wd, linear = self._ks
        if x <= xa:
            return z0 - h, 0.0
        if x >= x_flat:
            return z0, 0.0
        if linear:
            return z0 - h * (1.0 - (x - xa) / wd), h / wd
        arg = math.pi * (x - xa) / wd
        return z0 - 0.5 * h * (1.0 + math.cos(arg)), 0.5 * h * math.pi / wd * math.sin(arg)

    # ----------------------------------------------------------------- terms of Eq. (1)
    def mass_matrix(self, q: tuple[float, float, float]) -> tuple[tuple[float, ...], ...]:
        """Inertia matrix M(q), kg m^2 (M12 = M13 = 0: vertical first axis)."""
        a1, a2, a3, a4, a5, a6, _, _ = self.a
        c2, c3, c23 = math.cos(q[1]), math.cos(q[2]), math.cos(q[1] + q[2])
        m11 = a1 + a2 * c2 * c2 + a3 * c23 * c23 + 2 * a4 * c2 * c23 + 2 * a5 * c2 + 2 * a6 * c23
        m22 = a2 + a3 + 2 * a4 * c3
        m23 = a3 + a4 * c3
        return ((m11, 0.0, 0.0), (0.0, m22, m23), (0.0, m23, a3))

    def coriolis_matrix(self, q, qd) -> tuple[tuple[float, ...], ...]:
        """Coriolis/centrifugal matrix C(q, q') (Christoffel symbols of the first kind), kg m^2/s."""
        _, a2, a3, a4, a5, a6, _, _ = self.a
        s2, c2 = math.sin(q[1]), math.cos(q[1])
        s3 = math.sin(q[2])
        s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
        h12 = -(a2 * s2 * c2 + a3 * s23 * c23 + a4 * (s2 * c23 + c2 * s23) + a5 * s2 + a6 * s23)
        h13 = -(a3 * c23 + a4 * c2 + a6) * s23
        w1, w2, w3 = qd
        return (
            (h12 * w2 + h13 * w3, h12 * w1, h13 * w1),
            (-h12 * w1, -a4 * s3 * w3, -a4 * s3 * (w2 + w3)),
            (-h13 * w1, a4 * s3 * w2, 0.0),
        )

    def gravity(self, q) -> tuple[float, float, float]:
        """Gravity moments G(q), N m."""
        a7, a8 = self.a[6], self.a[7]
        c23 = math.cos(q[1] + q[2])
        return (0.0, a7 * math.cos(q[1]) + a8 * c23, a8 * c23)

    def joint_friction(self, qd) -> tuple[float, float, float]:
        """Joint friction F(q') = b q' + fc tanh(q'/eps_q), N m."""
        p = self.params
        e = p.eps_q
        return (
            p.b1 * qd[0] + p.fc1 * math.tanh(qd[0] / e),
            p.b2 * qd[1] + p.fc2 * math.tanh(qd[1] / e),
            p.b3 * qd[2] + p.fc3 * math.tanh(qd[2] / e),
        )

    def disturbance(self, t: float) -> tuple[float, float, float]:
        """Bounded joint disturbance tau_d(t) = A sin(omega t + i), i = 1, 2, 3, N m."""
        A = self.params.disturbance_amplitude
        if A == 0.0:
            return (0.0, 0.0, 0.0)
        w = self.params.disturbance_frequency
        return (A * math.sin(w * t + 1.0), A * math.sin(w * t + 2.0), A * math.sin(w * t + 3.0))

    def contact_force(self, pos, vel) -> tuple[float, float, float, float]:
        """(F_x, F_y, F_n, dF_n): surface force on D for position ``pos`` and velocity ``vel``."""
        return self._contact(pos[0], pos[2], vel[0], vel[1], vel[2])[:4]

    def _contact(self, x, z, vx, vy, vz) -> tuple[float, float, float, float, float]:
        """(F_x, F_y, F_n, dF_n, z_s) at tool position (x, z) and velocity (vx, vy, vz).

        ``evaluate`` inlines the same law (it also needs the friction's intermediate terms).
        """
        Ke, mu, eps_v, x_flat, z0 = self._kc
        if x > x_flat:  # the flat part of the surface inline: the common case
            zs, slope = z0, 0.0
        else:
            zs, slope = self._surface(x)
        pen = zs - z
        if pen <= 0.0:
            return (0.0, 0.0, 0.0, 0.0, zs)
        fn = Ke * pen
        k = -mu * fn / math.sqrt(vx * vx + vy * vy + eps_v * eps_v)
        return (k * vx, k * vy, fn, Ke * (slope * vx - vz), zs)

    def energy(self, x) -> float:
        """Kinetic plus gravitational potential energy, J (zero potential at q2 = q3 = 0, pi/2 ...)."""
        q, qd = x[:3], x[3:]
        M = self.mass_matrix(q)
        kin = 0.5 * sum(qd[i] * M[i][j] * qd[j] for i in range(3) for j in range(3))
        a7, a8 = self.a[6], self.a[7]
        return kin + a7 * math.sin(q[1]) + a8 * math.sin(q[1] + q[2])

    # ----------------------------------------------------------------- hot path
    def evaluate(self, t: float, x, u, jacobians: bool = False):
        """Everything the derivative and the integrator need, in one pass over the trigonometry.

        Returns ``(M, R)`` or, with ``jacobians``, ``(M, R, D, hK, gK)`` where

        * M = (m11, m22, m23, m33): the nonzero entries of M(q),
        * R = u + J^T lambda - C q' - F - G - tau_d: the net joint moment, so M q'' = R,
        * D = -dR/dq' (3x3, friction only: joint and surface), the damping the integrator treats
          implicitly,
        * the rank-one contact stiffness -dR/dq ~= Ke hK gK^T (normal spring and its friction).
        """
        m11, m22, m23, m33, R1, R2, R3 = self._evaluate(
            t, x[0], x[1], x[2], x[3], x[4], x[5], u[0], u[1], u[2], jacobians
        )
        if not jacobians:
            return (m11, m22, m23, m33), (R1, R2, R3)
        d11, d12, d13, d22, d23, d33, hK1, hK2, hK3, gK1, gK2, gK3 = self._jac
        D = ((d11, d12, d13), (d12, d22, d23), (d13, d23, d33))
        return (m11, m22, m23, m33), (R1, R2, R3), D, (hK1, hK2, hK3), (gK1, gK2, gK3)

    def _evaluate(self, t, q1, q2, q3, w1, w2, w3, u1, u2, u3, jacobians):
        """``evaluate`` on scalars, flat: (m11, m22, m23, m33, R1, R2, R3); with ``jacobians``
        it also sets ``_jac`` = (d11, d12, d13, d22, d23, d33, hK1, hK2, hK3, gK1, gK2, gK3).

        (``_jac`` rather than a longer result: then every result has one C type when compiled,
        and the calls without Jacobians, most of them, return no more than they need.)"""
        (
            a1,
            a2,
            a3,
            a4,
            a5,
            a6,
            a7,
            a8,
            l1,
            l2,
            L3,
            d1,
            b1,
            b2,
            b3,
            fc1,
            fc2,
            fc3,
            eq,
            Ke,
            mu,
            eps_v,
            x_flat,
            z0,
            disturbed,
        ) = self._k
        s1, c1 = math.sin(q1), math.cos(q1)
        s2, c2 = math.sin(q2), math.cos(q2)
        s3, c3 = math.sin(q3), math.cos(q3)
        q23 = q2 + q3
        s23, c23 = math.sin(q23), math.cos(q23)
        B = L3 * s23
        A = l2 * s2 + B
        Dz = L3 * c23
        Cz = l2 * c2 + Dz
        r = l1 + Cz
        # Jacobian rows: jx = (-r s1, -A c1, -B c1), jy = (r c1, -A s1, -B s1), jz = (0, Cz, Dz)
        jx1, jx2, jx3 = -r * s1, -A * c1, -B * c1
        jy1, jy2, jy3 = r * c1, -A * s1, -B * s1
        vx = jx1 * w1 + jx2 * w2 + jx3 * w3
        vy = jy1 * w1 + jy2 * w2 + jy3 * w3
        # inertia
        m11 = a1 + a2 * c2 * c2 + a3 * c23 * c23 + 2.0 * (a4 * c2 * c23 + a5 * c2 + a6 * c23)
        a4c3 = a4 * c3
        m23 = a3 + a4c3
        m22 = a2 + m23 + a4c3
        # Coriolis/centrifugal C q'
        h12 = -(a2 * s2 * c2 + a3 * s23 * c23 + a4 * (s2 * c23 + c2 * s23) + a5 * s2 + a6 * s23)
        h13 = -(a3 * c23 + a4 * c2 + a6) * s23
        as3 = a4 * s3
        cq1 = 2.0 * w1 * (h12 * w2 + h13 * w3)
        cq2 = -h12 * w1 * w1 - as3 * w3 * (2.0 * w2 + w3)
        cq3 = -h13 * w1 * w1 + as3 * w2 * w2
        # joint friction
        th1, th2, th3 = math.tanh(w1 / eq), math.tanh(w2 / eq), math.tanh(w3 / eq)
        g23 = a8 * c23  # gravity
        R1 = u1 - cq1 - (b1 * w1 + fc1 * th1)
        R2 = u2 - cq2 - (b2 * w2 + fc2 * th2) - (a7 * c2 + g23)
        R3 = u3 - cq3 - (b3 * w3 + fc3 * th3) - g23
        if disturbed:  # (without, subtracting zeros would change no bit)
            d1_, d2_, d3_ = self.disturbance(t)
            R1 -= d1_
            R2 -= d2_
            R3 -= d3_
        # contact (the flat part of the surface inline: the common case)
        xD = jy1  # r c1
        zD = d1 + A
        if xD > x_flat:
            zs, slope = z0, 0.0
        else:
            zs, slope = self._surface(xD)
        pen = zs - zD
        in_contact = pen > 0.0
        if in_contact:
            fn = Ke * pen
            rho = math.sqrt(vx * vx + vy * vy + eps_v * eps_v)
            k = -mu * fn / rho
            fx, fy = k * vx, k * vy
            R1 += jx1 * fx + jy1 * fy
            R2 += jx2 * fx + jy2 * fy + Cz * fn
            R3 += jx3 * fx + jy3 * fy + Dz * fn
        if not jacobians:
            return m11, m22, m23, a3, R1, R2, R3
        # damping D = -dR/dq': joint friction (diagonal) + surface friction mu Fn Jt^T P Jt
        d11 = b1 + fc1 / eq * (1.0 - th1 * th1)
        d22 = b2 + fc2 / eq * (1.0 - th2 * th2)
        d33 = b3 + fc3 / eq * (1.0 - th3 * th3)
        d12 = d13 = d23 = 0.0
        if in_contact:
            # P = mu Fn (I/rho - v v^T / rho^3)
            c = mu * fn / rho
            inv2 = 1.0 / (rho * rho)
            pxx = c * (1.0 - vx * vx * inv2)
            pyy = c * (1.0 - vy * vy * inv2)
            pxy = -c * vx * vy * inv2
            # Jt^T P Jt, Jt columns j_i = (jx_i, jy_i)
            t1x, t1y = pxx * jx1 + pxy * jy1, pxy * jx1 + pyy * jy1
            t2x, t2y = pxx * jx2 + pxy * jy2, pxy * jx2 + pyy * jy2
            t3x, t3y = pxx * jx3 + pxy * jy3, pxy * jx3 + pyy * jy3
            d11 += jx1 * t1x + jy1 * t1y
            d22 += jx2 * t2x + jy2 * t2y
            d33 += jx3 * t3x + jy3 * t3y
            d12 = jx1 * t2x + jy1 * t2y
            d13 = jx1 * t3x + jy1 * t3y
            d23 = jx2 * t3x + jy2 * t3y
            # stiffness -dR/dq ~= Ke h g^T, g = dz/dq - slope dx/dq, h = jz - mu (jx vx + jy vy)/rho
            gK1, gK2, gK3 = -slope * jx1, Cz - slope * jx2, Dz - slope * jx3
            mr = mu / rho
            hK1 = Ke * (-mr * (jx1 * vx + jy1 * vy))
            hK2 = Ke * (Cz - mr * (jx2 * vx + jy2 * vy))
            hK3 = Ke * (Dz - mr * (jx3 * vx + jy3 * vy))
        else:
            gK1 = gK2 = gK3 = hK1 = hK2 = hK3 = 0.0
        self._jac = (d11, d12, d13, d22, d23, d33, hK1, hK2, hK3, gK1, gK2, gK3)
        return m11, m22, m23, a3, R1, R2, R3

    def derivative(self, t: float, x, u) -> tuple[float, ...]:
        """State derivative x' = (q', q'') for input moments ``u`` (N m) at time ``t`` (s)."""
        m11, m22, m23, m33, R1, R2, R3 = self._evaluate(
            t, x[0], x[1], x[2], x[3], x[4], x[5], u[0], u[1], u[2], False
        )
        det = m22 * m33 - m23 * m23
        return (
            x[3],
            x[4],
            x[5],
            R1 / m11,
            (m33 * R2 - m23 * R3) / det,
            (m22 * R3 - m23 * R2) / det,
        )

    def outputs(self, t: float, x) -> PlantOutputs:
        """Sensor outputs at state ``x``; they do not depend on the input (no direct feedthrough)."""
        q1, q2, q3, w1, w2, w3 = x
        l1, l2, L3, d1 = self._kg
        s1, c1 = math.sin(q1), math.cos(q1)
        s2, c2 = math.sin(q2), math.cos(q2)
        q23 = q2 + q3
        s23, c23 = math.sin(q23), math.cos(q23)
        r = l1 + l2 * c2 + L3 * c23
        A = l2 * s2 + L3 * s23
        B = L3 * s23
        # p_D and v_D = J q' (docs/model.md 1.3-1.4)
        xD, yD, zD = r * c1, r * s1, d1 + A
        rd = -A * w2 - B * w3
        vx = -r * s1 * w1 + rd * c1
        vy = r * c1 * w1 + rd * s1
        vz = (l2 * c2 + L3 * c23) * w2 + L3 * c23 * w3
        fx, fy, fn, dfn, zs = self._contact(xD, zD, vx, vy, vz)
        # the state's own objects, as in plain Python (compiled, q1..w3 are C doubles)
        return _tuples.new(
            PlantOutputs,
            (
                xD,
                yD,
                zD,
                vx,
                vy,
                vz,
                fx,
                fy,
                fn,
                dfn,
                x[0],
                x[1],
                x[2],
                x[3],
                x[4],
                x[5],
                zs,
                zs - zD,
            ),
        )
