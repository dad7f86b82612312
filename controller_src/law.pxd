# Types of controller_src/law.py for the compiled build (Cython pure-Python mode; the .py is the
# source of truth and runs unchanged without this file).
import cython

from controller_src.reference cimport ReferenceGenerator
from plant_src cimport _cmath as math
from plant_src.kinematics cimport position_and_jacobian

cdef bint _COMPILED, _HYPOT_ALGORITHM
cdef double _TINY, _DBL_MIN


cdef class CooperativeController:
    cdef dict __dict__
    cdef public object params, geometry, D_tau, D_n
    cdef public ReferenceGenerator reference
    cdef public Py_ssize_t n_hidden
    cdef public bint _merged
    cdef public tuple _rows_tau, _rows_n
    # the constants of the hot path as a C tuple: unpacked without a float unboxed
    cdef (double, double, double, double, double, double, double, double, double, double, double,
          double, double, double, double, double, double, double, double, double, double, double,
          double, double, double, double, double, double, double) _k
    cdef double[::1] _flat_tau, _flat_n
    cdef object _zeros

    @cython.locals(
        step=cython.double,
        L1=cython.double, L2=cython.double, Ln=cython.double, z_nom=cython.double,
        Ke_nom=cython.double, wd=cython.double, R=cython.double, vs=cython.double,
        cx=cython.double, cy=cython.double, fs=cython.double, g1=cython.double, g2=cython.double,
        gn=cython.double, kt1=cython.double, kt2=cython.double, kn=cython.double,
        K_tau=cython.double, eps_tau=cython.double, K_n=cython.double, eps_n=cython.double,
        KD1=cython.double, KD2=cython.double, KDn=cython.double, x_d=cython.double,
        y_d=cython.double, vx_d=cython.double, vy_d=cython.double, F_d=cython.double,
        dF_d=cython.double, x=cython.double, y=cython.double, z=cython.double, j11=cython.double,
        j12=cython.double, j13=cython.double, j21=cython.double, j22=cython.double,
        j23=cython.double, j31=cython.double, j32=cython.double, j33=cython.double,
        w1=cython.double, w2=cython.double, w3=cython.double, vx=cython.double, vy=cython.double,
        vz=cython.double, fx=cython.double, fy=cython.double, fn=cython.double, dfn=cython.double,
        ex=cython.double, ey=cython.double, s1=cython.double, s2=cython.double, eF=cython.double,
        deF=cython.double, delta=cython.double, ddelta=cython.double, sn=cython.double,
        px=cython.double, py=cython.double, xdv=cython.double, ydv=cython.double,
        st_norm=cython.double, sn_abs=cython.double, c1=cython.double, c2=cython.double,
        e1=cython.double, e2=cython.double, cn=cython.double, en=cython.double, a1=cython.double,
        a2=cython.double, an=cython.double, b1=cython.double, b2=cython.double, bn=cython.double,
        f1=cython.double, f2=cython.double, f3=cython.double, kr=cython.double, rb1=cython.double,
        rb2=cython.double, rb3=cython.double, pd1=cython.double, pd2=cython.double,
        pd3=cython.double, lam1=cython.double, lam2=cython.double, lam3=cython.double,
        U1=cython.double, U2=cython.double, U3=cython.double, Uz=cython.double, u1=cython.double,
        u2=cython.double, u3=cython.double, wt_norm=cython.double, wn_norm=cython.double,
        ph=cython.double, wj=cython.double, n=cython.Py_ssize_t, j=cython.Py_ssize_t,
        k=cython.Py_ssize_t, rows_t=tuple, src=object, rows_n=tuple, merged=cython.bint,
        xt5=cython.double, xt6=cython.double, xn5=cython.double, xn6=cython.double,
        d0=cython.double, d1=cython.double, d2=cython.double, d3=cython.double,
        d4=cython.double, d5=cython.double, d6=cython.double, gd1=cython.double,
        gl1=cython.double, gl2=cython.double, gl3=cython.double, gd5=cython.double,
    )
    cpdef tuple evaluate(self, double t, w, m, double step=*)

    @cython.locals(
        n=cython.Py_ssize_t, j=cython.Py_ssize_t, k=cython.Py_ssize_t, o=cython.Py_ssize_t,
        rt="double[::1]", rn="double[::1]", merged=cython.bint, px=cython.double,
        py=cython.double, xdv=cython.double, ydv=cython.double, xt5=cython.double,
        xt6=cython.double, xn5=cython.double, xn6=cython.double, a1=cython.double,
        a2=cython.double, an=cython.double, b1=cython.double, b2=cython.double, bn=cython.double,
        c1=cython.double, c2=cython.double, cn=cython.double, e1=cython.double, e2=cython.double,
        en=cython.double, wt_norm=cython.double, wn_norm=cython.double, f1=cython.double,
        f2=cython.double, f3=cython.double, ph=cython.double, wj=cython.double,
    )
    cdef (double, double, double, double, double) _adapt(
        self, double[::1] w, src, double step,
        (double, double, double, double, double, double, double, double) inputs,
        (double, double, double, double, double, double) advance,
        (double, double, double, double, double, double) rates)


@cython.locals(
    i=cython.Py_ssize_t, e=cython.int, mx=cython.double, x=cython.double,
    scale=cython.double, csum=cython.double, frac1=cython.double, frac2=cython.double,
    c=cython.double, xh=cython.double, xl=cython.double, sq=cython.double, err=cython.double,
    s=cython.double, h=cython.double,
)
cdef double _norm(double[::1] v, Py_ssize_t lo, Py_ssize_t hi)
