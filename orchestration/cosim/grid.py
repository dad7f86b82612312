"""The exact time grid: communication steps as exact fractions, and the number of macro steps
that land on the stop time."""

from __future__ import annotations

import math
from fractions import Fraction

from orchestration.errors import InputError


def parse_step(step: "str | float | Fraction") -> Fraction:
    """An exact, positive step from ``"0.001"``, ``"1/60"``, ``1e-3``, ``1/60`` or a Fraction."""
    try:
        if isinstance(step, Fraction):
            h = step
        elif isinstance(step, str):
            h = Fraction(step.strip())
        else:
            if not math.isfinite(step):
                raise ValueError
            # a float is the double nearest to the step meant (1/60 -> 0.016666666666666666):
            # take the simplest fraction that rounds to it
            h = Fraction(step).limit_denominator(10**9)
            if float(h) != step:
                h = Fraction(repr(float(step)))
    except (ValueError, ZeroDivisionError):
        raise InputError(f"communication step {step!r} is not a number or a fraction p/q") from None
    if h <= 0:
        raise InputError(f"communication step {step!r} must be > 0")
    return h


def time_grid(start: float, stop: float, step: Fraction, rates: dict[str, int]) -> int:
    """Number of base steps N = (stop - start)/step; raises if it is not an integer or a rate
    factor does not divide it."""
    if not (math.isfinite(start) and math.isfinite(stop)) or Fraction(
        repr(float(stop))
    ) <= Fraction(repr(float(start))):
        raise InputError(
            f"stop time {stop!r} s must be finite and after the start time {start!r} s"
        )
    t0, T = Fraction(repr(float(start))), Fraction(repr(float(stop)))
    n = (T - t0) / step
    if n.denominator != 1:
        raise InputError(
            f"communication step {step} s does not fit the interval {start!r} .. "
            f"{stop!r} s: (T - t0)/H = {float(n):.6g} is not an integer"
        )
    for name, k in rates.items():
        if n.numerator % k:
            raise InputError(
                f"rate factor {k} of instance '{name}' does not divide the "
                f"{n.numerator} base steps of {step} s"
            )
    return n.numerator
