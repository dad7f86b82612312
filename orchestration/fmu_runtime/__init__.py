"""What runs inside robocosim's Python FMUs, besides the models.

* ``cosim_core.c`` (``core.h``): the FMU binary's version-independent core, compiled by
  ``orchestration.fmi.build`` with one of the thin adapters ``fmi2.c`` (FMI 2.0 co-simulation) or
  ``fmi3.c`` (FMI 3.0); it loads libpython if the host has no Python, runs the slave class and
  checks every call (instance, call order, step time) first.
* ``loader.py``: compiled into the binary; loads the FMU's code from its ``resources/`` under
  module names private to the FMU's content.
* ``slave.py``: ``ModelSlave``, the base of the plant and controller slave classes; bundled into
  each FMU's ``resources/``.
"""
