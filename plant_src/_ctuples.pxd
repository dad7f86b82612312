# plant_src/_tuples.py for the compiled models (Cython, compile time only): tuple's own tp_new slot
# called directly, without the Python-level argument handling of tuple.__new__ (the same object:
# a new instance of the tuple subclass holding the values). A module's .pxd cimports this as
# ``_tuples`` in place of the plain module.
cdef extern from *:
    """
    static CYTHON_INLINE PyObject *robocosim_tuple_new(PyObject *cls, PyObject *args) {
        return PyTuple_Type.tp_new((PyTypeObject *)cls, args, NULL);
    }
    """
    object _tuple_new "robocosim_tuple_new"(object cls, object args)


cdef inline object new(type cls, tuple values):
    return _tuple_new(cls, (values,))
