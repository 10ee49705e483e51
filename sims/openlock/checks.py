"""Argument checks shared by the OpenLock cores and envs: one cheap call per argument.

Each raises an error that names the argument and its value: ValueError for a number that is
not whole or out of range (as the cores always did), TypeError for a flag or container of the
wrong type. Python and numpy integers pass (numpy registers its integer types as
``numbers.Integral``); bools do not count as numbers, floats never count as whole numbers.
"""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np


def whole_number(value, name: str, minimum: int = 1) -> int:
    """``value`` as an int >= ``minimum``; a float (even 7.0), bool or string raises ValueError."""
    if isinstance(value, Integral) and not isinstance(value, bool | np.bool_):
        if value >= minimum:
            return int(value)
        raise ValueError(f"{name}: {value!r} is below the minimum {minimum}")
    raise ValueError(f"{name}: {value!r} is not a whole number (>= {minimum})")


def flag(value, name: str) -> bool:
    """``value`` as a bool; anything but True/False (numpy's included) raises TypeError."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    raise TypeError(f"{name}: {value!r} is not a bool (True or False)")


def finite_number(value, name: str) -> float:
    """``value`` as a finite float: TypeError for a non-number, ValueError for NaN/infinity."""
    if not isinstance(value, Real) or isinstance(value, bool | np.bool_):
        raise TypeError(f"{name}: {value!r} is not a number")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name}: {value!r} is not a finite number")
    return value
