"""The plant's internal integrator: linearly implicit Rosenbrock-W methods on exact sub-steps.

Why these methods
-----------------
The smoothed friction laws make the plant stiff (time constants of 18-64 us, docs/model.md 3.4)
while the motion itself (a 19 Hz contact mode, a 80 s path) would allow steps of milliseconds. An
explicit method has to resolve the stiff friction relaxation (about 5e-5 s steps); a linearly
implicit method does not. A W-method keeps its order for ANY approximation W of the Jacobian,
which lets the iteration matrix hold only the stiff terms (friction damping, contact stiffness): no
Newton iteration, a fixed number of model evaluations and 3x3 solves per step.

* ROS34PW2 (Rang & Angermann, BIT 45, 2005), the default: 4 stages, order 3, L-stable, with an
  embedded order-2 estimate that chooses the sub-steps. The cheaper 3-stage methods do not fit:
  ROS3Pw (a W-method) is not L-stable (R(inf) = 0.73), and ROS3 (Sandu et al. 1997, 2 model
  evaluations a step) needs the exact Jacobian: it misses the W-method condition
  sum_i b_i alpha_i = 1/2 (0.765), so with this W it is first order.
* ROS2 (Verwer, Spee, Blom, Hundsdorfer, SIAM J. Sci. Comput. 20, 1999): 2 stages, order 2,
  L-stable, fixed grid.

For the mechanical state y = (q, v), v = q', with M(q) v' = R(q, v, t), the approximate Jacobian is

    T = [[0, I], [-M^-1 K, -M^-1 D]]

with D = -dR/dv (joint and surface friction) and K = -dR/dq (contact spring), both from the model.
The stage equations (I - gamma h T) k = f reduce to one 3x3 system per stage,

    (M + gamma h D + (gamma h)^2 K) k_v = M f_v - gamma h K f_q,     k_q = f_q + gamma h k_v,

with the same matrix for every stage of a step (inverted once per step).

Sub-steps: with a tolerance (the default), from the embedded estimate, the last one cut to land on
the interval end exactly; without, the interval [t0, t1] is split into n = ceil((t1 - t0)/max_step)
equal sub-steps at t0 + i (t1 - t0)/n, the last one t1 exactly.
"""

from __future__ import annotations

import math

from plant_src.model import RobotPlant

__all__ = [
    "RosenbrockIntegrator",
    "RosenbrockTableau",
    "ROS2",
    "ROS34PW2",
    "METHODS",
    "substep_count",
]


class RosenbrockTableau:
    """A Rosenbrock(-W) method in the transformed form of Hairer & Wanner (IV.7, Eq. 7.25).

    Stages: (I/(h gamma) - T) U_i = f(t + c_i h, y + sum_j at_ij U_j) + sum_j (ct_ij/h) U_j,
    solution y+ = y + sum_i m_i U_i. Built from the standard coefficients (alpha, Gamma, b) by
    at = alpha Gamma^-1, ct = diag(1/gamma) - Gamma^-1, m = b^T Gamma^-1.
    """

    def __init__(self, name: str, gamma: float, alpha, gamma_offdiag, b, b_embedded=None) -> None:
        s = len(b)
        G = [
            [(gamma if i == j else (gamma_offdiag[i][j] if j < i else 0.0)) for j in range(s)]
            for i in range(s)
        ]
        Gi = [[0.0] * s for _ in range(s)]  # inverse of the lower-triangular G
        for i in range(s):
            Gi[i][i] = 1.0 / G[i][i]
            for j in range(i):
                Gi[i][j] = -sum(G[i][k] * Gi[k][j] for k in range(j, i)) / G[i][i]
        self.name = name
        self.gamma = gamma
        self.stages = s
        self.at = tuple(
            tuple(sum(alpha[i][k] * Gi[k][j] for k in range(s)) for j in range(i)) for i in range(s)
        )
        self.ct = tuple(tuple(-Gi[i][j] for j in range(i)) for i in range(s))
        self.m = tuple(sum(b[k] * Gi[k][j] for k in range(s)) for j in range(s))
        self.c = tuple(sum(alpha[i]) for i in range(s))
        #: weights of the error estimate y+ - y_embedded (None: no embedded method)
        self.e = (
            None
            if b_embedded is None
            else tuple(
                self.m[j] - sum(b_embedded[k] * Gi[k][j] for k in range(s)) for j in range(s)
            )
        )


_G2 = 1.0 + 1.0 / math.sqrt(2.0)
#: ROS2 (Verwer et al. 1999): 2 stages, order 2 for any W, L-stable.
ROS2 = RosenbrockTableau(
    "ROS2", _G2, ((0.0, 0.0), (1.0, 0.0)), ((0.0, 0.0), (-2.0 * _G2, 0.0)), (0.5, 0.5)
)
#: ROS34PW2 (Rang & Angermann, BIT 45, 2005): 4 stages, order 3, L-stable, stiffly accurate.
ROS34PW2 = RosenbrockTableau(
    "ROS34PW2",
    4.3586652150845900e-01,
    (
        (0.0, 0.0, 0.0, 0.0),
        (8.7173304301691801e-01, 0.0, 0.0, 0.0),
        (8.4457060015369423e-01, -1.1299064236484185e-01, 0.0, 0.0),
        (0.0, 0.0, 1.0, 0.0),
    ),
    (
        (0.0, 0.0, 0.0, 0.0),
        (-8.7173304301691801e-01, 0.0, 0.0, 0.0),
        (-9.0338057013044082e-01, 5.4180672388095326e-02, 0.0, 0.0),
        (2.4212380706095346e-01, -1.2232505839045147e00, 5.4526025533510214e-01, 0.0),
    ),
    (2.4212380706095346e-01, -1.2232505839045147e00, 1.5452602553351020e00, 4.3586652150845900e-01),
    (3.7810903145819369e-01, -9.6042292212423178e-02, 0.5, 2.1793326075422950e-01),
)
METHODS = {0: ROS2, 1: ROS34PW2}


def substep_count(interval: float, max_step: float) -> int:
    """Number of equal sub-steps of at most ``max_step`` in ``interval``.

    An interval that exceeds a multiple of ``max_step`` only by rounding (t1 - t0 of large times,
    e.g. 20.001 - 20.0 = 1.0000000000007e-3) does not get an extra sub-step.
    """
    n = math.ceil(interval / max_step - 1e-9)
    return max(n, 1)


def _input_at(u, du, ddu, s):
    """u + du s + ddu s^2/2 (the input polynomial at time s into the interval)."""
    hs2 = 0.5 * s * s
    return (
        u[0] + du[0] * s + ddu[0] * hs2,
        u[1] + du[1] * s + ddu[1] * hs2,
        u[2] + du[2] * s + ddu[2] * hs2,
    )


def _iteration_matrix(
    m11, m22, m23, m33, d11, d12, d13, d22, d23, d33, hK1, hK2, hK3, g1, g2, g3, gh
):
    """W = M + gh D + gh^2 K with K = hK gK^T (see the module docstring), row by row:
    (w11, w12, w13, w21, ..., w33). D is symmetric (d11, d12, d13, d22, d23, d33)."""
    gh2 = gh * gh
    hk1, hk2, hk3 = hK1 * gh2, hK2 * gh2, hK3 * gh2
    return (
        m11 + gh * d11 + hk1 * g1,
        gh * d12 + hk1 * g2,
        gh * d13 + hk1 * g3,
        gh * d12 + hk2 * g1,
        m22 + gh * d22 + hk2 * g2,
        m23 + gh * d23 + hk2 * g3,
        gh * d13 + hk3 * g1,
        m23 + gh * d23 + hk3 * g2,
        m33 + gh * d33 + hk3 * g3,
    )


def _solve3(W, b):
    """Solve the 3x3 system W z = b (W row by row, see ``_iteration_matrix``; Cramer's rule, W
    is well conditioned here)."""
    w11, w12, w13, w21, w22, w23, w31, w32, w33 = W
    c11 = w22 * w33 - w23 * w32
    c12 = w23 * w31 - w21 * w33
    c13 = w21 * w32 - w22 * w31
    det = w11 * c11 + w12 * c12 + w13 * c13
    inv = 1.0 / det
    b1, b2, b3 = b
    z1 = (c11 * b1 + (w13 * w32 - w12 * w33) * b2 + (w12 * w23 - w13 * w22) * b3) * inv
    z2 = (c12 * b1 + (w11 * w33 - w13 * w31) * b2 + (w13 * w21 - w11 * w23) * b3) * inv
    z3 = (c13 * b1 + (w12 * w31 - w11 * w32) * b2 + (w11 * w22 - w12 * w21) * b3) * inv
    return z1, z2, z3


class RosenbrockIntegrator:
    """Advances a :class:`RobotPlant` state over an interval with Rosenbrock-W sub-steps.

    Parameters
    ----------
    plant : RobotPlant
        The model.
    max_step : float, optional
        Largest internal step, s (default: the plant's ``max_internal_step`` parameter).
    method : RosenbrockTableau, optional
        Default: the plant's ``integrator_method`` parameter (0 = ROS2, 1 = ROS34PW2).
    """

    #: smallest internal step, s: below it the integrator gives up (a diverging loop)
    MIN_STEP = 1e-8

    def __init__(
        self,
        plant: RobotPlant,
        max_step: float | None = None,
        method: RosenbrockTableau | None = None,
        tolerance: float | None = None,
    ) -> None:
        pp = plant.params
        self.plant = plant
        self.max_step = float(max_step if max_step is not None else pp.max_internal_step)
        if not (math.isfinite(self.max_step) and self.max_step > 0.0):
            raise ValueError(f"max_step = {self.max_step!r} must be finite and > 0")
        self.method = method if method is not None else METHODS[pp.integrator_method]
        # the 4-stage tableaus run through an unrolled step (same arithmetic, no loops)
        self._step = self._step4 if self.method.stages == 4 else self._step_generic
        tol = float(tolerance if tolerance is not None else pp.internal_tolerance)
        #: absolute error tolerance on q (rad) and, times 100 1/s, on q' (rad/s); 0 = fixed grid
        self.tolerance = tol if self.method.e is not None else 0.0
        # weights of the scaled error norm max(|e_q|, |e_v|/100)/tol, folded into the error weights
        self._err_weights = (
            None
            if not self.tolerance or self.method.e is None
            else tuple(w / self.tolerance for w in self.method.e)
        )
        if self.method.stages == 4:
            m = self.method
            (a21,), (a31, a32), (a41, a42, a43) = m.at[1], m.at[2], m.at[3]
            (c21,), (c31, c32), (c41, c42, c43) = m.ct[1], m.ct[2], m.ct[3]
            self._tableau4 = (
                m.gamma,
                a21,
                a31,
                a32,
                a41,
                a42,
                a43,
                c21,
                c31,
                c32,
                c41,
                c42,
                c43,
                m.c[1],
                m.c[2],
                m.c[3],
                *m.m,
            )
        self.h_next = self.max_step
        self.steps_taken = 0
        self.steps_rejected = 0

    def get_state(self) -> tuple[float, int, int]:
        return (self.h_next, self.steps_taken, self.steps_rejected)

    def set_state(self, state) -> None:
        self.h_next, self.steps_taken, self.steps_rejected = state

    def advance(
        self, x, t0: float, t1: float, u, du=(0.0, 0.0, 0.0), ddu=(0.0, 0.0, 0.0)
    ) -> tuple[float, ...]:
        """State at ``t1`` from state ``x`` at ``t0`` under u(t) = u + du s + ddu s^2/2, s = t - t0.

        ``du`` (N m/s) and ``ddu`` (N m/s^2) let a master pass an extrapolated input (a linear or
        quadratic polynomial over the interval); zero holds u.
        With a tolerance, sub-steps are chosen from the embedded error estimate (the last one is cut
        to land on ``t1`` exactly); without, the interval is split into equal sub-steps.
        """
        interval = t1 - t0
        if interval <= 0.0:
            if interval == 0.0:
                return tuple(x)
            raise ValueError(f"t1 = {t1!r} precedes t0 = {t0!r}")
        if t1 + 0.25 * self.max_step == t1:  # no sub-step would advance time: never ending
            raise FloatingPointError(
                f"plant integrator: max_step {self.max_step!r} s is below the resolution of time "
                f"at t = {t1!r} s (a sub-step could not advance it)"
            )
        y = x if type(x) is tuple else tuple(x)
        if self.tolerance <= 0.0:
            n = substep_count(interval, self.max_step)
            h = interval / n
            for i in range(n):
                y = self._step(y, t0 + i * h, t0 + (i + 1) * h, u, du, ddu, i * h)[0]
            self.steps_taken += n
            return y
        budget = 1100 + 100 * int(interval / self.max_step)  # attempts allowed for this call
        attempts = budget
        t = t0
        h_prop = min(self.h_next, self.max_step)
        step = self._step
        while True:
            attempts -= 1
            if attempts < 0:
                raise FloatingPointError(
                    f"plant integrator: more than {budget} sub-steps needed from t = {t0!r} s to "
                    f"{t1!r} s (stuck at t = {t!r} s, step {h_prop:.3g} s): the motion is no longer "
                    f"resolved, is the loop diverging?"
                )
            remaining = t1 - t
            last = h_prop >= remaining * (1.0 - 1e-9)
            h = remaining if last else h_prop
            tn = t1 if last else t + h
            y_new, err = step(y, t, tn, u, du, ddu, t - t0)
            if not err <= 1e30:  # NaN
                err = 1e30
            fac = 5.0 if err < 1e-12 else min(5.0, max(0.2, 0.9 * err ** (-1.0 / 3.0)))
            if err <= 1.0:
                y = y_new
                t = tn
                self.steps_taken += 1
                h_prop = min(self.max_step, max(h_prop, h * fac) if last else h * fac)
                if last:
                    self.h_next = h_prop
                    return y
            else:
                self.steps_rejected += 1
                h_prop = h * fac
                h_min = max(self.MIN_STEP, 1e-12 * abs(t1))
                if h_prop < h_min:
                    raise FloatingPointError(
                        f"plant integrator: step size {h_prop:.3g} s below {h_min:.3g} s at t = "
                        f"{t!r} s (error estimate {err:.3g} x tolerance): is the loop diverging?"
                    )

    @staticmethod
    def _error_norm(weights, U) -> float:
        """max(|e_q|, |e_v| / 100) / tol for e = sum_i weights_i U_i (weights already / tol)."""
        e = [sum(w * Ui[k] for w, Ui in zip(weights, U)) for k in range(6)]
        return max(
            abs(e[0]), abs(e[1]), abs(e[2]), 0.01 * abs(e[3]), 0.01 * abs(e[4]), 0.01 * abs(e[5])
        )

    def _step_generic(self, y, t, tn, u, du, ddu, tau):
        """One Rosenbrock-W step from t to tn; ``tau`` = t - t0 for the input ramp."""
        evaluate = self.plant.evaluate
        meth = self.method
        h = tn - t
        gh = meth.gamma * h
        if any(du) or any(ddu):  # u(t0 + s) = u + du s + ddu s^2/2 at the stage times
            stage_u = [_input_at(u, du, ddu, tau + c * h) for c in meth.c]
        else:
            stage_u = [u] * meth.stages
        q1, q2, q3, v1, v2, v3 = y
        (m11, m22, m23, m33), R, D, hK, gK = evaluate(t, y, stage_u[0], True)
        (d11, d12, d13), (_, d22, d23), (_, _, d33) = D
        W = _iteration_matrix(m11, m22, m23, m33, d11, d12, d13, d22, d23, d33, *hK, *gK, gh)
        g1, g2, g3 = gK
        k1, k2, k3 = hK[0] * gh, hK[1] * gh, hK[2] * gh
        U = []
        for i in range(meth.stages):
            at, ct = meth.at[i], meth.ct[i]
            if i == 0:
                Yq1, Yq2, Yq3, Yv1, Yv2, Yv3 = y
                fv1, fv2, fv3 = R  # = M f_v at the start of the step
            else:
                Yq1, Yq2, Yq3, Yv1, Yv2, Yv3 = q1, q2, q3, v1, v2, v3
                for a, Uj in zip(at, U):
                    if a:
                        Yq1 += a * Uj[0]
                        Yq2 += a * Uj[1]
                        Yq3 += a * Uj[2]
                        Yv1 += a * Uj[3]
                        Yv2 += a * Uj[4]
                        Yv3 += a * Uj[5]
                (n11, n22, n23, n33), (r1, r2, r3) = evaluate(
                    t + meth.c[i] * h, (Yq1, Yq2, Yq3, Yv1, Yv2, Yv3), stage_u[i]
                )
                det = n22 * n33 - n23 * n23
                fv1 = r1 / n11
                fv2 = (n33 * r2 - n23 * r3) / det
                fv3 = (n22 * r3 - n23 * r2) / det
            # r = f(Y_i) + sum_j (ct_ij / h) U_j
            rq1, rq2, rq3 = Yv1, Yv2, Yv3
            for c_, Uj in zip(ct, U):
                if c_:
                    ch = c_ / h
                    rq1 += ch * Uj[0]
                    rq2 += ch * Uj[1]
                    rq3 += ch * Uj[2]
                    fv1 += ch * Uj[3]
                    fv2 += ch * Uj[4]
                    fv3 += ch * Uj[5]
            if i:  # M_n r_v (stage 0 has it as R already)
                fv1, fv2, fv3 = m11 * fv1, m22 * fv2 + m23 * fv3, m23 * fv2 + m33 * fv3
            kg = g1 * rq1 + g2 * rq2 + g3 * rq3
            uv1, uv2, uv3 = _solve3(
                W, (gh * (fv1 - k1 * kg), gh * (fv2 - k2 * kg), gh * (fv3 - k3 * kg))
            )
            U.append((gh * (rq1 + uv1), gh * (rq2 + uv2), gh * (rq3 + uv3), uv1, uv2, uv3))
        out = [q1, q2, q3, v1, v2, v3]
        for mi, Ui in zip(meth.m, U):
            for k in range(6):
                out[k] += mi * Ui[k]
        if self._err_weights is None:
            return tuple(out), 0.0
        return tuple(out), self._error_norm(self._err_weights, U)

    def _step4(self, y, t, tn, u, du, ddu, tau):
        """``_step_generic`` unrolled for four stages (about twice as fast in CPython).

        The same stages; only the order in which a stage's sums are added differs, so results agree
        with the generic step to rounding (tests/test_plant.py compares the two).
        """
        plant = self.plant
        (
            gamma,
            a21,
            a31,
            a32,
            a41,
            a42,
            a43,
            c21,
            c31,
            c32,
            c41,
            c42,
            c43,
            ct2,
            ct3,
            ct4,
            m1,
            m2,
            m3,
            m4,
        ) = self._tableau4
        h = tn - t
        gh = gamma * h
        ih = 1.0 / h
        c21, c31, c32, c41, c42, c43 = (c21 * ih, c31 * ih, c32 * ih, c41 * ih, c42 * ih, c43 * ih)
        if du[0] or du[1] or du[2] or ddu[0] or ddu[1] or ddu[2]:  # the inputs at the stage times
            ua1, ua2, ua3 = _input_at(u, du, ddu, tau)
            ub1, ub2, ub3 = _input_at(u, du, ddu, tau + ct2 * h)
            uc1, uc2, uc3 = _input_at(u, du, ddu, tau + ct3 * h)
            ud1, ud2, ud3 = _input_at(u, du, ddu, tau + ct4 * h)
        else:
            ua1 = ub1 = uc1 = ud1 = u[0]
            ua2 = ub2 = uc2 = ud2 = u[1]
            ua3 = ub3 = uc3 = ud3 = u[2]
        q1, q2, q3, v1, v2, v3 = y
        # the plant's flat evaluation (no tuples built on the hot path)
        m11, m22, m23, m33, R1, R2, R3 = plant._evaluate(
            t, q1, q2, q3, v1, v2, v3, ua1, ua2, ua3, True
        )
        d11, d12, d13, d22, d23, d33, k1, k2, k3, g1, g2, g3 = plant._jac
        w11, w12, w13, w21, w22, w23, w31, w32, w33 = _iteration_matrix(
            m11, m22, m23, m33, d11, d12, d13, d22, d23, d33, k1, k2, k3, g1, g2, g3, gh
        )
        # gh W^-1 = gh adj(W) / det(W), once for the four stages
        i11, i12, i13 = w22 * w33 - w23 * w32, w13 * w32 - w12 * w33, w12 * w23 - w13 * w22
        i21, i22, i23 = w23 * w31 - w21 * w33, w11 * w33 - w13 * w31, w13 * w21 - w11 * w23
        i31, i32, i33 = w21 * w32 - w22 * w31, w12 * w31 - w11 * w32, w11 * w22 - w12 * w21
        s_ = gh / (w11 * i11 + w12 * i21 + w13 * i31)
        i11, i12, i13, i21, i22, i23, i31, i32, i33 = (
            i11 * s_,
            i12 * s_,
            i13 * s_,
            i21 * s_,
            i22 * s_,
            i23 * s_,
            i31 * s_,
            i32 * s_,
            i33 * s_,
        )
        k1, k2, k3 = k1 * gh, k2 * gh, k3 * gh

        # stage 1 at y: r_q = v, M r_v = R
        kg = g1 * v1 + g2 * v2 + g3 * v3
        b1, b2, b3 = R1 - k1 * kg, R2 - k2 * kg, R3 - k3 * kg
        B1 = i11 * b1 + i12 * b2 + i13 * b3
        B2 = i21 * b1 + i22 * b2 + i23 * b3
        B3 = i31 * b1 + i32 * b2 + i33 * b3
        A1, A2, A3 = gh * (v1 + B1), gh * (v2 + B2), gh * (v3 + B3)

        # stages 2-4 written out (a nested function would make the constants above cell variables,
        # slower to read than locals); (rq, rv) add the sum_j ct_ij/h U_j terms to f(Y_i)
        # stage 2
        Yv1, Yv2, Yv3 = v1 + a21 * B1, v2 + a21 * B2, v3 + a21 * B3
        n11, n22, n23, n33, r1, r2, r3 = plant._evaluate(
            t + ct2 * h,
            q1 + a21 * A1,
            q2 + a21 * A2,
            q3 + a21 * A3,
            Yv1,
            Yv2,
            Yv3,
            ub1,
            ub2,
            ub3,
            False,
        )
        idet = 1.0 / (n22 * n33 - n23 * n23)
        f1 = r1 / n11 + c21 * B1
        f2 = (n33 * r2 - n23 * r3) * idet + c21 * B2
        f3 = (n22 * r3 - n23 * r2) * idet + c21 * B3
        rq1 = c21 * A1 + Yv1
        rq2 = c21 * A2 + Yv2
        rq3 = c21 * A3 + Yv3
        kg = g1 * rq1 + g2 * rq2 + g3 * rq3
        b1 = m11 * f1 - k1 * kg
        b2 = m22 * f2 + m23 * f3 - k2 * kg
        b3 = m23 * f2 + m33 * f3 - k3 * kg
        E1 = i11 * b1 + i12 * b2 + i13 * b3
        E2 = i21 * b1 + i22 * b2 + i23 * b3
        E3 = i31 * b1 + i32 * b2 + i33 * b3
        C1, C2, C3 = gh * (rq1 + E1), gh * (rq2 + E2), gh * (rq3 + E3)
        # stage 3
        Yv1, Yv2, Yv3 = v1 + a31 * B1 + a32 * E1, v2 + a31 * B2 + a32 * E2, v3 + a31 * B3 + a32 * E3
        n11, n22, n23, n33, r1, r2, r3 = plant._evaluate(
            t + ct3 * h,
            q1 + a31 * A1 + a32 * C1,
            q2 + a31 * A2 + a32 * C2,
            q3 + a31 * A3 + a32 * C3,
            Yv1,
            Yv2,
            Yv3,
            uc1,
            uc2,
            uc3,
            False,
        )
        idet = 1.0 / (n22 * n33 - n23 * n23)
        f1 = r1 / n11 + c31 * B1 + c32 * E1
        f2 = (n33 * r2 - n23 * r3) * idet + c31 * B2 + c32 * E2
        f3 = (n22 * r3 - n23 * r2) * idet + c31 * B3 + c32 * E3
        rq1 = c31 * A1 + c32 * C1 + Yv1
        rq2 = c31 * A2 + c32 * C2 + Yv2
        rq3 = c31 * A3 + c32 * C3 + Yv3
        kg = g1 * rq1 + g2 * rq2 + g3 * rq3
        b1 = m11 * f1 - k1 * kg
        b2 = m22 * f2 + m23 * f3 - k2 * kg
        b3 = m23 * f2 + m33 * f3 - k3 * kg
        G1 = i11 * b1 + i12 * b2 + i13 * b3
        G2 = i21 * b1 + i22 * b2 + i23 * b3
        G3 = i31 * b1 + i32 * b2 + i33 * b3
        F1, F2, F3 = gh * (rq1 + G1), gh * (rq2 + G2), gh * (rq3 + G3)
        # stage 4
        Yv1 = v1 + a41 * B1 + a42 * E1 + a43 * G1
        Yv2 = v2 + a41 * B2 + a42 * E2 + a43 * G2
        Yv3 = v3 + a41 * B3 + a42 * E3 + a43 * G3
        n11, n22, n23, n33, r1, r2, r3 = plant._evaluate(
            t + ct4 * h,
            q1 + a41 * A1 + a42 * C1 + a43 * F1,
            q2 + a41 * A2 + a42 * C2 + a43 * F2,
            q3 + a41 * A3 + a42 * C3 + a43 * F3,
            Yv1,
            Yv2,
            Yv3,
            ud1,
            ud2,
            ud3,
            False,
        )
        idet = 1.0 / (n22 * n33 - n23 * n23)
        f1 = r1 / n11 + c41 * B1 + c42 * E1 + c43 * G1
        f2 = (n33 * r2 - n23 * r3) * idet + c41 * B2 + c42 * E2 + c43 * G2
        f3 = (n22 * r3 - n23 * r2) * idet + c41 * B3 + c42 * E3 + c43 * G3
        rq1 = c41 * A1 + c42 * C1 + c43 * F1 + Yv1
        rq2 = c41 * A2 + c42 * C2 + c43 * F2 + Yv2
        rq3 = c41 * A3 + c42 * C3 + c43 * F3 + Yv3
        kg = g1 * rq1 + g2 * rq2 + g3 * rq3
        b1 = m11 * f1 - k1 * kg
        b2 = m22 * f2 + m23 * f3 - k2 * kg
        b3 = m23 * f2 + m33 * f3 - k3 * kg
        I1 = i11 * b1 + i12 * b2 + i13 * b3
        I2 = i21 * b1 + i22 * b2 + i23 * b3
        I3 = i31 * b1 + i32 * b2 + i33 * b3
        H1, H2, H3 = gh * (rq1 + I1), gh * (rq2 + I2), gh * (rq3 + I3)
        out = (
            q1 + m1 * A1 + m2 * C1 + m3 * F1 + m4 * H1,
            q2 + m1 * A2 + m2 * C2 + m3 * F2 + m4 * H2,
            q3 + m1 * A3 + m2 * C3 + m3 * F3 + m4 * H3,
            v1 + m1 * B1 + m2 * E1 + m3 * G1 + m4 * I1,
            v2 + m1 * B2 + m2 * E2 + m3 * G2 + m4 * I2,
            v3 + m1 * B3 + m2 * E3 + m3 * G3 + m4 * I3,
        )
        ew = self._err_weights
        if ew is None:
            return out, 0.0
        e1, e2, e3, e4 = ew
        return out, max(
            abs(e1 * A1 + e2 * C1 + e3 * F1 + e4 * H1),
            abs(e1 * A2 + e2 * C2 + e3 * F2 + e4 * H2),
            abs(e1 * A3 + e2 * C3 + e3 * F3 + e4 * H3),
            0.01 * abs(e1 * B1 + e2 * E1 + e3 * G1 + e4 * I1),
            0.01 * abs(e1 * B2 + e2 * E2 + e3 * G2 + e4 * I2),
            0.01 * abs(e1 * B3 + e2 * E3 + e3 * G3 + e4 * I3),
        )
