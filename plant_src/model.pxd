# Types of plant_src/model.py for the compiled build (Cython pure-Python mode; the .py is the
# source of truth and runs unchanged without this file).
import cython

from plant_src cimport _cmath as math
from plant_src cimport _ctuples as _tuples


# flat C tuples: the constants RobotPlant._k, _kg, _kc, _ks; _evaluate's result; _jac
ctypedef (
    double, double, double, double, double, double, double, double, double, double, double,
    double, double, double, double, double, double, double, double, double, double, double,
    double, double, bint
) constants
ctypedef (double, double, double, double) geometry_constants
ctypedef (double, double, double, double, double) contact_constants
ctypedef (double, double, double, double, double, bint) surface_constants
ctypedef (double, double, double, double, double, double, double) forces
ctypedef (
    double, double, double, double, double, double, double, double, double, double, double, double
) jacobian_terms


cdef class RobotPlant:
    cdef dict __dict__
    cdef public object params, geometry
    cdef public double _L3
    cdef public tuple a
    # the constants of the hot paths as C values (see __init__)
    cdef public constants _k
    cdef public geometry_constants _kg
    cdef public contact_constants _kc
    cdef public surface_constants _ks
    cdef public jacobian_terms _jac

    @cython.locals(
        a1=cython.double, a2=cython.double, a3=cython.double, a4=cython.double,
        a5=cython.double, a6=cython.double, a7=cython.double, a8=cython.double,
        l1=cython.double, l2=cython.double, L3=cython.double, d1=cython.double,
        b1=cython.double, b2=cython.double, b3=cython.double,
        fc1=cython.double, fc2=cython.double, fc3=cython.double, eq=cython.double,
        Ke=cython.double, mu=cython.double, eps_v=cython.double, x_flat=cython.double,
        z0=cython.double, disturbed=cython.bint,
        s1=cython.double, c1=cython.double, s2=cython.double, c2=cython.double,
        s3=cython.double, c3=cython.double, q23=cython.double, s23=cython.double,
        c23=cython.double, B=cython.double, A=cython.double, Dz=cython.double,
        Cz=cython.double, r=cython.double,
        jx1=cython.double, jx2=cython.double, jx3=cython.double,
        jy1=cython.double, jy2=cython.double, jy3=cython.double,
        vx=cython.double, vy=cython.double,
        m11=cython.double, a4c3=cython.double, m23=cython.double, m22=cython.double,
        h12=cython.double, h13=cython.double, as3=cython.double,
        cq1=cython.double, cq2=cython.double, cq3=cython.double,
        th1=cython.double, th2=cython.double, th3=cython.double, g23=cython.double,
        d1_=cython.double, d2_=cython.double, d3_=cython.double,
        R1=cython.double, R2=cython.double, R3=cython.double,
        xD=cython.double, zD=cython.double, zs=cython.double, slope=cython.double,
        pen=cython.double, in_contact=cython.bint, fn=cython.double, rho=cython.double,
        k=cython.double, fx=cython.double, fy=cython.double,
        d11=cython.double, d22=cython.double, d33=cython.double,
        d12=cython.double, d13=cython.double, d23=cython.double,
        c=cython.double, inv2=cython.double, pxx=cython.double, pyy=cython.double,
        pxy=cython.double, t1x=cython.double, t1y=cython.double, t2x=cython.double,
        t2y=cython.double, t3x=cython.double, t3y=cython.double, mr=cython.double,
        hK1=cython.double, hK2=cython.double, hK3=cython.double, gK1=cython.double,
        gK2=cython.double, gK3=cython.double,
    )
    cdef forces _evaluate(
        self, double t, double q1, double q2, double q3, double w1, double w2, double w3,
        double u1, double u2, double u3, bint jacobians)

    @cython.locals(
        m11=cython.double, m22=cython.double, m23=cython.double, m33=cython.double,
        R1=cython.double, R2=cython.double, R3=cython.double, d11=cython.double,
        d12=cython.double, d13=cython.double, d22=cython.double, d23=cython.double,
        d33=cython.double, hK1=cython.double, hK2=cython.double, hK3=cython.double,
        gK1=cython.double, gK2=cython.double, gK3=cython.double,
    )
    cpdef tuple evaluate(self, double t, x, u, bint jacobians=*)

    @cython.locals(
        m11=cython.double, m22=cython.double, m23=cython.double, m33=cython.double,
        R1=cython.double, R2=cython.double, R3=cython.double, det=cython.double,
    )
    cpdef tuple derivative(self, double t, x, u)

    @cython.locals(
        l1=cython.double, l2=cython.double, L3=cython.double, d1=cython.double,
        q1=cython.double, q2=cython.double, q3=cython.double,
        w1=cython.double, w2=cython.double, w3=cython.double,
        s1=cython.double, c1=cython.double, s2=cython.double, c2=cython.double,
        q23=cython.double, s23=cython.double, c23=cython.double, r=cython.double,
        A=cython.double, B=cython.double, xD=cython.double, yD=cython.double,
        zD=cython.double, rd=cython.double, vx=cython.double, vy=cython.double,
        vz=cython.double, fx=cython.double, fy=cython.double, fn=cython.double,
        dfn=cython.double, zs=cython.double,
    )
    cpdef outputs(self, double t, x)

    @cython.locals(zs=cython.double, slope=cython.double, pen=cython.double,
                   fn=cython.double, k=cython.double, Ke=cython.double, mu=cython.double,
                   eps_v=cython.double, x_flat=cython.double, z0=cython.double)
    cpdef (double, double, double, double, double) _contact(
        self, double x, double z, double vx, double vy, double vz)

    @cython.locals(z0=cython.double, h=cython.double, xa=cython.double, x_flat=cython.double,
                   wd=cython.double, linear=cython.bint, arg=cython.double)
    cpdef (double, double) _surface(self, double x)
