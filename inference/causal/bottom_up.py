"""The bottom-up beta theory's beliefs (section 3.2.1): the Dirichlets every causal learner keeps.

Three Dirichlets over what takes part in causal events: lever position (7), lever colour (grey,
white) and action kind (push lever, pull lever, push door). A global one persists across rooms;
each room starts a local one scaled into [low, high] from it (`models.causal.local_from_global`)
so that it adapts faster; every causal event adds 1 to both (REF: counts start at 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from howwhy.models import causal

NUM_POSITIONS = 7
PUSH_LEVER, PULL_LEVER, PUSH_DOOR = range(len(causal.ACTION_KINDS))  # action-kind indices


@dataclass
class BottomUpBelief:
    """The beta theory's Dirichlets: global across rooms, local (rescaled) within a room.

    Attributes
    ----------
    low : float
        The floor of the local Dirichlets' parameters (`models.causal.local_from_global`).
    high : float
        The value the largest global parameter maps to in a local Dirichlet.
    global_position : numpy.ndarray
        (7,) the global Dirichlet over lever positions.
    global_colour : numpy.ndarray
        (2,) the global Dirichlet over lever colours (grey, white).
    global_action : numpy.ndarray
        (3,) the global Dirichlet over action kinds (push lever, pull lever, push door).
    """

    low: float = 1.0
    high: float = 10.0
    global_position: np.ndarray = field(default_factory=lambda: np.ones(NUM_POSITIONS))
    global_colour: np.ndarray = field(default_factory=lambda: np.ones(2))
    global_action: np.ndarray = field(default_factory=lambda: np.ones(len(causal.ACTION_KINDS)))

    def start_room(self) -> None:
        """Start a room's local Dirichlets, rescaled from the global ones."""
        self.position = causal.local_from_global(self.global_position, self.low, self.high)
        self.colour = causal.local_from_global(self.global_colour, self.low, self.high)
        self.action = causal.local_from_global(self.global_action, self.low, self.high)

    def add_event(self, action_kind: int, position: int | None, colour: int | None) -> None:
        """Count a causal event: +1 for its action kind and, for a lever, its position and colour.

        Both the local and the global Dirichlets gain the count.

        Parameters
        ----------
        action_kind : int
            `PUSH_LEVER`, `PULL_LEVER` or `PUSH_DOOR`.
        position : int or None
            The lever's position, 0-6 (None for the door).
        colour : int or None
            The lever's colour, 0 grey or 1 white (None for the door).
        """
        for local, glob, index in (
            (self.action, self.global_action, action_kind),
            (self.position, self.global_position, position),
            (self.colour, self.global_colour, colour),
        ):
            if index is not None:
                local[index] += 1.0
                glob[index] += 1.0

    def local(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the room's Dirichlet parameters.

        Returns
        -------
        tuple of numpy.ndarray
            (position, colour, action).
        """
        return self.position, self.colour, self.action

    def draw(self, rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return eq. 3.8's (position, colour, action) multinomials.

        Parameters
        ----------
        rng : numpy.random.Generator or None
            Draws each multinomial from its local Dirichlet (the text: "parameterized by a
            sample"); None takes the Dirichlets' means.

        Returns
        -------
        tuple of numpy.ndarray
            (position, colour, action) probabilities.
        """
        if rng is None:
            return tuple(causal.dirichlet_mean(a) for a in self.local())
        return tuple(rng.dirichlet(a) for a in self.local())
