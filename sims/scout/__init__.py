"""The Robot Scout Exploration Game of chapter 4: map, scouts, fluents, rollouts, rendering.

``names`` holds the game's vocabulary (tile kinds, fluents, sub-goals); ``world`` the seeded map,
sensing and fluents; ``paths`` movement and the round transition; ``forecast`` the forward
simulation of every joint plan; ``render`` ASCII and PNG pictures.
"""

from howwhy.sims.scout.forecast import joint_plans, plan_fluents, sample_world, sampled_plan_fluents
from howwhy.sims.scout.names import FLUENTS, SUBGOALS
from howwhy.sims.scout.paths import execute_round
from howwhy.sims.scout.world import GameConfig, GameState, generate_map, new_game

__all__ = [
    "FLUENTS",
    "SUBGOALS",
    "GameConfig",
    "GameState",
    "execute_round",
    "generate_map",
    "joint_plans",
    "new_game",
    "plan_fluents",
    "sample_world",
    "sampled_plan_fluents",
]
