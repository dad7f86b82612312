"""Reference trajectory: desired path, time law, desired force (docs/model.md 4, assumed).

* Path: circle of radius R about (cx, cy), counter-clockwise from angle theta0:
  c_taud = (cx + R cos theta, cy + R sin theta), theta = theta0 + s(t)/R.
* Time law s(t): cosine-blended trapezoid with plateau speed v_max over duration T, ramp
  t_a = T - 2 pi R / v_max.
* Force: F_d = F_max (1 - cos(pi t / t_F))/2 for t < t_F, then F_max.
* Nominal normal coordinate: c_n_nom = -z_nom (a flat nominal surface, so its rates are zero).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from controller_src.parameters import ControllerParameters

__all__ = ["Reference", "ReferenceGenerator"]


class Reference(NamedTuple):
    x_d: float  # m
    y_d: float
    vx_d: float  # m/s
    vy_d: float
    ax_d: float  # m/s^2
    ay_d: float
    F_d: float  # N
    dF_d: float  # N/s
    s: float  # arc length travelled, m
    ds: float  # path speed, m/s


class ReferenceGenerator:
    """Evaluates the desired motion and force at any time (no state)."""

    def __init__(self, params: ControllerParameters) -> None:
        self.p = params
        self.L = params.path_length
        self.ta = params.ramp_time
        # constants of the hot path, read once (a ParameterSet is immutable)
        self.T, self.v = params.path_duration, params.path_v_max
        self.R, self.theta0 = params.path_radius, params.path_theta0
        self.cx, self.cy = params.path_cx, params.path_cy
        self.tf, self.F_max = params.force_ramp_time, params.F_max

    def time_law(self, t: float) -> tuple[float, float, float]:
        """(s, s', s'') of the cosine-blended trapezoid, m, m/s, m/s^2."""
        T, ta, v = self.T, self.ta, self.v
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        if t < ta:
            a = math.pi * t / ta
            return (
                0.5 * v * (t - ta / math.pi * math.sin(a)),
                0.5 * v * (1.0 - math.cos(a)),
                0.5 * math.pi * v / ta * math.sin(a),
            )
        if t <= T - ta:
            return v * (t - 0.5 * ta), v, 0.0
        if t < T:
            tr = T - t
            a = math.pi * tr / ta
            return (
                self.L - 0.5 * v * (tr - ta / math.pi * math.sin(a)),
                0.5 * v * (1.0 - math.cos(a)),
                -0.5 * math.pi * v / ta * math.sin(a),
            )
        return self.L, 0.0, 0.0

    def force(self, t: float) -> tuple[float, float]:
        """(F_d, F_d'), N, N/s."""
        tf = self.tf
        if t <= 0.0:
            return 0.0, 0.0
        if t < tf:
            a = math.pi * t / tf
            F_max = self.F_max
            return 0.5 * F_max * (1.0 - math.cos(a)), 0.5 * F_max * math.pi / tf * math.sin(a)
        return self.F_max, 0.0

    def start_point(self) -> tuple[float, float]:
        p = self.p
        return (
            p.path_cx + p.path_radius * math.cos(p.path_theta0),
            p.path_cy + p.path_radius * math.sin(p.path_theta0),
        )

    def law_values(self, t: float) -> tuple[float, float, float, float, float, float]:
        """(x_d, y_d, vx_d, vy_d, F_d, dF_d): what the control law needs (the hot path)."""
        R = self.R
        s, ds, _ = self.time_law(t)
        th = self.theta0 + s / R
        st, ct = math.sin(th), math.cos(th)
        fd, dfd = self.force(t)
        return (self.cx + R * ct, self.cy + R * st, -ds * st, ds * ct, fd, dfd)

    def __call__(self, t: float) -> Reference:
        p = self.p
        R = p.path_radius
        s, ds, dds = self.time_law(t)
        th = p.path_theta0 + s / R
        st, ct = math.sin(th), math.cos(th)
        w2 = ds * ds / R
        fd, dfd = self.force(t)
        return Reference(
            p.path_cx + R * ct,
            p.path_cy + R * st,
            -ds * st,
            ds * ct,
            -dds * st - w2 * ct,
            dds * ct - w2 * st,
            fd,
            dfd,
            s,
            ds,
        )
