"""The OpenLock room: seven lever positions, the door, and the room configurations.

Rooms 1-11 are the dissertation's (3-lever rooms 1-6, 4-lever rooms 7-11). Rooms 12-16 are
THIS TOOLKIT'S 5-lever rooms, not the dissertation's: for the CC5 and CE5 schemas, which no
study of the dissertation used, they exist to run the sampled learner where the authors'
hypothesis space no longer enumerates (section 3.5.1's future work). Each puts the roles
l0-l4 at five of the seven positions, a different role at each position from room to room,
and leaves two inactive (white) levers, like the 4-lever rooms leave three.

Positions are indexed 0 UPPERRIGHT .. 6 LOWERRIGHT everywhere (actions, observations, logs).
A room configuration assigns lever roles (l0, l1, ...) of a schema to positions; every other
position holds an inactive (white) lever that never moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral

from howwhy.sims.openlock.names import NUM_POSITIONS, POSITIONS

# (x, y, angle) of each lever position and of the door (spec, "The room").
LEVER_POSES = (
    (11.0, 11.0, -math.pi / 4),
    (0.0, 15.0, 0.0),
    (-11.0, 11.0, math.pi / 4),
    (-15.0, 0.0, math.pi / 2),
    (-11.0, -11.0, 3 * math.pi / 4),
    (0.0, -15.0, -math.pi),
    (11.0, -11.0, 5 * math.pi / 4),
)
DOOR_POSE = (15.0, 0.0, -math.pi / 2)
DOOR_LENGTH = 10.0

ACTIVE_COLOUR = (0.6, 0.6, 0.6)  # grey: the lever takes part in the room's solutions
INACTIVE_COLOUR = (0.9, 0.9, 0.9)  # white


@dataclass(frozen=True)
class Room:
    """A room configuration: which lever role stands at each of the seven positions.

    Attributes
    ----------
    name : str
        Its name (the room number, for the built-in rooms).
    roles : tuple of (str or None)
        ``roles[i]`` is the role at position i, or None when the lever there is inactive.

    Raises
    ------
    ValueError
        Naming the room, when it has not 7 positions or a role stands at two of them.
    """

    name: str
    roles: tuple[str | None, ...]

    def __post_init__(self):
        """Refuse a room with the wrong number of positions or a role twice."""
        if len(self.roles) != NUM_POSITIONS:
            raise ValueError(
                f"room {self.name!r}: {len(self.roles)} positions, expected {NUM_POSITIONS}"
            )
        named = [r for r in self.roles if r is not None]
        if len(set(named)) != len(named):
            raise ValueError(f"room {self.name!r}: a role appears at two positions: {named}")

    @property
    def active(self) -> tuple[bool, ...]:
        """Whether each position's lever takes part in the room (grey), or not (white)."""
        return tuple(r is not None for r in self.roles)


def _room(name: str, **assignment: str) -> Room:
    roles = tuple(assignment.get(p) for p in POSITIONS)
    return Room(name, roles)


ROOMS: dict[int, Room] = {
    1: _room("1", UPPERRIGHT="l0", UPPERLEFT="l2", LOWERLEFT="l1"),
    2: _room("2", UPPER="l2", LEFT="l0", LOWER="l1"),
    3: _room("3", UPPERLEFT="l1", LOWERLEFT="l2", LOWERRIGHT="l0"),
    4: _room("4", UPPERRIGHT="l0", UPPER="l2", UPPERLEFT="l1"),
    5: _room("5", UPPERLEFT="l2", LEFT="l0", LOWERLEFT="l1"),
    6: _room("6", LOWERLEFT="l2", LOWER="l1", LOWERRIGHT="l0"),
    7: _room("7", UPPERRIGHT="l1", UPPERLEFT="l3", LOWERLEFT="l0", LOWERRIGHT="l2"),
    8: _room("8", UPPERRIGHT="l0", UPPER="l1", UPPERLEFT="l2", LEFT="l3"),
    9: _room("9", UPPER="l1", UPPERLEFT="l0", LEFT="l2", LOWERLEFT="l3"),
    10: _room("10", UPPERLEFT="l1", LEFT="l2", LOWERLEFT="l0", LOWER="l3"),
    11: _room("11", LEFT="l1", LOWERLEFT="l2", LOWER="l3", LOWERRIGHT="l0"),
    # this toolkit's 5-lever rooms (see the module docstring), not the dissertation's
    12: _room("12", UPPERRIGHT="l0", UPPER="l1", UPPERLEFT="l2", LEFT="l3", LOWERLEFT="l4"),
    13: _room("13", UPPER="l2", UPPERLEFT="l0", LEFT="l4", LOWERLEFT="l1", LOWER="l3"),
    14: _room("14", UPPERLEFT="l3", LEFT="l1", LOWERLEFT="l0", LOWER="l2", LOWERRIGHT="l4"),
    15: _room("15", UPPERRIGHT="l4", LEFT="l2", LOWERLEFT="l3", LOWER="l0", LOWERRIGHT="l1"),
    16: _room("16", UPPERRIGHT="l1", UPPER="l3", LOWERLEFT="l2", LOWER="l4", LOWERRIGHT="l0"),
}


def get_room(room: int | str | Room, source: str = "room") -> Room:
    """Look up a room configuration by number 1-16 (a Room passes through).

    Parameters
    ----------
    room : int, str or Room
        The number as an int (numpy's too) or its decimal string; anything else (7.5, True) is
        refused, never truncated.
    source : str
        Where it came from, for the error.

    Returns
    -------
    Room
        The room.

    Raises
    ------
    ValueError
        Naming ``source``, for a value that is not a room number or an unknown number.
    """
    if isinstance(room, Room):
        return room
    if isinstance(room, str) and room.strip().isdigit():
        number = int(room)
    elif isinstance(room, Integral) and not isinstance(room, bool):
        number = int(room)
    else:
        raise ValueError(
            f"{source}: {room!r} is not a room number (a whole number 1-{len(ROOMS)}, "
            "or a Room object)"
        )
    if number not in ROOMS:
        raise ValueError(
            f"{source}: unknown room {room!r} (known: 1-{len(ROOMS)}, or a Room object)"
        )
    return ROOMS[number]
