# Types of plant_src/kinematics.py for the compiled build (Cython pure-Python mode; the .py is the
# source of truth and runs unchanged without this file).
import cython

from plant_src cimport _cmath as math


@cython.locals(
    L3=cython.double, s1=cython.double, c1=cython.double, s2=cython.double, c2=cython.double,
    q23=cython.double, s23=cython.double, c23=cython.double, r=cython.double, A=cython.double,
    B=cython.double,
)
cpdef tuple forward_and_jacobian(g, double q1, double q2, double q3)
