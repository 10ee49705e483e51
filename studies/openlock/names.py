"""The RL study's vocabulary: the learners and the phases of the protocol (section 3.3.4.1).

Standard library only, so that the CLI can import it at module level. The OpenLock names (schemas,
rooms, reward strategies) are the sim's: `howwhy.sims.openlock.names`.
"""

from __future__ import annotations

# The SB3 learners of `howwhy.inference.rl.agents`, then MAML (`howwhy.inference.rl.maml`).
ALGORITHMS = ("dqn", "dqn-per", "a2c", "trpo", "ppo", "maml")
# baseline: the 4-lever rooms from scratch; transfer: the 3-lever rooms, then the 4-lever rooms.
PHASES = ("baseline", "transfer")
# The dissertation ran MAML with reward U only (section 3.4.2): no other pairing is defined.
MAML_REWARD = "U"
MAML_DEFINED = f"MAML is defined with reward {MAML_REWARD} only (dissertation section 3.4.2)"
