"""The one seed rule: every random stream is a function of the run's seed and a tuple of names.

``derive_seed(seed, "bottle", "3", 7)`` hashes strings with CRC-32 and keeps integers, then mixes
them with numpy's SeedSequence, so streams named differently are independent and a stream's
numbers do not depend on which other streams a run draws. A study context applies it with the
study's name first (``ctx.seed_for``, ``ctx.rng``); a unit function that received its seed
from the context derives its own sub-streams the same way. Nothing adds offsets to seeds.
"""

from __future__ import annotations

import zlib

import numpy as np

Name = int | str


def _word(name: Name) -> int:
    if isinstance(name, bool) or not isinstance(name, int | str):
        raise TypeError(f"seed names are ints or strings, got {name!r}")
    return name if isinstance(name, int) else zlib.crc32(name.encode())


def derive_seed(seed: int, *names: Name) -> int:
    """Derive a 32-bit seed for the stream ``names`` of a run seeded with ``seed``.

    Parameters
    ----------
    seed : int
        The run's seed, non-negative.
    *names : int or str
        The stream's names (strings are hashed with CRC-32).

    Returns
    -------
    int
        The stream's seed.

    Raises
    ------
    ValueError
        When ``seed`` is negative.
    TypeError
        When a name is neither an int nor a string.
    """
    if seed < 0:
        raise ValueError(f"seeds are non-negative integers, got {seed}")
    words = [seed, *(_word(n) for n in names)]
    return int(np.random.SeedSequence(words).generate_state(1)[0])


def derive_rng(seed: int, *names: Name) -> np.random.Generator:
    """Make a numpy Generator for the stream ``names`` (see ``derive_seed``).

    Parameters
    ----------
    seed : int
        The run's seed, non-negative.
    *names : int or str
        The stream's names.

    Returns
    -------
    numpy.random.Generator
        The stream's generator.
    """
    return np.random.default_rng(derive_seed(seed, *names))
