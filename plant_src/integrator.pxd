# Types of plant_src/integrator.py for the compiled build (Cython pure-Python mode; the .py is the
# source of truth and runs unchanged without this file).
import cython

from plant_src.model cimport RobotPlant


@cython.locals(hs2=cython.double)
cpdef (double, double, double) _input_at(u, du, ddu, double s)


@cython.locals(gh2=cython.double, hk1=cython.double, hk2=cython.double, hk3=cython.double)
cpdef (double, double, double, double, double, double, double, double, double) _iteration_matrix(
    double m11, double m22, double m23, double m33, double d11, double d12, double d13,
    double d22, double d23, double d33, double hK1, double hK2, double hK3, double g1, double g2,
    double g3, double gh)


# the four-stage tableau, flat (RosenbrockIntegrator._tableau4)
ctypedef (
    double, double, double, double, double, double, double, double, double, double, double,
    double, double, double, double, double, double, double, double, double
) tableau4


cdef class RosenbrockIntegrator:
    cdef dict __dict__
    cdef public object plant, method, _step, _err_weights
    cdef public double max_step, tolerance, h_next
    cdef public long steps_taken, steps_rejected
    cdef public tableau4 _tableau4

    @cython.locals(
        interval=cython.double, n=cython.long, h=cython.double, i=cython.long, t=cython.double,
        h_prop=cython.double, remaining=cython.double, last=cython.bint, tn=cython.double,
        err=cython.double, fac=cython.double,
    )
    cpdef tuple advance(self, x, double t0, double t1, u, du=*, ddu=*)

    @cython.locals(
        plant=RobotPlant, t=cython.double, tn=cython.double, tau=cython.double,
        gamma=cython.double, a21=cython.double, a31=cython.double, a32=cython.double,
        a41=cython.double, a42=cython.double, a43=cython.double, c21=cython.double,
        c31=cython.double, c32=cython.double, c41=cython.double, c42=cython.double,
        c43=cython.double, ct2=cython.double, ct3=cython.double, ct4=cython.double,
        m1=cython.double, m2=cython.double, m3=cython.double, m4=cython.double, h=cython.double,
        gh=cython.double, ih=cython.double, q1=cython.double, q2=cython.double, q3=cython.double,
        v1=cython.double, v2=cython.double, v3=cython.double, m11=cython.double, m22=cython.double,
        m23=cython.double, m33=cython.double, R1=cython.double, R2=cython.double, R3=cython.double,
        w11=cython.double, w12=cython.double, w13=cython.double, w21=cython.double,
        w22=cython.double, w23=cython.double, w31=cython.double, w32=cython.double,
        w33=cython.double, i11=cython.double, i12=cython.double, i13=cython.double,
        i21=cython.double, i22=cython.double, i23=cython.double, i31=cython.double,
        i32=cython.double, i33=cython.double, s_=cython.double, g1=cython.double, g2=cython.double,
        g3=cython.double, k1=cython.double, k2=cython.double, k3=cython.double, kg=cython.double,
        b1=cython.double, b2=cython.double, b3=cython.double, B1=cython.double, B2=cython.double,
        B3=cython.double, A1=cython.double, A2=cython.double, A3=cython.double, Yv1=cython.double,
        Yv2=cython.double, Yv3=cython.double, n11=cython.double, n22=cython.double,
        n23=cython.double, n33=cython.double, r1=cython.double, r2=cython.double, r3=cython.double,
        idet=cython.double, f1=cython.double, f2=cython.double, f3=cython.double,
        rq1=cython.double, rq2=cython.double, rq3=cython.double, E1=cython.double,
        E2=cython.double, E3=cython.double, C1=cython.double, C2=cython.double, C3=cython.double,
        G1=cython.double, G2=cython.double, G3=cython.double, F1=cython.double, F2=cython.double,
        F3=cython.double, I1=cython.double, I2=cython.double, I3=cython.double, H1=cython.double,
        H2=cython.double, H3=cython.double, e1=cython.double, e2=cython.double, e3=cython.double,
        e4=cython.double, d11=cython.double, d12=cython.double, d13=cython.double,
        d22=cython.double, d23=cython.double, d33=cython.double, ua1=cython.double,
        ua2=cython.double, ua3=cython.double, ub1=cython.double, ub2=cython.double,
        ub3=cython.double, uc1=cython.double, uc2=cython.double, uc3=cython.double,
        ud1=cython.double, ud2=cython.double, ud3=cython.double,
    )
    cpdef tuple _step4(self, y, double t, double tn, u, du, ddu, double tau)
