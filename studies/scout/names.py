"""The chapter-4 study's vocabulary (stdlib only, so that `howwhy --help` stays fast)."""

# Explanation formats, between subjects (section 4.3): what the commander is shown.
GROUPS = ("proposal", "explanation", "ritualized")
# Question types, between subjects: estimate the scouts' value function or predict their moves.
QUESTIONS = ("value", "behavior")
# Synthetic commanders: Boltzmann-rational, or the cooperative level-2 teacher of eq. 4.5.
COMMANDERS = ("boltzmann", "cooperative")
# Figure 4.6's measure is taken at 10%, 20%, ..., 100% of each game's rounds.
DECILES = tuple(range(10, 101, 10))
