"""The Robot Scout Exploration Game of chapter 4: map, scouts, fluents, rollouts, rendering."""

from howwhy.sims.scout.forecast import joint_plans, plan_fluents, sample_world, sampled_plan_fluents
from howwhy.sims.scout.paths import execute_round
from howwhy.sims.scout.world import FLUENTS, SUBGOALS, GameConfig, GameState, generate_map, new_game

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
