# Types of plant_src/kinematics.py for the compiled build (Cython pure-Python mode; the .py is the
# source of truth and runs unchanged without this file).
import cython

from plant_src cimport _cmath as math


@cython.locals(
    x=cython.double, y=cython.double, z=cython.double, j11=cython.double, j12=cython.double,
    j13=cython.double, j21=cython.double, j22=cython.double, j23=cython.double,
    j31=cython.double, j32=cython.double, j33=cython.double,
)
cpdef tuple forward_and_jacobian(g, double q1, double q2, double q3)


@cython.locals(
    L3=cython.double, s1=cython.double, c1=cython.double, s2=cython.double, c2=cython.double,
    q23=cython.double, s23=cython.double, c23=cython.double, r=cython.double, A=cython.double,
    B=cython.double,
)
cpdef (double, double, double, double, double, double, double, double, double, double, double,
       double) position_and_jacobian(double d1, double l1, double l2, double l3, double d5,
                                     double q1, double q2, double q3)
