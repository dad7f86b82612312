"""The exact time grid: communication steps as exact fractions, the interval they must fit, and
the base points t_k = t0 + k H, each computed exactly and rounded once to a double.

This is the one implementation of the grid: the fixed-step algorithms step on :class:`TimeGrid`,
the adaptive algorithm checks its interval with :func:`interval` and rounds its exact points the
same way (``float`` of a Fraction is the correctly rounded quotient)."""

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
    except (TypeError, ValueError, ZeroDivisionError):
        raise InputError(f"communication step {step!r} is not a number or a fraction p/q") from None
    if h <= 0:
        raise InputError(f"communication step {step!r} must be > 0")
    return h


def step_text(step: "str | float | Fraction") -> str:
    """A step as it is printed everywhere: its exact decimal when it has one (``0.002``), else
    the decimal to 6 digits with the exact fraction (``0.00630915 (2/317)``)."""
    h = parse_step(step) if not isinstance(step, Fraction) else step
    d = h.denominator
    for p in (2, 5):
        while d % p == 0:
            d //= p
    if d != 1:
        return f"{float(h):.6g} ({h})"
    digits = 0
    while (h * 10**digits).denominator != 1:
        digits += 1
    text = f"{h.numerator * 10**digits // h.denominator}"
    if digits:
        text = text.rjust(digits + 1, "0")
        text = f"{text[:-digits]}.{text[-digits:]}"
    return text


def exact_time(t: float) -> Fraction:
    """The time a user means by the double ``t`` (``0.1`` is 1/10): the fraction of its repr."""
    return Fraction(repr(float(t)))


def interval(start: float, stop: float) -> tuple[Fraction, Fraction]:
    """The exact start and stop times; raises unless both are finite and stop > start."""
    if not (math.isfinite(start) and math.isfinite(stop)) or exact_time(stop) <= exact_time(start):
        raise InputError(
            f"stop time {stop!r} s must be finite and after the start time {start!r} s"
        )
    return exact_time(start), exact_time(stop)


def time_grid(start: float, stop: float, step: Fraction, rates: dict[str, int]) -> int:
    """Number of base steps N = (stop - start)/step; raises if it is not an integer or a rate
    factor does not divide it."""
    t0, T = interval(start, stop)
    n = (T - t0) / step
    if n.denominator != 1:
        raise InputError(
            f"communication step {step_text(step)} s does not fit the interval {start!r} .. "
            f"{stop!r} s: (T - t0)/H = {float(n):.6g} is not an integer"
        )
    for name, k in rates.items():
        if n.numerator % k:
            raise InputError(
                f"rate factor {k} of instance '{name}' does not divide the "
                f"{n.numerator} base steps of {step_text(step)} s"
            )
    return n.numerator


class TimeGrid:
    """The base points of a fixed-step run: ``time(k)`` is t0 + k H rounded once to a double.

    t_k = (A + k P) / D with integers A, P, D (``a``, ``p``, ``d``, for a loop that inlines the
    formula); ``int / int`` is correctly rounded in Python, so no error accumulates and
    ``time(steps)`` is the stop time bit for bit."""

    __slots__ = ("start", "step", "steps", "a", "p", "d")

    def __init__(self, start: float, stop: float, step: Fraction, rates: dict[str, int]) -> None:
        self.steps = time_grid(start, stop, step, rates)
        self.start, self.step = exact_time(start), step
        self.d = self.start.denominator * step.denominator
        self.a = self.start.numerator * step.denominator
        self.p = step.numerator * self.start.denominator

    def time(self, k: int) -> float:
        """Base point k, s."""
        return (self.a + k * self.p) / self.d
