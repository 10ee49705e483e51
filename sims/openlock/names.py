"""The OpenLock vocabulary: positions, actions, schemas, rooms, reward strategies, conditions.

The one home of these names (standard library only): the sim builds its tables from them and
the studies and the CLI import them. Importing it runs the package's ``__init__``, which
registers the gymnasium env, so the CLI imports it where a subcommand is configured or run.
"""

from __future__ import annotations

# Lever positions, indexed 0 UPPERRIGHT .. 6 LOWERRIGHT everywhere (actions, observations, logs).
POSITIONS = (
    "UPPERRIGHT",
    "UPPER",
    "UPPERLEFT",
    "LEFT",
    "LOWERLEFT",
    "LOWER",
    "LOWERRIGHT",
)
NUM_POSITIONS = len(POSITIONS)

# Actions: 0-6 push the lever at position i, 7-13 pull the lever at position i - 7, 14 push door.
NUM_ACTIONS = 2 * NUM_POSITIONS + 1  # 15
PUSH_DOOR = 2 * NUM_POSITIONS  # 14


def action_name(action: int) -> str:
    """Name an action as logs and the terminal game print it.

    Parameters
    ----------
    action : int
        The action, 0-14.

    Returns
    -------
    str
        For example 'push UPPER', 'pull LEFT', 'push door'.
    """
    if action == PUSH_DOOR:
        return "push door"
    verb = "push" if action < NUM_POSITIONS else "pull"
    return f"{verb} {POSITIONS[action % NUM_POSITIONS]}"


# Built-in causal schemas (`schemas.py` builds each from its name): CC = common cause, CE =
# common effect, CH = a plain chain; the digit is the number of levers. CC3, CE3, CC4 and CE4
# are the dissertation's (figure 3.2); the others show that more are one definition away.
SCHEMA_NAMES = ("CC3", "CE3", "CC4", "CE4", "CC5", "CE5", "CH3")
TARGET_SCHEMAS = ("CC4", "CE4")  # the 4-lever schemas that both protocols test on
SOURCE_SCHEMA = {"CC4": "CC3", "CE4": "CE3"}  # the congruent 3-lever schema of each target

# Room configurations 1-11 (`rooms.py`): 3-lever rooms train, 4-lever rooms test.
THREE_LEVER_ROOMS = (1, 2, 3, 4, 5, 6)
FOUR_LEVER_ROOMS = (7, 8, 9, 10, 11)
# This toolkit's 5-lever rooms 12-16 and their schemas (not the dissertation's): the baseline
# conditions of `howwhy openlock study --levers 5` (each schema's five rooms in random order).
FIVE_LEVER_ROOMS = (12, 13, 14, 15, 16)
FIVE_LEVER_CONDITIONS = ("CC5", "CE5")

# Reward strategies of section 3.3.3.1, and "C" (state change), the authors' code's seventh.
REWARD_STRATEGIES = ("B", "U", "B+N", "U+N", "N+M", "N+M+P")
STRATEGIES = (*REWARD_STRATEGIES, "C")

# The human protocol (section 3.3.2): two baselines (the five 4-lever rooms of the schema) and
# four transfers "A-B" (the six 3-lever rooms of schema A, then room 7 with schema B).
CONDITIONS = ("CC4", "CE4", "CC3-CC4", "CC3-CE4", "CE3-CC4", "CE3-CE4")
HUMAN_TRANSFER_ROOM = 7  # the 4-lever room the human protocol transferred to (spec, "Rooms")
HUMAN_ATTEMPT_LIMIT = 30  # attempts per room in the human protocol
