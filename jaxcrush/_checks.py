"""Checks of argument values at the public boundary: a refusal names the argument, the value
and the allowed range (``ValueError``), for values of any type; imports nothing of the package."""

from __future__ import annotations

import math
import numbers

__all__ = ["is_real", "check_real", "check_integer"]


def is_real(x) -> bool:
    """A real number (an int or float of Python or numpy; not a bool, a string or an array)."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def check_real(name: str, x, low: float | None = None, high: float | None = None, low_open: bool = True,
               high_open: bool = True, none: bool = False) -> None:
    """Refuse ``x`` unless it is a finite real number in the interval (``low``, ``high``),
    closed at an end where ``low_open`` / ``high_open`` is False (or None when ``none``)."""
    if none and x is None:
        return
    ok = is_real(x) and math.isfinite(x)
    if ok and low is not None:
        ok = x > low if low_open else x >= low
    if ok and high is not None:
        ok = x < high if high_open else x <= high
    if not ok:
        if low is not None and high is not None:
            allowed = f"lie in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        elif low is not None:
            allowed = f"be a finite number {'>' if low_open else '>='} {low:g}"
        elif high is not None:
            allowed = f"be a finite number {'<' if high_open else '<='} {high:g}"
        else:
            allowed = "be a finite number"
        if none:
            allowed = "be None or " + allowed.removeprefix("be ")
        raise ValueError(f"{name} must {allowed}, got {x!r}")


def check_integer(name: str, x, minimum: int, none: bool = False) -> None:
    """Refuse ``x`` unless it is an integer (not a bool) >= ``minimum`` (or None when ``none``)."""
    if none and x is None:
        return
    if not (isinstance(x, numbers.Integral) and not isinstance(x, bool) and x >= minimum):
        raise ValueError(f"{name} must be {'None or ' if none else ''}an integer >= {minimum}, got {x!r}")
