"""The bare form of an instance's reader, writer or stepper: its FMI call on preallocated ctypes
arguments, for a loop that makes the call itself instead of calling the Python function around it
(a Python frame less per call; the fixed-step fast path, :class:`~orchestration.cosim.fixed.SingleRate`).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple


class Bare(NamedTuple):
    """What the function ``f`` an instance made does, in parts.

    ``call()`` makes the call on the arguments as they are and returns its status (a reader's
    values are then in ``values``; a writer sends ``values``; a stepper steps from ``t.value`` by
    ``h.value``). ``check(status, time)`` does what ``f`` does with a status other than OK (0):
    raises :class:`~orchestration.errors.FmuCallError` where ``f`` would (a status above Warning;
    a stepper also notes fmi3DoStep's terminateSimulation); ``time`` is the one ``f`` would name.
    """

    call: Callable[[], int]
    check: Callable[[int, float], None]
    #: a reader's or a writer's array of C doubles, in the order of its names
    values: Any = None
    #: a stepper's currentCommunicationPoint and communicationStepSize (ctypes doubles)
    t: Any = None
    h: Any = None
