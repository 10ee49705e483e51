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
    """Check a count.

    Parameters
    ----------
    value : int
        A Python or numpy integer.
    name : str
        The argument's name, for the error.
    minimum : int
        The least value allowed.

    Returns
    -------
    int
        ``value``.

    Raises
    ------
    ValueError
        Naming the argument, for a float (even 7.0), bool or string, or a value below ``minimum``.
    """
    if isinstance(value, Integral) and not isinstance(value, bool | np.bool_):
        if value >= minimum:
            return int(value)
        raise ValueError(f"{name}: {value!r} is below the minimum {minimum}")
    raise ValueError(f"{name}: {value!r} is not a whole number (>= {minimum})")


def flag(value, name: str) -> bool:
    """Check a flag.

    Parameters
    ----------
    value : bool
        True or False (numpy's too).
    name : str
        The argument's name, for the error.

    Returns
    -------
    bool
        ``value``.

    Raises
    ------
    TypeError
        Naming the argument, for anything else.
    """
    if isinstance(value, bool | np.bool_):
        return bool(value)
    raise TypeError(f"{name}: {value!r} is not a bool (True or False)")


def finite_number(value, name: str) -> float:
    """Check a finite number.

    Parameters
    ----------
    value : float
        Any real number but a bool.
    name : str
        The argument's name, for the error.

    Returns
    -------
    float
        ``value``.

    Raises
    ------
    TypeError
        Naming the argument, for a non-number.
    ValueError
        Naming the argument, for NaN or infinity.
    """
    if not isinstance(value, Real) or isinstance(value, bool | np.bool_):
        raise TypeError(f"{name}: {value!r} is not a number")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name}: {value!r} is not a finite number")
    return value
