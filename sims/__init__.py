"""Environments only: the OpenLock room, the pybullet bottle world, the scout game.

Each system's vocabulary (names of schemas, rooms, bottles, actions, subgoals, ...) lives in its
``names.py`` with no heavy imports, so the CLI can list them quickly. Sims never import models/
or inference/: anyone can drive them with an agent of their own.
"""
