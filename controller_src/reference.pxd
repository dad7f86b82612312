# Types of controller_src/reference.py for the compiled build (Cython pure-Python mode; the .py is
# the source of truth and runs unchanged without this file).
import cython

from plant_src cimport _cmath as math


cdef class ReferenceGenerator:
    cdef dict __dict__
    cdef public object p
    cdef public double L, ta, T, v, R, theta0, cx, cy, tf, F_max

    @cython.locals(T=cython.double, ta=cython.double, v=cython.double, a=cython.double,
                   tr=cython.double)
    cpdef (double, double, double) time_law(self, double t)

    @cython.locals(tf=cython.double, a=cython.double, F_max=cython.double)
    cpdef (double, double) force(self, double t)

    @cython.locals(R=cython.double, s=cython.double, ds=cython.double, th=cython.double,
                   st=cython.double, ct=cython.double, fd=cython.double, dfd=cython.double)
    cpdef (double, double, double, double, double, double) law_values(self, double t)
