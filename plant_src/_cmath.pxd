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


cdef inline double tanh(double x) noexcept:
    # never an error in CPython (tanh is bounded and NaN only from NaN): no check to make
    return _c.tanh(x)


cdef inline double sqrt(double x) except? -1.0:
    return _checked(_c.sqrt(x), x)


cdef inline (double, int) frexp(double x) noexcept:
    # CPython's math.frexp for finite x (its callers here never pass an infinity or NaN)
    cdef int e
    cdef double f = _c.frexp(x, &e)
    return f, e


cdef inline double ldexp(double x, int i) noexcept:
    # exact for results in range (CPython raises OverflowError beyond; its callers here stay in)
    return _c.ldexp(x, i)


cdef inline double acos(double x) except? -1.0:
    return _checked(_c.acos(x), x)


cdef inline double atan2(double y, double x) except? -1.0:
    # CPython's m_atan2 treats NaN, infinities and signed zeros as C99 Annex F, which glibc follows
    return _c.atan2(y, x)


cdef inline bint isfinite(double x) noexcept:
    return _c.isfinite(x)


cdef inline double hypot(double x, double y) except? -1.0:
    # CPython's own algorithm, not the C library's: call Python's math.hypot
    import math as _python_math
    return _python_math.hypot(x, y)
