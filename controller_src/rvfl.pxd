# Types of controller_src/rvfl.py for the compiled build (Cython pure-Python mode; the .py is the
# source of truth and runs unchanged without this file).
import cython

from plant_src cimport _cmath as math


@cython.locals(
    x1=cython.double, x2=cython.double, x3=cython.double, x4=cython.double,
    x5=cython.double, x6=cython.double, d0=cython.double, d1=cython.double,
    d2=cython.double, d3=cython.double, d4=cython.double, d5=cython.double, d6=cython.double,
)
cpdef list hidden_layer(rows, x)


@cython.locals(
    d0=cython.double, d1=cython.double, d2=cython.double, d3=cython.double, d4=cython.double,
)
cpdef list hidden_layer4(rows, double x1, double x2, double x3, double x4)
