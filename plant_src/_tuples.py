"""``new(cls, values)``: the tuple subclass ``cls`` (a NamedTuple) holding ``values``, without the
argument handling of ``cls(...)``.

The compiled build replaces this module by ``_ctuples.pxd`` (the same through the C API).
"""

new = tuple.__new__
