"""Kinematics of the 3-DOF arm of the paper's Fig. 4 (docs/model.md section 1), plain floats.

Joint conventions (docs/model.md 1.2): q1 turns the column about the vertical z0 axis, q2 is the
shoulder angle of AB above the horizontal, q3 the elbow angle of BC relative to AB (elbow-up: q3 < 0).
CD is collinear with BC, so the forearm to the tool tip has length L3 = l3 + d5.

The controller uses these functions with its own (nominal) geometry; they contain no dynamics.
"""

from __future__ import annotations

import math
from typing import NamedTuple

__all__ = [
    "Geometry",
    "ReachError",
    "forward",
    "jacobian",
    "forward_and_jacobian",
    "position_and_jacobian",
    "jacobian_dot_qdot",
    "inverse",
]


class ReachError(ValueError):
    """A point the arm cannot reach (names the point and the reason)."""


class Geometry(NamedTuple):
    """Link lengths in m: d1 = O0E, l1 = EA, l2 = AB, l3 = BC, d5 = CD."""

    d1: float
    l1: float
    l2: float
    l3: float
    d5: float


def forward(g: Geometry, q1: float, q2: float, q3: float) -> tuple[float, float, float]:
    """Position of the tool tip D in the base frame, m (docs/model.md 1.3).

    r = l1 + l2 cos q2 + L3 cos(q2+q3), x = r cos q1, y = r sin q1, z = d1 + l2 sin q2 + L3 sin(q2+q3).
    """
    L3 = g.l3 + g.d5
    q23 = q2 + q3
    r = g.l1 + g.l2 * math.cos(q2) + L3 * math.cos(q23)
    return (r * math.cos(q1), r * math.sin(q1), g.d1 + g.l2 * math.sin(q2) + L3 * math.sin(q23))


def jacobian(
    g: Geometry, q1: float, q2: float, q3: float
) -> tuple[tuple[float, float, float], ...]:
    """Kinematic Jacobian J(q) with dp_D/dt = J q', rows x, y, z (docs/model.md 1.4), m/rad.

    J = [[-r s1, -A c1, -B c1], [r c1, -A s1, -B s1], [0, l2 c2 + L3 c23, L3 c23]] with
    A = l2 s2 + L3 s23, B = L3 s23.
    """
    return forward_and_jacobian(g, q1, q2, q3)[1]


def forward_and_jacobian(g: Geometry, q1: float, q2: float, q3: float):
    """``(forward(g, q), jacobian(g, q))`` sharing one evaluation of the trigonometry."""
    x, y, z, j11, j12, j13, j21, j22, j23, j31, j32, j33 = position_and_jacobian(
        g.d1, g.l1, g.l2, g.l3, g.d5, q1, q2, q3
    )
    return (x, y, z), ((j11, j12, j13), (j21, j22, j23), (j31, j32, j33))


def position_and_jacobian(
    d1: float, l1: float, l2: float, l3: float, d5: float, q1: float, q2: float, q3: float
) -> tuple[float, ...]:
    """:func:`forward_and_jacobian` flat, from the link lengths (m): ``(x, y, z, J11, J12, J13,
    J21, ..., J33)`` (one flat tuple: the compiled build passes it unboxed)."""
    L3 = l3 + d5
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    q23 = q2 + q3
    s23, c23 = math.sin(q23), math.cos(q23)
    r = l1 + l2 * c2 + L3 * c23
    A = l2 * s2 + L3 * s23
    B = L3 * s23
    return (
        r * c1,
        r * s1,
        d1 + A,
        -r * s1,
        -A * c1,
        -B * c1,
        r * c1,
        -A * s1,
        -B * s1,
        0.0,
        l2 * c2 + L3 * c23,
        L3 * c23,
    )


def jacobian_dot_qdot(
    g: Geometry, q: tuple[float, float, float], qd: tuple[float, float, float]
) -> tuple[float, float, float]:
    """The velocity-product acceleration J'(q, q') q' of D, m/s^2 (so p'' = J q'' + J' q')."""
    q1, q2, q3 = q
    w1, w2, w3 = qd
    L3 = g.l3 + g.d5
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    q23 = q2 + q3
    w23 = w2 + w3
    s23, c23 = math.sin(q23), math.cos(q23)
    r = g.l1 + g.l2 * c2 + L3 * c23
    rd = -g.l2 * s2 * w2 - L3 * s23 * w23  # r'
    rdd_v = -g.l2 * c2 * w2 * w2 - L3 * c23 * w23 * w23  # velocity part of r''
    ax = rdd_v * c1 - 2.0 * rd * s1 * w1 - r * c1 * w1 * w1
    ay = rdd_v * s1 + 2.0 * rd * c1 * w1 - r * s1 * w1 * w1
    az = -g.l2 * s2 * w2 * w2 - L3 * s23 * w23 * w23
    return (ax, ay, az)


def inverse(g: Geometry, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Joint angles (elbow up, q3 < 0) that put D at (x, y, z), rad (docs/model.md 1.5).

    Raises
    ------
    ReachError
        If the point is outside the reachable shell or on the column axis.
    """
    L3 = g.l3 + g.d5
    rho_xy = math.hypot(x, y)
    if not all(math.isfinite(v) for v in (x, y, z)):
        raise ReachError(f"point ({x!r}, {y!r}, {z!r}) m is not finite")
    if rho_xy < 1e-9:
        raise ReachError(f"point ({x:.6g}, {y:.6g}, {z:.6g}) m lies on the column axis (singular)")
    q1 = math.atan2(y, x)
    rho = rho_xy - g.l1
    h = z - g.d1
    c3 = (rho * rho + h * h - g.l2 * g.l2 - L3 * L3) / (2.0 * g.l2 * L3)
    if not -1.0 <= c3 < 1.0:
        dist = math.hypot(rho, h)
        raise ReachError(
            f"point ({x:.6g}, {y:.6g}, {z:.6g}) m is out of reach: its distance {dist:.6g} m from the "
            f"shoulder axis is outside [{abs(g.l2 - L3):.6g}, {g.l2 + L3:.6g}) m"
        )
    q3 = -math.acos(c3)
    q2 = math.atan2(h, rho) - math.atan2(L3 * math.sin(q3), g.l2 + L3 * math.cos(q3))
    return (q1, q2, q3)
