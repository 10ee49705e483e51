"""OpenLock (dissertation chapter 3): exact FSM core, pymunk physics, gymnasium env.

The vocabulary (positions, actions, schema names, rooms, reward strategies, the human
protocol's conditions) lives in `names.py` (standard library only). Importing the package
registers ``gymnasium.make("howwhy/OpenLock-v1", ...)`` and, batched,
``gymnasium.make_vec("howwhy/OpenLock-v1", n, vectorization_mode="vector_entry_point")``.
"""

import gymnasium

from howwhy.sims.openlock.core import OBS_SIZE, OpenLockCore, compile_room
from howwhy.sims.openlock.env import OpenLockEnv
from howwhy.sims.openlock.names import (
    FOUR_LEVER_ROOMS,
    NUM_ACTIONS,
    POSITIONS,
    PUSH_DOOR,
    STRATEGIES,
    THREE_LEVER_ROOMS,
)
from howwhy.sims.openlock.rewards import RewardValues
from howwhy.sims.openlock.rooms import ROOMS, Room
from howwhy.sims.openlock.schemas import SCHEMAS, Node, Schema

ENV_ID = "howwhy/OpenLock-v1"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="howwhy.sims.openlock.env:OpenLockEnv",
        vector_entry_point="howwhy.sims.openlock.batched:OpenLockVectorEnv",
    )

__all__ = [
    "ENV_ID",
    "FOUR_LEVER_ROOMS",
    "NUM_ACTIONS",
    "OBS_SIZE",
    "POSITIONS",
    "PUSH_DOOR",
    "ROOMS",
    "SCHEMAS",
    "STRATEGIES",
    "THREE_LEVER_ROOMS",
    "Node",
    "OpenLockCore",
    "OpenLockEnv",
    "RewardValues",
    "Room",
    "Schema",
    "compile_room",
]
