"""The cooperative neural position/force control law (paper Eqs. 5-30), continuous-time form.

Conventions (docs/model.md 5.1): task coordinates (c_tau1, c_tau2, c_n) = (x_D, y_D, -z_D), c_n
along the inward surface normal, E = diag(1, 1, Pe) (Eq. 4). U of Eq. (14) is a Cartesian force in
those coordinates, mapped to joint moments by u = J^T (U1, U2, -Un) with the controller's own
kinematic model. lambda = (F_x, F_y, -F_n) in task coordinates, so -lambda feeds the measured force
forward.

    e_tau   = c_taud - c_tau                                           (5)
    e_F     = F_d - F_n                                                (6)
    delta   = c_n - c_n_nom - F_d/Ke_nom = z_nom - z_D - F_d/Ke_nom      (7)
    s_tau   = e_tau' + Lambda_tau e_tau                                (9)
    s_n     = e_F' - w_delta delta' + Lambda_n (e_F - w_delta delta)   (10)
    U       = K_D s + f_hat - lambda - r                               (14)
    f_hat   = (W_tau^T Phi_tau(x_tau), W_n^T Phi_n(x_n))               (18)
    r_tau   = -K_tau s_tau/(||s_tau|| + eps_tau)                       (25, smoothed)
    r_n     = -K_n s_n/(|s_n| + eps_n)                                 (26, smoothed)
    W_tau_j' = Gamma_tau_j (Phi_tau s_tau_j - k_tau_j ||s_tau|| W_tau_j)   (29, column j)
    W_n'    = Gamma_n (Phi_n s_n - k_n |s_n| W_n)                      (30)

Network inputs (docs/model.md 5.2), scaled to O(1) with R, v_max and F_max:
    x_tau = ((x - cx)/R, (y - cy)/R, x_d'/v, y_d'/v, vx/v, vy/v)   (vx, vy desired or measured)
    x_n   = ((x - cx)/R, (y - cy)/R, x_d'/v, y_d'/v, F_n/F_max, F_d/F_max)

The controller state is the output weights: w = (W_tau1 [n], W_tau2 [n], W_n [n]), n = n_hidden.
"""

from __future__ import annotations

import math
import sys
from array import array
from math import hypot
from types import FunctionType
from typing import NamedTuple

from controller_src.parameters import VELOCITY_MEASURED, ControllerParameters
from controller_src.reference import ReferenceGenerator
from controller_src.rvfl import input_weights, scaled_rows
from plant_src.kinematics import Geometry, position_and_jacobian
from plant_src.parameters import Port

__all__ = [
    "CooperativeController",
    "Measurements",
    "ControllerOutputs",
    "INPUT_NAMES",
    "OUTPUT_NAMES",
    "INPUT_PORTS",
    "OUTPUT_PORTS",
]


class Measurements(NamedTuple):
    """What the controller measures: joint encoders and the force sensor at D (SI units)."""

    q1: float
    q2: float
    q3: float
    dq1: float
    dq2: float
    dq3: float
    F_x: float
    F_y: float
    F_n: float
    dF_n: float


INPUT_NAMES = Measurements._fields


class ControllerOutputs(NamedTuple):
    u1: float  # joint moments, N m
    u2: float
    u3: float
    x_d: float  # desired path, m
    y_d: float
    vx_d: float  # desired velocity, m/s
    vy_d: float
    F_d: float  # desired normal force, N
    c_n_nom: float  # nominal normal coordinate, m
    delta: float  # deviation from the nominal constraint, Eq. (7), m
    e_x: float  # tangential errors, Eq. (5), m
    e_y: float
    e_F: float  # force error F_d - F_n, Eq. (6), N
    s_tau1: float  # filtered errors, Eqs. (9)-(10), m/s and N/s
    s_tau2: float
    s_n: float
    U_PD1: float  # components of U, Eq. (14), N
    U_PD2: float
    U_PD3: float
    U_comp1: float
    U_comp2: float
    U_comp3: float
    U_lambda1: float
    U_lambda2: float
    U_lambda3: float
    U_robust1: float
    U_robust2: float
    U_robust3: float
    U1: float
    U2: float
    U3: float
    W_tau_norm: float  # Frobenius norm of the tangential output weights
    W_n_norm: float  # Euclidean norm of the normal output weights


OUTPUT_NAMES = ControllerOutputs._fields
_new_outputs = tuple.__new__  # builds a ControllerOutputs from a tuple without argument parsing

INPUT_PORTS = (
    Port("q1", "rad", "measured angle of joint 1"),
    Port("q2", "rad", "measured angle of joint 2"),
    Port("q3", "rad", "measured angle of joint 3"),
    Port("dq1", "rad/s", "measured velocity of joint 1"),
    Port("dq2", "rad/s", "measured velocity of joint 2"),
    Port("dq3", "rad/s", "measured velocity of joint 3"),
    Port("F_x", "N", "measured x force of the surface on D (base frame)"),
    Port("F_y", "N", "measured y force of the surface on D (base frame)"),
    Port("F_n", "N", "measured normal contact force F_en (along +z0)"),
    Port("dF_n", "N/s", "rate of the measured normal contact force"),
)

_OUT = [
    ("u1", "N.m", "joint moment u1 = (J^T (U1, U2, -U3))_1"),
    ("u2", "N.m", "joint moment u2"),
    ("u3", "N.m", "joint moment u3"),
    ("x_d", "m", "desired path c_taud, x"),
    ("y_d", "m", "desired path c_taud, y"),
    ("vx_d", "m/s", "desired velocity, x"),
    ("vy_d", "m/s", "desired velocity, y"),
    ("F_d", "N", "desired normal force F_end"),
    ("c_n_nom", "m", "nominal normal coordinate c_n_nom = -z_nom"),
    ("delta", "m", "deviation from the nominal constraint, Eq. (7)"),
    ("e_x", "m", "tangential error x, Eq. (5)"),
    ("e_y", "m", "tangential error y, Eq. (5)"),
    ("e_F", "N", "force error F_end - F_en, Eq. (6)"),
    ("s_tau1", "m/s", "filtered error s_tau1, Eq. (9)"),
    ("s_tau2", "m/s", "filtered error s_tau2, Eq. (9)"),
    ("s_n", "N/s", "filtered error s_n, Eq. (10)"),
]
for _k, _what in (
    ("PD", "PD term K_D s"),
    ("comp", "compensation f_hat"),
    ("lambda", "interaction-force compensation -lambda"),
    ("robust", "robust term -r"),
):
    _OUT += [(f"U_{_k}{i}", "N", f"{_what}, component {i} of Eq. (14)") for i in (1, 2, 3)]
_OUT += [(f"U{i}", "N", f"task-space control U, component {i} of Eq. (14)") for i in (1, 2, 3)]
_OUT += [
    ("W_tau_norm", "1", "Frobenius norm of the tangential network's output weights"),
    ("W_n_norm", "1", "norm of the normal network's output weights"),
]
OUTPUT_PORTS = tuple(Port(*o) for o in _OUT)
del _OUT, _k, _what


class CooperativeController:
    """Cooperative neural controller; pure function of (time, weights, measurements)."""

    def __init__(self, params: ControllerParameters | None = None) -> None:
        p = params if params is not None else ControllerParameters()
        self.params = p
        self.geometry = Geometry(p.d1, p.l1, p.l2, p.l3, p.d5)
        self.reference = ReferenceGenerator(p)
        n = p.n_hidden
        self.n_hidden = n
        self.D_tau = input_weights(6, n, p.network_seed, p.input_weight_range, 0)
        self.D_n = input_weights(6, n, p.network_seed, p.input_weight_range, 1)
        hb = 0.5 * p.sigmoid_slope
        # with desired velocities, inputs 5-6 of x_tau equal inputs 3-4: merge their columns
        self._merged = p.velocity_inputs != VELOCITY_MEASURED
        self._rows_tau = scaled_rows(self.D_tau, hb, ((3, 5), (4, 6)) if self._merged else ())
        self._rows_n = scaled_rows(self.D_n, hb)
        # the same rows flat, in typed arrays (what the compiled kernel _adapt reads)
        self._flat_tau = array("d", [d for row in self._rows_tau for d in row])
        self._flat_n = array("d", [d for row in self._rows_n for d in row])
        self._zeros = array("d", bytes(8 * 3 * n))
        # constants of the hot path, unpacked at once (attribute look-ups cost in CPython)
        self._k = (
            p.Lambda_tau1,
            p.Lambda_tau2,
            p.Lambda_n,
            p.z_nom,
            p.Ke_nom,
            p.w_delta,
            p.path_radius,
            1.0 / p.path_v_max,
            p.path_cx,
            p.path_cy,
            1.0 / p.F_max,
            p.Gamma_tau1,
            p.Gamma_tau2,
            p.Gamma_n,
            p.k_tau1,
            p.k_tau2,
            p.k_n,
            p.K_tau,
            p.eps_robust_tau,
            p.K_n,
            p.eps_robust_n,
            p.K_Dtau1,
            p.K_Dtau2,
            p.K_Dn,
            p.d1,
            p.l1,
            p.l2,
            p.l3,
            p.d5,
        )

    @property
    def n_states(self) -> int:
        return 3 * self.n_hidden

    def initial_state(self) -> tuple[float, ...]:
        """W(0) = 0 (no preliminary learning)."""
        return (0.0,) * self.n_states

    def state_names(self) -> list[str]:
        n = self.n_hidden
        return (
            [f"W_tau1_{j}" for j in range(n)]
            + [f"W_tau2_{j}" for j in range(n)]
            + [f"W_n_{j}" for j in range(n)]
        )

    def evaluate(self, t: float, w, m, step: float = 0.0):
        """Outputs and state derivative at time ``t`` (s), weights ``w``, measurements ``m``.

        Returns ``(outputs, dw)``. With ``step`` = H > 0 it returns ``(outputs, None, w_new)``: the
        weights advanced by one explicit step w_new = w + H dw, and the outputs computed with
        ``w_new`` (everything else, the errors and hidden layers, depends only on ``t`` and ``m``, so
        one evaluation serves both; this is the sampled controller's update, see ``sampled.py``).
        ``w`` is any sequence of floats; ``dw`` and ``w_new`` are lists, or ``array('d')`` in the
        compiled build (whose loop runs over typed arrays: :meth:`_adapt`).
        """
        (
            L1,
            L2,
            Ln,
            z_nom,
            Ke_nom,
            wd,
            R,
            vs,
            cx,
            cy,
            fs,
            g1,
            g2,
            gn,
            kt1,
            kt2,
            kn,
            K_tau,
            eps_tau,
            K_n,
            eps_n,
            KD1,
            KD2,
            KDn,
            gd1,
            gl1,
            gl2,
            gl3,
            gd5,
        ) = self._k
        n = self.n_hidden
        x_d, y_d, vx_d, vy_d, F_d, dF_d = self.reference.law_values(t)
        x, y, z, j11, j12, j13, j21, j22, j23, j31, j32, j33 = position_and_jacobian(
            gd1, gl1, gl2, gl3, gd5, m[0], m[1], m[2]
        )
        w1, w2, w3 = m[3], m[4], m[5]
        vx = j11 * w1 + j12 * w2 + j13 * w3
        vy = j21 * w1 + j22 * w2 + j23 * w3
        vz = j32 * w2 + j33 * w3
        fx, fy, fn, dfn = m[6], m[7], m[8], m[9]
        # errors and filtered errors, Eqs. (5)-(10)
        ex = x_d - x
        ey = y_d - y
        s1 = (vx_d - vx) + L1 * ex
        s2 = (vy_d - vy) + L2 * ey
        eF = F_d - fn
        deF = dF_d - dfn
        delta = (z_nom - z) - F_d / Ke_nom
        ddelta = -vz - dF_d / Ke_nom
        sn = deF - wd * ddelta + Ln * (eF - wd * delta)
        # network inputs, Phi_j = tanh(row_j . [1; x]) (rows pre-scaled, see rvfl.scaled_rows)
        px, py = (x - cx) / R, (y - cy) / R
        xdv, ydv = vx_d * vs, vy_d * vs
        xt5, xt6 = vx * vs, vy * vs  # unused with desired velocities (merged into 3, 4)
        xn5, xn6 = fn * fs, F_d * fs
        rows_t, rows_n, merged = self._rows_tau, self._rows_n, self._merged
        # adaptation laws, Eqs. (29)-(30), at the weights w
        st_norm = math.sqrt(s1 * s1 + s2 * s2)
        sn_abs = abs(sn)
        c1, c2 = g1 * s1, g2 * s2
        e1, e2 = g1 * kt1 * st_norm, g2 * kt2 * st_norm
        cn, en = gn * sn, gn * kn * sn_abs
        # w_new = w + H (c phi - e w) = (1 - H e) w + H c phi (with step = H), computed without
        # forming dw; with step = 0 the outputs use w and dw is returned
        a1, a2, an = 1.0 - step * e1, 1.0 - step * e2, 1.0 - step * en
        b1, b2, bn = step * c1, step * c2, step * cn
        if _COMPILED:
            # the loop below over typed arrays (see _adapt): w_new becomes w(t + H) or dw
            if type(w) is array and w.typecode == "d":
                w_new, src = w[:], None
            elif len(w) == 3 * n:
                w_new, src = self._zeros[:], w  # _adapt copies w in
            else:
                w_new, src = array("d", w), None
            f1, f2, f3, wt_norm, wn_norm = self._adapt(
                w_new,
                src,
                step,
                (px, py, xdv, ydv, xt5, xt6, xn5, xn6),
                (a1, a2, an, b1, b2, bn),
                (c1, c2, cn, e1, e2, en),
            )
        else:
            # one pass over the neurons j: weights W_tau1_j, W_tau2_j, W_n_j at w[j], w[j + n],
            # w[j + 2 n]; f = W^T phi summed in neuron order (as sum() of Python 3.11)
            f1 = f2 = f3 = 0.0
            w_new = list(w)  # type: ignore[assignment]  # with step = 0: the derivative dw
            for j in range(n):
                if merged:
                    d0, d1, d2, d3, d4 = rows_t[j]
                    ph = math.tanh(d0 + d1 * px + d2 * py + d3 * xdv + d4 * ydv)
                else:
                    d0, d1, d2, d3, d4, d5, d6 = rows_t[j]
                    ph = math.tanh(
                        d0 + d1 * px + d2 * py + d3 * xdv + d4 * ydv + d5 * xt5 + d6 * xt6
                    )
                k = j + n
                if step:
                    wj = a1 * w_new[j] + b1 * ph
                    w_new[j] = wj
                    f1 += wj * ph
                    wj = a2 * w_new[k] + b2 * ph
                    w_new[k] = wj
                    f2 += wj * ph
                else:
                    wj = w_new[j]
                    w_new[j] = c1 * ph - e1 * wj
                    f1 += wj * ph
                    wj = w_new[k]
                    w_new[k] = c2 * ph - e2 * wj
                    f2 += wj * ph
                k += n
                d0, d1, d2, d3, d4, d5, d6 = rows_n[j]
                ph = math.tanh(d0 + d1 * px + d2 * py + d3 * xdv + d4 * ydv + d5 * xn5 + d6 * xn6)
                if step:
                    wj = an * w_new[k] + bn * ph
                    w_new[k] = wj
                else:
                    wj = w_new[k]
                    w_new[k] = cn * ph - en * wj
                f3 += wj * ph
            src = w_new if step else w  # the weights the outputs use
            wt_norm = hypot(*src[0 : 2 * n])  # CPython's hypot (see _norm)
            wn_norm = hypot(*src[2 * n : 3 * n])
        # robust term (smoothed sign), Eqs. (25)-(26); U contains -r
        kr = K_tau / (st_norm + eps_tau)
        rb1, rb2 = kr * s1, kr * s2
        rb3 = K_n * sn / (sn_abs + eps_n)
        # control law, Eq. (14)
        pd1, pd2, pd3 = KD1 * s1, KD2 * s2, KDn * sn
        lam1, lam2, lam3 = -fx, -fy, fn
        U1 = pd1 + f1 + lam1 + rb1
        U2 = pd2 + f2 + lam2 + rb2
        U3 = pd3 + f3 + lam3 + rb3
        # joint moments u = J^T (U1, U2, -U3)
        Uz = -U3
        u1 = j11 * U1 + j21 * U2 + j31 * Uz
        u2 = j12 * U1 + j22 * U2 + j32 * Uz
        u3 = j13 * U1 + j23 * U2 + j33 * Uz
        out = _new_outputs(
            ControllerOutputs,
            (
                u1,
                u2,
                u3,
                x_d,
                y_d,
                vx_d,
                vy_d,
                F_d,
                -z_nom,
                delta,
                ex,
                ey,
                eF,
                s1,
                s2,
                sn,
                pd1,
                pd2,
                pd3,
                f1,
                f2,
                f3,
                lam1,
                lam2,
                lam3,
                rb1,
                rb2,
                rb3,
                U1,
                U2,
                U3,
                wt_norm,
                wn_norm,
            ),
        )
        if step:
            return out, None, w_new
        return out, w_new

    def _adapt(self, w, src, step: float, inputs, advance, rates):
        """The neuron loop of :meth:`evaluate` over typed arrays, for the compiled build.

        ``w`` (an ``array('d')`` copy of the weights, or of ``src`` unless that is None) becomes
        the weights advanced by ``step`` (step > 0) or their derivative (step = 0), in place. ``inputs`` are the networks' scaled
        inputs, ``advance`` = (a1, a2, an, b1, b2, bn), ``rates`` = (c1, c2, cn, e1, e2, en) as in
        ``evaluate``. Returns (f1, f2, f3, ||W_tau||, ||W_n||) at the weights the outputs use. The
        same arithmetic in the same order as evaluate's plain loop (tests/test_controller.py runs
        both in plain Python and compares them bit for bit).
        """
        n = self.n_hidden
        rt, rn, merged = self._flat_tau, self._flat_n, self._merged
        px, py, xdv, ydv, xt5, xt6, xn5, xn6 = inputs
        a1, a2, an, b1, b2, bn = advance
        c1, c2, cn, e1, e2, en = rates
        if len(w) < 3 * n:
            raise IndexError(f"{len(w)} weights given, {3 * n} needed")
        if src is not None:
            for j in range(3 * n):
                w[j] = src[j]
        wt_norm = wn_norm = 0.0
        if not step:  # the outputs use w, before it becomes dw
            wt_norm, wn_norm = _norm(w, 0, 2 * n), _norm(w, 2 * n, 3 * n)
        f1 = f2 = f3 = 0.0
        for j in range(n):
            if merged:
                o = 5 * j
                ph = math.tanh(
                    rt[o] + rt[o + 1] * px + rt[o + 2] * py + rt[o + 3] * xdv + rt[o + 4] * ydv
                )
            else:
                o = 7 * j
                ph = math.tanh(
                    rt[o]
                    + rt[o + 1] * px
                    + rt[o + 2] * py
                    + rt[o + 3] * xdv
                    + rt[o + 4] * ydv
                    + rt[o + 5] * xt5
                    + rt[o + 6] * xt6
                )
            k = j + n
            if step:
                wj = a1 * w[j] + b1 * ph
                w[j] = wj
                f1 += wj * ph
                wj = a2 * w[k] + b2 * ph
                w[k] = wj
                f2 += wj * ph
            else:
                wj = w[j]
                w[j] = c1 * ph - e1 * wj
                f1 += wj * ph
                wj = w[k]
                w[k] = c2 * ph - e2 * wj
                f2 += wj * ph
            k += n
            o = 7 * j
            ph = math.tanh(
                rn[o]
                + rn[o + 1] * px
                + rn[o + 2] * py
                + rn[o + 3] * xdv
                + rn[o + 4] * ydv
                + rn[o + 5] * xn5
                + rn[o + 6] * xn6
            )
            if step:
                wj = an * w[k] + bn * ph
                w[k] = wj
            else:
                wj = w[k]
                w[k] = cn * ph - en * wj
            f3 += wj * ph
        if step:
            wt_norm, wn_norm = _norm(w, 0, 2 * n), _norm(w, 2 * n, 3 * n)
        return f1, f2, f3, wt_norm, wn_norm

    def outputs(self, t: float, w, m) -> ControllerOutputs:
        return self.evaluate(t, w, m)[0]

    def derivative(self, t: float, w, m) -> array:
        return self.evaluate(t, w, m)[1]


def _is_compiled() -> bool:
    """True when this module runs compiled (Cython's functions are no Python functions)."""
    return not isinstance(_is_compiled, FunctionType)


#: the compiled build runs evaluate's neuron loop over typed arrays (CooperativeController._adapt)
_COMPILED = _is_compiled()
#: the Pythons whose math.hypot is the algorithm of _norm (another one: _norm calls math.hypot)
_HYPOT_ALGORITHM = (3, 11) <= sys.version_info[:2] <= (3, 14)
_TINY = 2.0**-450  # below this (relative to the largest), _norm leaves a value to math.hypot
_DBL_MIN = 2.2250738585072014e-308  # the smallest normal float


def _norm(v, lo, hi) -> float:
    """``math.hypot(*v[lo:hi])`` bit for bit, without a float boxed when compiled.

    CPython's algorithm of hypot (3.11 to 3.14): the values scaled by the power of two of the
    largest, their exact squares summed with compensation from 1.0, the square root corrected once
    by its exact residual. The squares' rounding errors come from Dekker's splitting, exact like
    CPython's fma as long as nothing underflows, so the same operations give the same bits; values
    outside that range (infinities, NaN, subnormals, a nonzero value below 2**-450 of the
    largest, fewer than two values) go to math.hypot itself, and so does everything on a Python
    outside 3.11 to 3.14.
    """
    if not _HYPOT_ALGORITHM:
        return hypot(*v[lo:hi])
    mx = 0.0
    for i in range(lo, hi):
        x = abs(v[i])
        if x > mx:
            mx = x
        elif x != x:
            return hypot(*v[lo:hi])  # a NaN
    if mx == 0.0:
        return 0.0  # hypot of zeros
    if hi - lo < 2 or mx - mx != 0.0 or mx < _DBL_MIN:
        return hypot(*v[lo:hi])  # one value, an infinity, subnormals
    _, e = math.frexp(mx)
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for i in range(lo, hi):
        x = abs(v[i]) * scale
        if x < _TINY and x != 0.0:
            return hypot(*v[lo:hi])
        c = 134217729.0 * x  # Dekker: x = xh + xl, halves of 26 bits
        xh = c - (c - x)
        xl = x - xh
        sq = x * x
        err = xl * xl - (((sq - xh * xh) - xl * xh) - xh * xl)  # x*x - sq, exactly
        s = csum + sq
        frac2 += (csum - s) + sq
        csum = s
        frac1 += err
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    c = 134217729.0 * h
    xh = c - (c - h)
    xl = h - xh
    sq = h * h
    err = xl * xl - (((sq - xh * xh) - xl * xh) - xh * xl)
    sq, err = -sq, -err  # the exact product (-h) * h
    s = csum + sq
    frac2 += (csum - s) + sq
    csum = s
    frac1 += err
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale
