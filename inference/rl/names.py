"""The RL learners by name: the one list of algorithms and the backends that run them.

Standard library only, so that the CLI can import it at module level for its choices.
"""

from __future__ import annotations

# stable-baselines3 (DQN, A2C, PPO) and sb3-contrib (TRPO); DQN-PER is DQN with the prioritized
# replay of `howwhy.inference.rl.per` (table 3.1)
SB3_ALGORITHMS = ("dqn", "dqn-per", "a2c", "trpo", "ppo")
# the jitted learners of `howwhy.inference.rl.jax_learners`
JAX_ALGORITHMS = ("ppo", "a2c", "trpo")
# every learner of the RL baselines (section 3.3.3): the SB3 ones, then MAML (`maml.py`)
ALGORITHMS = (*SB3_ALGORITHMS, "maml")

BACKENDS = ("jax", "sb3")
# The backend a learner runs on when none is named: jax only for learners whose jitted version
# agreed with SB3's in the validation (README, "validated against SB3").
DEFAULT_BACKEND = {
    **{algo: "sb3" for algo in ALGORITHMS},
    "ppo": "jax",
    "a2c": "jax",
    "trpo": "jax",
}


def resolve_backend(algo: str, backend: str | None, source: str = "backend") -> str:
    """Resolve the backend that runs ``algo``.

    Parameters
    ----------
    algo : str
        One of ``ALGORITHMS``.
    backend : str or None
        One of ``BACKENDS``; None: the learner's ``DEFAULT_BACKEND``.
    source : str
        Where the backend was named (an option), for the message.

    Returns
    -------
    str
        The backend.

    Raises
    ------
    ValueError
        Starting with ``source``, when the backend is unknown or has no such learner.
    """
    if backend is None:
        return DEFAULT_BACKEND[algo]
    if backend not in BACKENDS:
        raise ValueError(f"{source}: {backend!r} is not one of {', '.join(BACKENDS)}")
    if backend == "jax" and algo not in JAX_ALGORITHMS:
        raise ValueError(
            f"{source}: jax has no {algo} learner (jitted: {', '.join(JAX_ALGORITHMS)}; "
            f"{algo} runs on sb3)"
        )
    return backend
