"""The RL study's vocabulary: the phases of the protocol (section 3.3.4.1).

Standard library only, so that the CLI can import it at module level. The learners' names are
`howwhy.inference.rl.names` (ALGORITHMS); the OpenLock names (schemas, rooms, reward strategies)
are the sim's: `howwhy.sims.openlock.names`.
"""

from __future__ import annotations

# baseline: the 4-lever rooms from scratch; transfer: the 3-lever rooms of the congruent schema
# (CC3 for CC4, CE3 for CE4), then the 4-lever rooms; incongruent: the same with the other 3-lever
# schema (CE3 -> CC4, CC3 -> CE4), as in the human protocol's transfer conditions (section 3.3.2).
PHASES = ("baseline", "transfer", "incongruent")
TRANSFER_PHASES = ("transfer", "incongruent")
INCONGRUENT_SOURCE = {"CC4": "CE3", "CE4": "CC3"}
# The dissertation ran MAML with reward U only (section 3.4.2): no other pairing is defined.
MAML_REWARD = "U"
MAML_DEFINED = f"MAML is defined with reward {MAML_REWARD} only (dissertation section 3.4.2)"
