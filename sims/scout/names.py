"""The scout game's vocabulary: tile kinds, fluents and sub-goals (stdlib only, cheap to import)."""

# Tile kinds of the flat integer map; UNKNOWN marks a tile the scouts have not seen yet.
FREE, OBSTACLE, DEVICE, RESOURCE = 0, 1, 2, 3
UNKNOWN = -1

# The four sub-goals / fluents f of section 4.1, in the order of the value function theta.
FLUENTS = ("time", "devices", "explored", "resources")
# A scout's plan tau_i is one sub-goal target; the one it serves is the fluent of the same index.
SUBGOALS = ("destination", "device", "explore", "resource")
