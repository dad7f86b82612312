"""The co-simulation master: exact time grid, coupling plan, fixed-step and adaptive algorithms,
recording, run control. It knows FMI, not robots.

In the manner of libcosim (algorithm, observers and manipulators apart; integer time) and
scipy.integrate (a stepping object, a function as its façade):

* ``master.cosimulate``, ``adaptive.cosimulate_adaptive``: the façades (checks, plan, run)
* ``session.Session``: the instances of a run, opened, connected and initialized (both algorithms)
* ``fixed.SingleRate`` (the fast path), ``fixed.Multirate``, ``adaptive.StepDoubling``: the
  algorithms, run by ``session.execute``
* ``observers``: recorder, progress, run-control check, called after every (accepted) step
* ``extrapolation.InputExtrapolation``: the manipulator of a receiver's inputs, and its plan
* ``grid``: the exact step grid; ``plan``: scheme, coupling order, selection; ``recorder``: rows
* ``result``: ``CoSimResult`` and its typed ``RunMetadata``; ``control``: signals and time limits
"""
