"""The bottle world's vocabulary: bottle ids, bottle groups, lock kinds, action names.

Standard library only: the `howwhy` command imports it to build its options, and `--help` must
stay fast. Every other module imports these names from here.
"""

from __future__ import annotations

# The seven bottles of section 2.4.1 (sims.bottle.bottles builds each one).
BOTTLES = ("1", "2", "3", "4", "5", "6", "7")
DEMONSTRATION_BOTTLES = ("1", "2", "3")  # seen in the human demonstrations (figure 2.10A)
GENERALISATION_BOTTLES = ("4", "5")  # unseen: other size, stiffness and forces (figure 2.10B)
MODIFIED_CAP_BOTTLES = ("6", "7")  # modified 3D-printed caps (figure 2.11)
CHI_SQUARE_BOTTLES = ("1", "2", "3", "4", "5")  # pooled in the dissertation's chi-square tests

LOCKS = ("none", "push", "pinch")

# The 10 action symbols of the OpenBottle corpus (the dissertation's action set), which are also
# the simulated robot's action primitives.
ACTIONS = (
    "approach",
    "grasp",
    "push",
    "pinch",
    "twist",
    "unpush",
    "unpinch",
    "ungrasp",
    "move",
    "pull",
)
