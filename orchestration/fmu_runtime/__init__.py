"""What runs inside robocosim's Python FMUs, besides the models.

* ``fmi2.c``: the FMU binary (FMI 2.0 co-simulation), compiled by ``orchestration.fmi.build``;
  it loads libpython if the host has no Python, and runs the slave class.
* ``loader.py``: compiled into the binary; loads the FMU's code from its ``resources/`` under
  module names private to the FMU's content.
* ``slave.py``: ``ModelSlave``, the base of the plant and controller slave classes; bundled into
  each FMU's ``resources/``.
"""
