"""The causal learners' option vocabularies; standard library only, so the CLI can import it.

Every learner of `learners.LEARNERS` takes ``ablation`` and ``seed``; which of the other
options (``likelihood``, ``top_down``, ``scoring``, ``samples``) it takes is its registry
entry's.
"""

from __future__ import annotations

# none: the full model; top-down / bottom-up: that term set to 1 (section 3.4.1.1); no-learning:
# both (pruning only)
ABLATIONS = ("none", "top-down", "bottom-up", "no-learning")
LIKELIHOODS = ("sample", "mean")  # eq. 3.8's multinomials: drawn from their Dirichlets, or means
TOP_DOWN = ("text", "authors")  # eq. 3.9-3.11 as the text writes them, or as the authors' code
# chain: each chain's whole likelihood x top-down belief, summed by next action (the authors'
# code, the default); subchain: the next action's likelihood x its top-down subchain prior
SCORING = ("chain", "subchain")


def check_choice(name: str, value, allowed: tuple) -> None:
    """Check an option against its vocabulary.

    Parameters
    ----------
    name : str
        The option, for the error.
    value : object
        The value given.
    allowed : tuple of str
        The known values.

    Raises
    ------
    ValueError
        Naming the option and the known values, when ``value`` is not one of ``allowed``.
    """
    if value not in allowed:
        raise ValueError(f"{name}: unknown {value!r} (known: {', '.join(allowed)})")
