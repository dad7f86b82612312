# The math functions of the compiled models (Cython, compile time only): the C library's, with
# the checks of CPython's math module, so that compiled and plain Python give the same numbers and
# the same errors. A module's .pxd cimports this as ``math`` in place of Python's math module, for
# the names below only (CPython's hypot and ceil differ from C's: modules that use them keep
# Python's math).
from libc cimport math as _c

cdef extern from "math.h":
    const double pi "M_PI"


cdef inline double _checked(double r, double x) except? -1.0:
    # CPython's math_1: NaN from a non-NaN argument is a domain error, so is inf from a finite one
    if r != r and x == x:
        raise ValueError("math domain error")
    if (r == _c.INFINITY or r == -_c.INFINITY) and _c.isfinite(x):
        raise ValueError("math domain error")
    return r


cdef inline double sin(double x) except? -1.0:
    return _checked(_c.sin(x), x)


cdef inline double cos(double x) except? -1.0:
    return _checked(_c.cos(x), x)


cdef inline double tanh(double x) except? -1.0:
    return _checked(_c.tanh(x), x)


cdef inline double sqrt(double x) except? -1.0:
    return _checked(_c.sqrt(x), x)
